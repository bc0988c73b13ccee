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
