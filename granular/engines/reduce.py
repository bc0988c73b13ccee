"""Parallel reductions and prefix sums whose results do not depend on thread timing.

Floating-point sums depend on their order, and a parallel loop hands its items to threads in
an order that changes from run to run. These helpers therefore cut the items into a fixed
number of chunks that depends only on the count (:func:`chunk_count`), reduce each chunk
serially in index order (the chunks themselves in parallel), and combine the chunk results
serially in chunk order: the same bits on any number of threads. Integer prefix sums and
maxima are exact in any order; they use the same chunking so that no step is serial over
all the items.

Each function is a ``ti.func`` holding top-level loops, so that inlined at a kernel's top
level each loop is a parallel task; ``chunk`` is a scratch array of at least
``2 * MAX_CHUNKS + 2`` values.
"""

import taichi as ti

MAX_CHUNKS = 4096
MIN_CHUNK = 4096  # items a chunk holds at least (beyond the first 64 chunks)


def chunk_count(n: int) -> int:
    """Chunks for n items: 64 (work for up to 64 threads) up to MAX_CHUNKS for large n (a GPU)."""
    return int(min(MAX_CHUNKS, max(64, n // MIN_CHUNK)))


@ti.func
def chunks_of(n):
    """The device side of :func:`chunk_count`."""
    return ti.min(MAX_CHUNKS, ti.max(64, n // MIN_CHUNK))


@ti.func
def top2(m1, m2, d):
    """(m1, m2) the two largest values seen (as a multiset) after seeing d."""
    if d > m1:
        m2 = m1
        m1 = d
    elif d > m2:
        m2 = d
    return m1, m2


@ti.func
def exclusive_scan(go, count: ti.template(), start: ti.template(), m, chunk: ti.template()):
    """start[c] = count[0] + ... + count[c - 1] for c <= m (start has m + 1 entries), if go
    (0 or 1): the counts per chunk, their running sum over the chunks, then each chunk's own
    sum from its offset."""
    nch = chunks_of(m)
    per = (m + nch - 1) // nch
    for k in range(go * nch):
        s = 0
        for c in range(k * per, ti.min(m, (k + 1) * per)):
            s += count[c]
        chunk[k] = s
    if go:
        run = 0
        for k in range(nch):
            s = chunk[k]
            chunk[k] = run
            run += s
        start[m] = run
    for k in range(go * nch):
        s = chunk[k]
        for c in range(k * per, ti.min(m, (k + 1) * per)):
            start[c] = s
            s += count[c]
