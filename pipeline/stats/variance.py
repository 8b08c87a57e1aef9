"""Tests of equal variances that need no ``scipy.stats`` import (1-2 s in a stage that uses
nothing else of it)."""

from __future__ import annotations

import math

import numpy as np


def fligner_killeen(*samples) -> tuple[float, float]:
    """Fligner-Killeen test of equal variances (median-centred): the statistic and p-value
    of ``scipy.stats.fligner(*samples)``, the same numbers (Conover, Johnson & Johnson
    1981, as scipy implements it: the absolute deviations from each sample's median ranked
    together, average ranks for ties, scores ``ndtri(rank / (2 (N + 1)) + 1/2)``, the
    statistic ``sum n_i (mean_i - mean)^2 / var`` of the scores and the chi-squared
    upper tail with ``k - 1`` degrees of freedom), by the same numpy and ``scipy.special``
    operations in the same order.

    It needs only ``scipy.special``, not ``scipy.stats``, whose import takes 1-2 s in a
    stage that uses nothing else of it. Samples are 1-D arrays of finite values.
    """
    from scipy import special

    k = len(samples)
    if k < 2:
        raise ValueError("the Fligner-Killeen test needs at least two samples")
    xs = [np.asarray(x, dtype=float) for x in samples]
    if any(x.size == 0 for x in xs):
        return math.nan, math.nan
    ni = [x.shape[-1] for x in xs]
    N = sum(ni)
    dev = np.concatenate([np.abs(x - np.median(x, axis=-1, keepdims=True)) for x in xs])
    # average ranks (1-based) of the pooled deviations, as scipy's rankdata(method="average")
    j = np.argsort(dev, kind="stable")
    y = dev[j]
    first = np.concatenate([[True], y[:-1] != y[1:]])
    idx = np.arange(N)[first]
    counts = np.diff(idx, append=N)
    ordinal = np.arange(1, N + 1, dtype=float)
    r_sorted = np.repeat(ordinal[first] + (counts.astype(float) - 1) / 2, counts)
    ranks = np.empty(N)
    ranks[j] = r_sorted
    a = special.ndtri(ranks / (2 * (N + 1.0)) + 0.5)
    splits = np.cumsum([0, *ni])
    abar_i = [np.mean(a[s:e], axis=-1) for s, e in zip(splits[:-1], splits[1:])]
    abar = np.mean(a, axis=-1)
    v2 = np.var(a, axis=-1, ddof=1)
    with np.errstate(invalid="ignore", divide="ignore"):  # all deviations tied: NaN
        stat = sum(n * (m - abar) ** 2 for n, m in zip(ni, abar_i)) / v2
    return float(stat), float(special.chdtrc(float(k - 1), stat))
