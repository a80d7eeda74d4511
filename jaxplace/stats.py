"""Paired t-tests for the comparison of approaches (Table I), in plain numpy.

The two-sided p-value of Student's t with ``df`` degrees of freedom is
``I_x(df / 2, 1 / 2)`` with ``x = df / (df + t^2)``, the regularised incomplete
beta function, evaluated here by its continued fraction (Lentz's method), so no
scipy is needed at run time (the tests check it against ``scipy.stats``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class TTest(NamedTuple):
    t: float  # statistic of mean(a - b); nan if undefined
    p: float  # two-sided p-value; nan if undefined
    df: int  # degrees of freedom (pairs - 1)
    n: int  # pairs used (both values finite)
    mean_diff: float  # mean(a - b)


def _betacf(a: float, b: float, x: float, max_iter: int = 300, eps: float = 1e-15) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, max_iter + 1):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta ``I_x(a, b)`` for ``a, b > 0``, ``0 <= x <= 1``."""
    if a <= 0 or b <= 0 or not 0.0 <= x <= 1.0:
        raise ValueError("betainc: need a, b > 0 and 0 <= x <= 1")
    if x == 0.0 or x == 1.0:
        return x
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(log_front)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_sf2(t: float, df: float) -> float:
    """Two-sided tail probability ``P(|T| >= |t|)`` of Student's t with ``df`` dof."""
    if math.isnan(t) or df <= 0:
        return float("nan")
    if math.isinf(t):
        return 0.0
    return min(1.0, betainc(df / 2.0, 0.5, df / (df + t * t)))


def paired_ttest(a, b) -> TTest:
    """Two-sided paired t-test of ``a`` against ``b`` over the pairs where both are
    finite (e.g. trajectories without a call have no time until assistance).

    As ``scipy.stats.ttest_rel``: ``t = mean(d) / (std(d, ddof=1) / sqrt(n))``; with
    all differences equal, ``t`` is ``+-inf`` (``p = 0``) or, if they are all 0,
    ``nan``. Fewer than 2 pairs: ``nan``.
    """
    a = np.asarray(a, np.float64).reshape(-1)
    b = np.asarray(b, np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired_ttest: shapes differ, {a.shape} vs {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    n = int(d.size)
    if n < 2:
        return TTest(float("nan"), float("nan"), max(n - 1, 0), n, float(d.mean()) if n else float("nan"))
    mean = float(d.mean())
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        t = float("nan") if mean == 0.0 else math.copysign(math.inf, mean)
    else:
        t = mean / (sd / math.sqrt(n))
    return TTest(t, t_sf2(t, n - 1), n - 1, n, mean)
