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
    """Sphere i's event time becomes ``value``; replay its matches up to the root."""
    node = leaves + i
    tree_time[node] = value
    while node > 1:
        node >>= 1
        play(node, tree_time, tree_id)
