"""Checks on sphere configurations that do not use any engine's own neighbour search: the
closest pair by a periodic KD-tree (scipy), for the overlap checks of both engines."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def closest_distance(positions: np.ndarray, box_length: float) -> float:
    """The smallest nearest-image distance between two sphere centres."""
    wrapped = np.mod(np.asarray(positions, dtype=float), box_length)
    wrapped[wrapped >= box_length] = 0.0  # np.mod may round up to the box edge
    distance, _ = cKDTree(wrapped, boxsize=box_length).query(wrapped, k=2)
    return float(distance[:, 1].min())


def state_closest_distance(state) -> float:
    """closest_distance of a synchronised granular State."""
    return closest_distance(state.wrapped_position(), state.box_length)
