"""What the statistical tests share: a mean over seeds against a reference, at a fixed
significance, and the smallest error such a comparison detects.

Every statistical test compares the mean of m per-seed values (or of m paired differences,
when two runs start from the same state) with a reference, and fails when they differ by
more than ``t_limit(m)`` standard errors: Student's t at the two-sided significance ALPHA
(that of 3 sigma for a normal variable), since the standard error is estimated from the
same m values. An error of size ``detectable(se, m)`` is then caught with a probability of
about 95 %.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

ALPHA = 0.0027   # two-sided: the tail beyond 3 sigma of a normal variable
POWER = 0.95     # the probability with which ``detectable`` errors are caught


def t_limit(count: int) -> float:
    """Standard errors a mean of ``count`` values may stray at significance ALPHA."""
    return float(stats.t.ppf(1.0 - ALPHA / 2.0, count - 1))


def mean_and_error(values) -> tuple[float, float]:
    """The mean and its standard error (ddof = 1)."""
    values = np.asarray(values, dtype=float)
    return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))


def detectable(standard_error: float, count: int) -> float:
    """The error caught with probability POWER: t_limit + the POWER quantile, in standard
    errors (a normal approximation of the non-central t)."""
    return (t_limit(count) + float(stats.norm.ppf(POWER))) * standard_error


def check_mean(values, expected: float, floor: float = 0.0, label: str = "",
               reference_error: float = 0.0) -> str:
    """Assert that the mean of ``values`` is within t_limit standard errors (the values', and
    a reference's own error added in quadrature) plus ``floor`` of ``expected``; returns the
    line it prints."""
    values = np.asarray(values, dtype=float)
    mean, err = mean_and_error(values)
    err = math.hypot(err, reference_error)
    limit = t_limit(len(values)) * err + floor
    line = (f"{label}: {mean:.6g} +- {err:.3g} against {expected:.6g} (difference {mean - expected:+.3g}, "
            f"limit {limit:.3g}; {len(values)} values, detects {detectable(err, len(values)) + floor:.3g})")
    print(line)
    assert abs(mean - expected) <= limit, line
    return line
