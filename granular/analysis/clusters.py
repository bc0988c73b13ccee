"""Clusters by two criteria (docs/clustering.md), and their size distribution.

* Grid: cells whose density is above ``threshold`` times the mean (the cells of
  :mod:`.fields`), connected through faces across the periodic boundaries
  (``scipy.ndimage.label``, the labels that meet at the box faces merged); a cluster's size is
  the number of spheres in its cells.
* Particles: spheres with at least ``min_neighbours`` others closer than ``distance``, joined
  when closer than ``distance`` (``freud.cluster.Cluster``)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def periodic_labels(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components (face neighbours) of a boolean 3-d array with periodic edges.

    Args:
        mask: (M, M, M) bool.
    Returns:
        (labels (M, M, M), 0 outside, 1..count inside; count)."""
    labels, count = ndimage.label(mask)
    if count == 0:
        return labels, 0
    a, b = [], []
    for axis in range(3):
        first = np.take(labels, 0, axis=axis).ravel()
        last = np.take(labels, -1, axis=axis).ravel()
        both = (first > 0) & (last > 0)
        a.append(first[both])
        b.append(last[both])
    a, b = np.concatenate(a), np.concatenate(b)
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(count + 1, count + 1))
    _, merged = connected_components(graph, directed=False)
    # renumber: background stays 0, the merged components 1..m
    inside = np.unique(merged[1:])
    renumber = np.zeros(merged.max() + 1, dtype=np.int64)
    renumber[inside] = np.arange(1, len(inside) + 1)
    table = renumber[merged]
    table[0] = 0
    return table[labels], len(inside)


def grid_clusters(counts: np.ndarray, threshold: float = 2.0) -> np.ndarray:
    """Sizes (spheres) of the clusters of cells denser than ``threshold`` times the mean.

    Args:
        counts: (M, M, M) spheres per cell.
        threshold: density criterion, over the mean count.
    Returns:
        sizes, int array, largest first."""
    mean = counts.sum() / counts.size
    labels, count = periodic_labels(counts > threshold * mean)
    if count == 0:
        return np.zeros(0, dtype=np.int64)
    sizes = np.bincount(labels.ravel(), weights=counts.ravel(), minlength=count + 1)[1:]
    return np.sort(sizes.astype(np.int64))[::-1]


def particle_clusters(position: np.ndarray, box_length: float, distance: float = 1.2,
                      min_neighbours: int = 4) -> np.ndarray:
    """Sizes of the clusters of spheres with at least ``min_neighbours`` neighbours within
    ``distance``, joined when closer than ``distance`` (freud).

    Args:
        position: (N, 3) in [0, L).
        box_length: L.
        distance: neighbour distance (diameters).
        min_neighbours: the spheres taken part.
    Returns:
        sizes, largest first."""
    import freud

    box = freud.box.Box.cube(box_length)
    points = (np.asarray(position) - 0.5 * box_length).astype(np.float32)
    points = box.wrap(points)
    query = freud.locality.AABBQuery(box, points)
    nlist = query.query(points, {"r_max": distance, "exclude_ii": True}).toNeighborList()
    neighbours = np.bincount(nlist.query_point_indices, minlength=len(points))
    dense = np.flatnonzero(neighbours >= min_neighbours)
    if len(dense) == 0:
        return np.zeros(0, dtype=np.int64)
    cl = freud.cluster.Cluster()
    cl.compute((box, points[dense]), neighbors={"r_max": distance})
    sizes = np.bincount(cl.cluster_idx)
    return np.sort(sizes[sizes > 0].astype(np.int64))[::-1]


def size_histogram(sizes: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clusters by size in bins doubling in size: edges 1, 2, 4, ... up to n.

    Args:
        sizes: cluster sizes.
        n: spheres in all.
    Returns:
        (edges (b + 1,), clusters per bin (b,), share of the spheres in each bin (b,))."""
    top = max(1, int(np.ceil(np.log2(max(n, 2))))) + 1
    edges = 2.0 ** np.arange(top + 1)
    number, _ = np.histogram(sizes, bins=edges)
    mass, _ = np.histogram(sizes, bins=edges, weights=sizes)
    return edges, number.astype(np.float64), mass / n
