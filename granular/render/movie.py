"""Streaming H.264 movies, written frame by frame with the ffmpeg that imageio-ffmpeg ships.

The mp4 is *fragmented* (``-movflags frag_keyframe+empty_moov``): the header comes first and
every keyframe starts a self-contained fragment, flushed as soon as it is complete. A run that
is killed (even ffmpeg itself, by SIGKILL) leaves a playable movie of all complete fragments,
i.e. of all but at most ``keyframe_every`` (+ the encoder's look-ahead) frames. ffmpeg runs in
its own session, so Ctrl-C or a kill of the run's process group does not reach it: it then
sees the end of its input and finishes the file properly.

Frames go to ffmpeg's pipe from a thread of their own (through a short queue), so the run goes
on while ffmpeg takes in a frame (a 1280x720 frame is 3.7 MB, the pipe holds 64 kB).
"""

from __future__ import annotations

import os
import queue
import subprocess
import threading
from pathlib import Path

import numpy as np


def ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


class MovieWriter:
    """Write (H, W, 4) RGBX or (H, W, 3) RGB uint8 frames into an mp4 (H.264, yuv420p).

    ``write`` queues the frame (at most ``queued`` wait; then it blocks): do not change a frame
    after handing it over."""

    def __init__(self, path: Path | str, width: int, height: int, fps: int = 30, crf: int = 20,
                 keyframe_every: int = 30, channels: int = 4, preset: str = "veryfast", queued: int = 2):
        if width % 2 or height % 2:
            raise ValueError(f"an H.264 yuv420p movie needs even frame sizes, got {width} x {height}")
        self.path = Path(path)
        self.width, self.height, self.channels = width, height, channels
        self.frames = 0
        self.log_path = self.path.with_suffix(".ffmpeg.log")
        cmd = [
            ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error",
            "-f", "rawvideo", "-pix_fmt", "rgba" if channels == 4 else "rgb24",
            "-s", f"{width}x{height}", "-r", str(fps), "-i", "-",
            "-an", "-c:v", "libx264", "-preset", preset, "-crf", str(crf), "-pix_fmt", "yuv420p",
            "-g", str(keyframe_every), "-keyint_min", str(keyframe_every),
            "-movflags", "+frag_keyframe+empty_moov+default_base_moof", "-flush_packets", "1",
            "-f", "mp4", str(self.path),
        ]
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                     start_new_session=True)
        self._queue: queue.Queue = queue.Queue(maxsize=queued)
        self._broken = False
        self._pump = threading.Thread(target=self._feed, name="ffmpeg-feed", daemon=True)
        self._pump.start()

    def _feed(self) -> None:
        """The writer thread: frames from the queue into ffmpeg's pipe until None comes."""
        while (frame := self._queue.get()) is not None:
            if not self._broken:
                try:
                    self.proc.stdin.write(frame.data)
                except BrokenPipeError:
                    self._broken = True

    def write(self, frame: np.ndarray) -> None:
        if frame.shape != (self.height, self.width, self.channels) or frame.dtype != np.uint8:
            raise ValueError(f"frame {frame.shape} {frame.dtype}, expected "
                             f"({self.height}, {self.width}, {self.channels}) uint8")
        if self._broken:
            raise RuntimeError(f"ffmpeg stopped: {self._log_tail()}")
        self._queue.put(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self, timeout: float = 120.0) -> None:
        if self.proc.stdin is None or self.proc.stdin.closed:
            return
        self._queue.put(None)
        self._pump.join()
        try:
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        rc = self.proc.wait(timeout=timeout)
        self._log.close()
        if rc != 0:
            raise RuntimeError(f"ffmpeg exited with {rc}: {self._log_tail()}")
        if self.log_path.exists() and self.log_path.stat().st_size == 0:
            self.log_path.unlink()

    def _log_tail(self) -> str:
        try:
            self._log.flush()
            return self.log_path.read_text(errors="replace")[-2000:]
        except OSError:
            return "(no log)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _remux(args: list[str], out: Path) -> None:
    """Run ffmpeg with ``args`` into a temporary file beside ``out`` (stream copy, no
    re-encoding), then rename it over ``out``."""
    tmp = out.with_name(out.stem + ".tmp.mp4")
    cmd = [ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", *args, "-c", "copy",
           "-movflags", "+frag_keyframe+empty_moov+default_base_moof", "-f", "mp4", str(tmp)]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"ffmpeg could not join or cut {out}: {result.stderr.strip()[-500:]}")
    os.replace(tmp, out)


def count_frames(path: Path) -> int:
    """The frames of a movie, read without decoding."""
    import imageio_ffmpeg

    return imageio_ffmpeg.count_frames_and_secs(str(path))[0]


class Movie:
    """``movie.mp4`` as a run writes it, across checkpoints and resumed runs.

    Until the first :meth:`seal` the frames stream straight into ``path`` (a killed run keeps a
    playable movie, see :class:`MovieWriter`). A checkpoint seals the movie: the writer is
    closed, and the frames written since the last seal, kept in a part file beside it, are
    joined to ``path`` without re-encoding (ffmpeg's concat demuxer, stream copy), so ``path``
    then holds exactly the frames the checkpoint counts. A resumed run (``resume_frames``) cuts
    ``path`` back to that count (again a stream copy; frames after the checkpoint are made
    again) and goes on in a new part."""

    def __init__(self, path: Path | str, width: int, height: int, resume_frames: int | None = None,
                 **writer_options):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.stem + ".part.mp4")
        self.width, self.height = width, height
        self.options = writer_options
        self.writer: MovieWriter | None = None
        self.sealed = 0  # frames complete in self.path
        self.frames = 0
        if resume_frames is not None:
            self._resume(resume_frames)

    def _resume(self, frames: int) -> None:
        self.part.unlink(missing_ok=True)
        if frames == 0:
            self.path.unlink(missing_ok=True)
        else:
            have = count_frames(self.path) if self.path.exists() else 0
            if have < frames:
                raise RuntimeError(f"{self.path} holds {have} frames, the checkpoint counts {frames}")
            if have > frames:
                _remux(["-i", str(self.path), "-frames:v", str(frames)], self.path)
        self.sealed = self.frames = frames

    def write(self, frame: np.ndarray) -> None:
        if self.writer is None:
            target = self.path if self.sealed == 0 else self.part
            self.writer = MovieWriter(target, self.width, self.height, **self.options)
        self.writer.write(frame)
        self.frames += 1

    def seal(self) -> int:
        """Close the writer and join what it wrote to ``path``; returns the frames in ``path``."""
        if self.writer is not None:
            writer, self.writer = self.writer, None
            writer.close()
            if writer.path == self.part:
                listing = self.path.with_name(self.path.stem + ".parts.txt")
                listing.write_text("".join(f"file '{p.resolve()}'\n" for p in (self.path, self.part)))
                try:
                    _remux(["-f", "concat", "-safe", "0", "-i", str(listing)], self.path)
                finally:
                    listing.unlink(missing_ok=True)
                self.part.unlink()
            with open(self.path, "rb") as f:  # on disk before a checkpoint counts its frames
                os.fsync(f.fileno())
            self.sealed = self.frames
        return self.sealed

    def close(self) -> None:
        self.seal()
