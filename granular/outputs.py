"""A run's output folder: which files are a run's, never overwriting them unasked, safe writes,
and what a write fault is (docs/checkpoints.md).

- :func:`run_outputs` names the outputs of a run found in a folder; ``granular run`` refuses a
  folder that holds any (:class:`OutputsExist`) unless told to remove them (:func:`clear_outputs`).
- :func:`write_text_safely` writes a file whole or not at all (temporary file, flush, fsync,
  rename).
- :class:`SpaceReserve` keeps a few MiB of the folder's disk: given back when a write fails for
  want of space, it lets the files already open be flushed and closed whole.
- :func:`write_fault` tells a failed write (no space, read-only, no permission, I/O error) from
  other errors, also in h5py's errors, which carry the errno only in their text.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from pathlib import Path

from .checkpoint import CURRENT, PREVIOUS, fsync_folder

# what a run writes into its folder (files and folders); nothing else there is touched
OUTPUT_NAMES = ("log.h5", "summary.json", "energy.png", "snapshots.h5md", "snapshots.gsd", "movie.mp4",
                "movie.part.mp4", "movie.ffmpeg.log", "movie.part.ffmpeg.log", "final.png", "frames",
                "stills", "analysis.h5", CURRENT, PREVIOUS)
RESERVE_NAME = ".granular-reserve"
RESERVE_BYTES = 8 << 20
FAULT_ERRNOS = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
                errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
                errno.EPERM: "operation not permitted", errno.EIO: "input/output error"}


class OutputsExist(RuntimeError):
    """The output folder already holds a run's outputs (the message says how to go on)."""


def run_outputs(folder: Path) -> list[str]:
    """The names in ``folder`` that are a run's outputs."""
    folder = Path(folder)
    return [name for name in OUTPUT_NAMES if (folder / name).exists()]


def refuse_existing(folder: Path) -> None:
    """Raise :class:`OutputsExist` if ``folder`` holds a run's outputs."""
    found = run_outputs(folder)
    if found:
        go_on = f"go on with `granular resume {folder}`" if (Path(folder) / CURRENT).exists() or \
            (Path(folder) / PREVIOUS).exists() else "it holds no checkpoint to go on from"
        raise OutputsExist(f"{folder} already holds a run's outputs ({', '.join(found)}); {go_on}, "
                           f"or start afresh with --overwrite (which removes them first)")


def clear_outputs(folder: Path) -> None:
    """Remove a run's outputs from ``folder`` (and nothing else)."""
    folder = Path(folder)
    for name in run_outputs(folder):
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def write_text_safely(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


class SpaceReserve:
    """A few MiB written into the output folder at the start of a run and given back (removed)
    when a write there fails, so that what is open can still be flushed and closed whole."""

    def __init__(self, folder: Path, size: int = RESERVE_BYTES):
        self.path = Path(folder) / RESERVE_NAME
        with open(self.path, "wb") as f:
            try:
                os.posix_fallocate(f.fileno(), 0, size)
            except (AttributeError, OSError) as err:
                if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise
                f.write(b"\0" * size)
            f.flush()

    def release(self) -> None:
        self.path.unlink(missing_ok=True)


_ERRNO_IN_TEXT = re.compile(r"errno = (\d+)")


def write_fault(err: BaseException) -> str | None:
    """What kind of write fault ``err`` is ('no space left on device', ...), or None if it is
    none: an OSError with one of FAULT_ERRNOS, or an error whose text carries such an errno
    (h5py raises RuntimeError with ``errno = 28`` in its message)."""
    number = getattr(err, "errno", None)
    if number is None:
        match = _ERRNO_IN_TEXT.search(str(err))
        number = int(match.group(1)) if match else None
    if number in FAULT_ERRNOS:
        return FAULT_ERRNOS[number]
    if isinstance(err, RuntimeError) and "No space left on device" in str(err):
        return FAULT_ERRNOS[errno.ENOSPC]
    return None
