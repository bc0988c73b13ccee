"""Periodic cells, shared by both engines' cell scans (edmd's cell lists, stepped's list build)."""

import taichi as ti


@ti.func
def wrap(x, ncell, L):
    """A neighbour cell coordinate (one cell outside [0, ncell) at most) wrapped into the box,
    and the image shift that brings that cell's positions (in [0, L)) next to the origin cell."""
    shift = 0.0
    if x < 0:
        x += ncell
        shift = -L
    elif x >= ncell:
        x -= ncell
        shift = L
    return x, shift
