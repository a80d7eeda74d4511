"""Paired t-tests for the comparison of approaches (Table I): ``scipy.stats.ttest_rel``
over the pairs where both values are finite (a trajectory without a call has no time
until assistance)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import stats


class TTest(NamedTuple):
    t: float  # statistic of mean(a - b); nan if undefined
    p: float  # two-sided p-value; nan if undefined
    df: int  # degrees of freedom (pairs - 1)
    n: int  # pairs used (both values finite)
    mean_diff: float  # mean(a - b)


def paired_ttest(a, b) -> TTest:
    """Two-sided paired t-test of ``a`` against ``b`` over the pairs where both are
    finite. With all differences equal, ``t`` is ``+-inf`` (``p = 0``) or, if they
    are all 0, ``nan``; fewer than 2 pairs: ``nan``."""
    a = np.asarray(a, np.float64).reshape(-1)
    b = np.asarray(b, np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired_ttest: shapes differ, {a.shape} vs {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    n = int(d.size)
    mean = float(d.mean()) if n else float("nan")
    if n < 2:
        return TTest(float("nan"), float("nan"), max(n - 1, 0), n, mean)
    if float(d.std(ddof=1)) == 0.0:  # scipy divides by zero here; the limits are clear
        t = float("nan") if mean == 0.0 else math.copysign(math.inf, mean)
        return TTest(t, float("nan") if math.isnan(t) else 0.0, n - 1, n, mean)
    res = stats.ttest_rel(a[ok], b[ok])
    return TTest(float(res.statistic), float(res.pvalue), n - 1, n, mean)


__all__ = ["TTest", "paired_ttest"]
