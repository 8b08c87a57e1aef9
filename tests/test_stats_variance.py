"""The Fligner-Killeen test without scipy.stats (pipeline.stats.variance), against scipy.stats.fligner
and a hand calculation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.stats.variance import fligner_killeen


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.uint64))


samples = st.lists(
    st.lists(
        st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False).map(lambda v: round(v, 1)),
        min_size=2,
        max_size=25,
    ),
    min_size=2,
    max_size=4,
)


@settings(max_examples=60, deadline=None)
@given(groups=samples)
def test_fligner_killeen_is_scipys_fligner_to_the_bit(groups):
    # rounding to 0.1 makes ties (average ranks) common
    with np.errstate(all="ignore"):  # equal values: zero variance of the scores, NaN
        ref = scipy.stats.fligner(*[np.array(g) for g in groups])
    stat, p = fligner_killeen(*groups)
    if math.isnan(ref.statistic):
        assert math.isnan(stat) and math.isnan(p)
    else:
        assert _bits(stat) == _bits(ref.statistic)
        assert _bits(p) == _bits(ref.pvalue)


def test_fligner_killeen_by_hand():
    # hand calculation: medians 2 and 20; absolute deviations (1, 0, 1) and (10, 0, 10);
    # pooled ranks with ties averaged: 0, 0 -> 1.5; 1, 1 -> 3.5; 10, 10 -> 5.5
    a, b = [1.0, 2.0, 3.0], [10.0, 20.0, 30.0]
    ranks = np.array([3.5, 1.5, 3.5, 5.5, 1.5, 5.5])
    scores = np.array([scipy.stats.norm.ppf(r / 14 + 0.5) for r in ranks])
    m1, m2, m = scores[:3].mean(), scores[3:].mean(), scores.mean()
    stat = (3 * (m1 - m) ** 2 + 3 * (m2 - m) ** 2) / scores.var(ddof=1)
    got, p = fligner_killeen(a, b)
    assert math.isclose(got, stat, rel_tol=1e-12)
    assert math.isclose(p, math.erfc(math.sqrt(stat / 2)), rel_tol=1e-12)  # chi2 upper tail, 1 df
    assert got > 0 and 0 < p < 1


def test_fligner_killeen_needs_two_samples():
    with pytest.raises(ValueError, match="two samples"):
        fligner_killeen([1.0, 2.0])
