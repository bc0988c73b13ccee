"""Large per-sphere arrays backed by transparent huge pages (docs/performance.md, edmd).

An event touches a few cache lines at random places in arrays of hundreds of megabytes; with
4 KiB pages nearly every such access also misses the address-translation cache, whose 2048
entries cover 8 MiB. Backed by 2 MiB pages, the same entries cover 4 GiB. Linux gives huge
pages to memory that asks for them (``madvise(MADV_HUGEPAGE)``, the default policy of most
distributions) and, since 6.1, turns memory already written into huge pages on request
(``MADV_COLLAPSE``). Both are hints: where they are not available nothing changes but speed.
"""

from __future__ import annotations

import ctypes
import sys

import taichi as ti

MADV_HUGEPAGE = 14
MADV_COLLAPSE = 25
HUGE_PAGE = 2 << 20
SMALLEST = 8 << 20  # arrays smaller than this stay as they are (they fit the caches' reach)

_libc = None


def _madvise(start: int, length: int, advice: int) -> bool:
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
    return _libc.madvise(ctypes.c_void_p(start), ctypes.c_size_t(length), advice) == 0


def advise_huge_pages(*arrays) -> int:
    """Ask for huge pages under each large Taichi CPU ndarray (the whole 2 MiB pages inside
    it); returns the bytes advised. Does nothing off Linux, on a GPU, or for small arrays."""
    if not sys.platform.startswith("linux"):
        return 0
    runtime = ti.lang.impl.get_runtime()
    if runtime.prog is None or ti.lang.impl.current_cfg().arch != ti.cpu:
        return 0
    done = 0
    for a in arrays:
        size = a._get_nelement() * a._get_element_size()
        if size < SMALLEST:
            continue
        start = runtime.prog.get_ndarray_data_ptr_as_int(a.arr)
        first = (start + HUGE_PAGE - 1) // HUGE_PAGE * HUGE_PAGE
        last = (start + size) // HUGE_PAGE * HUGE_PAGE
        if last <= first:
            continue
        if _madvise(first, last - first, MADV_HUGEPAGE):
            _madvise(first, last - first, MADV_COLLAPSE)  # pages already written; may decline
            done += last - first
    return done
