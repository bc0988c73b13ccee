"""The event calendars of the engines' serial loops: tournament trees.

The binary tree (``play``, ``update``; stepped's): node k holds the earliest (time, sphere) of
its subtree; the leaves sit at ``leaves + i`` and the root (node 1) is the next event. Siblings
sit side by side, so each level of an update reads one cache line. The wide tree (``wide_*``,
below; edmd's) has eight children per node.
"""

import taichi as ti

f64a = ti.types.ndarray(dtype=ti.f64, ndim=1)
i32a = ti.types.ndarray(dtype=ti.i32, ndim=1)


@ti.func
def play(node, tree_time: f64a, tree_id: i32a):
    """Node ``node`` takes the earlier of its two children."""
    winner = 2 * node if tree_time[2 * node] <= tree_time[2 * node + 1] else 2 * node + 1
    tree_time[node] = tree_time[winner]
    tree_id[node] = tree_id[winner]


@ti.func
def update(i, value, tree_time: f64a, tree_id: i32a, leaves):
    """Sphere i's event time becomes ``value``; replay its matches up to the root.

    The winner so far is carried up in registers, so each level loads only the sibling's
    (time, id), at an address that does not depend on the matches below, and the chain from
    level to level is a compare and two selects (replaying with :func:`play`, which reloads
    the node just stored and then the winner, took about 15 % of the exact engine's time).
    Ties go to the left child, as in :func:`play`. Written without branches: the outcome of
    a match is unpredictable (with ``ti.select`` on the time LLVM emits a branch).
    """
    node = leaves + i
    tree_time[node] = value
    best_time = value
    best_id = i
    while node > 1:
        sibling = node ^ 1
        sibling_time = tree_time[sibling]
        sibling_id = tree_id[sibling]
        lost = (sibling_time < best_time) | ((node % 2 == 1) & (sibling_time == best_time))
        best_id = ti.select(lost, sibling_id, best_id)
        best_time = ti.min(sibling_time, best_time)  # a tie leaves the time as it is
        node >>= 1
        tree_time[node] = best_time
        tree_id[node] = best_id


# --------------------------------------------------------------------------- the wide tree
# edmd's calendar: a tournament of WIDTH = 8 children per node, so that a group of siblings'
# times fills one cache line and a million leaves need 7 levels above them instead of 20. Level
# 0 holds the leaves' times (leaf i at i), level l + 1 the earliest of each group of 8 of level
# l; ``times`` stores the levels one after another from ``offsets[l]`` (each padded to a whole
# group with inf), ``ids`` the leaf that wins each node of levels 1 and up (from offsets[l] -
# offsets[1]); the root is the one node of the last level. Ties go to the lower leaf, as in the
# binary tree above, so both name the same next event.
WIDTH = 8


def wide_offsets(leaves: int) -> list[int]:
    """Where each level of the wide tree over ``leaves`` leaves starts in ``times``, and (last
    entry) the size of ``times``."""
    offsets, count = [0], leaves
    while True:
        offsets.append(offsets[-1] + WIDTH * -(-count // WIDTH))
        if count == 1 and len(offsets) > 2:  # (at least one level above the leaves)
            return offsets
        count = -(-count // WIDTH)


@ti.func
def group_winner(base, times: f64a):
    """(earliest time, its index 0..7) of the group at ``base``; the lower index on a tie."""
    best = times[base]
    arg = 0
    for c in ti.static(range(1, WIDTH)):
        tc = times[base + c]
        arg = ti.select(tc < best, c, arg)
        best = ti.min(best, tc)
    return best, arg


@ti.func
def wide_update(i, value, times: f64a, ids: i32a, offsets: i32a, levels):
    """Leaf i's time becomes ``value``; replay its groups upwards until a node keeps its winner
    (then so do all above it)."""
    times[i] = value
    k = i
    for l in range(levels - 1):
        g = k // WIDTH
        base = offsets[l] + WIDTH * g
        best, arg = group_winner(base, times)
        winner = WIDTH * g + arg
        if l > 0:
            winner = ids[base + arg - offsets[1]]
        parent = offsets[l + 1] + g
        if times[parent] == best and ids[parent - offsets[1]] == winner:
            break
        times[parent] = best
        ids[parent - offsets[1]] = winner
        k = g


@ti.func
def wide_play(level, g, times: f64a, ids: i32a, offsets: i32a):
    """Node g of level ``level`` + 1 takes the winner of its group on level ``level``."""
    base = offsets[level] + WIDTH * g
    best, arg = group_winner(base, times)
    winner = WIDTH * g + arg
    if level > 0:
        winner = ids[base + arg - offsets[1]]
    times[offsets[level + 1] + g] = best
    ids[offsets[level + 1] + g - offsets[1]] = winner
