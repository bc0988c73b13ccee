"""The event calendar of both engines' serial loops: a complete binary tournament tree.

Node k holds the earliest (time, sphere) of its subtree; the leaves sit at ``leaves + i``
and the root (node 1) is the next event. Siblings sit side by side, so each level of an
update reads one cache line.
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
