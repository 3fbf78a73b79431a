"""Paired comparison of two planners over the same containers.

Each container is packed by every planner from the same arrival sequence with the same
placement-error and sensor-noise draws, so the per-container difference ``d_i = a_i - b_i``
removes what the containers share (how hard their items are). Its mean has the Student t
interval ``mean(d) +- t_{0.975, n-1} * std(d, ddof=1) / sqrt(n)``: the 95% confidence interval of
the mean difference, assuming the containers are independent draws and ``d`` roughly normal
(at n = 20 a skewed ``d`` still gives close to the nominal coverage).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class PairedDifference:
    """Mean of ``a - b`` over paired containers and its confidence interval (occupancy fractions)."""

    n: int
    mean: float
    low: float
    """Lower end of the interval (NaN below two containers)."""
    high: float
    confidence: float = 0.95

    @property
    def significant(self) -> bool:
        """The interval excludes zero."""
        return self.low > 0 or self.high < 0


def paired_difference(a: Sequence[float], b: Sequence[float], confidence: float = 0.95) -> PairedDifference:
    """The t-interval of ``mean(a - b)``; ``a[i]`` and ``b[i]`` are the same container packed two ways.

    With every difference equal the interval is that value (no spread); below two pairs it is NaN.
    """
    a_, b_ = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a_.shape != b_.shape or a_.ndim != 1:
        raise ValueError(f"paired_difference: expected two equally long sequences, got {a_.shape} and {b_.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"paired_difference: confidence must lie in (0, 1), got {confidence}")
    d = a_ - b_
    n = d.size
    if n == 0:
        return PairedDifference(0, math.nan, math.nan, math.nan, confidence)
    mean = float(d.mean())
    if n < 2:
        return PairedDifference(n, mean, math.nan, math.nan, confidence)
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * d.std(ddof=1) / math.sqrt(n))
    return PairedDifference(n, mean, mean - half, mean + half, confidence)
