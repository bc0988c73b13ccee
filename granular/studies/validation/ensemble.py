"""Ensembles over seeds: group the runs, stack their records, means with standard errors."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

# a run is flagged as no longer homogeneous beyond these (see jobs.homogeneity)
DENSITY_INDEX_LIMIT = 2.0
FLOW_INDEX_LIMIT = 2.0


def by_group(results: list[dict]) -> dict[str, list[dict]]:
    """Runs by group, each list sorted by seed; runs that stopped with an error are kept."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in results:
        groups[r["job"]["group"]].append(r)
    return {g: sorted(rs, key=lambda r: r["job"]["seed"]) for g, rs in groups.items()}


def stack(runs: list[dict], key: str) -> np.ndarray:
    """(seeds, points) array of one recorded quantity, cut to the shortest run."""
    rows = [np.asarray(r["rows"][key], dtype=float) for r in runs]
    length = min(len(x) for x in rows)
    return np.stack([x[:length] for x in rows])


def mean_error(values, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error of the mean over ``axis`` (nan error for a single seed)."""
    a = np.asarray(values, dtype=float)
    n = a.shape[axis]
    mean = a.mean(axis=axis)
    err = a.std(axis=axis, ddof=1) / math.sqrt(n) if n > 1 else np.full_like(mean, math.nan)
    return mean, err


def pm(mean: float, err: float, digits: int = 4) -> str:
    """'m +- e' with ``digits`` significant digits for the mean."""
    if not math.isfinite(err):
        return f"{mean:.{digits}g}"
    return f"{mean:.{digits}g} +- {err:.2g}"


def homogeneous(runs: list[dict]) -> tuple[bool, float, float]:
    """(all runs homogeneous to the end, largest density index, largest flow index); runs
    without positions (DSMC) are homogeneous by construction (indices NaN)."""
    runs = [r for r in runs if "density_index" in r["rows"]]
    if not runs:
        return True, math.nan, math.nan
    density = max(max(r["rows"]["density_index"]) for r in runs)
    flow = max(max(r["rows"]["flow_index"]) for r in runs)
    return density < DENSITY_INDEX_LIMIT and flow < FLOW_INDEX_LIMIT, density, flow


def onset(runs: list[dict], axis_key: str = "time") -> float:
    """The first recorded point (in ``axis_key``) at which any run is no longer homogeneous."""
    first = math.inf
    for r in runs:
        rows = r["rows"]
        if "density_index" not in rows:
            continue
        for x, d, f in zip(rows[axis_key], rows["density_index"], rows["flow_index"]):
            if d >= DENSITY_INDEX_LIMIT or f >= FLOW_INDEX_LIMIT:
                first = min(first, x)
                break
    return first


def incomplete_note(done: int, planned: int) -> str:
    return "" if done >= planned else f"*Incomplete: {done} of {planned} runs finished.*\n\n"
