"""pipeline.measures.complexity: sample entropy against a brute-force count and the analytic
value for independent normal samples; DFA exponents of white noise (0.5) and a random walk
(1.5)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sst

from pipeline.errors import InputError
from pipeline.measures import complexity
from pipeline.measures.complexity import _match_counts, antropy_scales, dfa, sample_entropy


def _sampen_brute(x, m, r):
    """Richman & Moorman's definition counted pair by pair (hand check)."""
    n = len(x)
    tol = r * np.std(x)
    b = a = 0
    for i in range(n - m):
        for j in range(i + 1, n - m):
            if max(abs(x[i + k] - x[j + k]) for k in range(m)) <= tol:
                b += 1
                if abs(x[i + m] - x[j + m]) <= tol:
                    a += 1
    return -math.log(a / b)


def test_sample_entropy_equals_the_brute_force_count():
    rng = np.random.default_rng(2000)
    for m in (1, 2, 3):
        x = np.cumsum(rng.normal(size=80))
        assert sample_entropy(x, m=m, r=0.2) == pytest.approx(_sampen_brute(x, m, 0.2))


def test_sample_entropy_of_white_noise_is_analytic():
    # iid N(0, s^2): A / B = P(|x - y| <= r) = 2 Phi(r / (s sqrt 2)) - 1 (r = 0.2 s: 2.1851)
    ref = -math.log(2 * sst.norm.cdf(0.2 / math.sqrt(2)) - 1)
    assert ref == pytest.approx(2.1851, abs=1e-4)
    rng = np.random.default_rng(7)
    x = rng.normal(size=(4, 4000))
    se = sample_entropy(x, m=2, r=0.2)
    assert se.shape == (4,)
    assert se.mean() == pytest.approx(ref, abs=0.05)


def test_sample_entropy_regular_series_is_low_and_absolute_r():
    t = np.arange(3000) / 100
    s = np.sin(2 * np.pi * t)
    assert sample_entropy(s) < 0.5  # a pure tone is predictable
    x = np.random.default_rng(1).normal(size=2000)
    assert sample_entropy(3 * x, r=0.6, r_absolute=True) == pytest.approx(
        sample_entropy(x, r=0.2 / x.std()), rel=1e-9
    )  # scale invariance
    assert np.isnan(sample_entropy(np.ones(50)))


def test_dfa_white_noise_and_random_walk():
    # Peng et al. 1994: alpha = 0.5 for white noise, 1.5 for its cumulative sum
    rng = np.random.default_rng(11)
    w = rng.normal(size=(6, 8000))
    a_w = dfa(w)
    a_rw = dfa(np.cumsum(w, axis=-1))
    assert a_w.mean() == pytest.approx(0.5, abs=0.04)
    assert a_rw.mean() == pytest.approx(1.5, abs=0.06)
    alpha, sc, fl = dfa(w[0], scales=antropy_scales(8000), return_fluctuation=True)
    assert sc[0] == 4 and sc[-1] <= 800 and fl.shape == sc.shape
    assert alpha == pytest.approx(0.5, abs=0.06)


def test_dfa_checks_scales():
    with pytest.raises(InputError, match="scales"):
        dfa(np.random.default_rng(0).normal(size=100), scales=[2, 500])


def test_agrees_with_antropy_where_installed():
    # antropy is not a dependency (see the module docstring); where it is installed, the
    # two must agree with antropy's fixed choices
    ant = pytest.importorskip("antropy")
    rng = np.random.default_rng(3)
    for x in (rng.normal(size=2000), np.cumsum(rng.normal(size=2000))):
        assert sample_entropy(x) == pytest.approx(ant.sample_entropy(x), rel=1e-9)
        assert dfa(x, scales=antropy_scales(len(x))) == pytest.approx(
            ant.detrended_fluctuation(x), rel=1e-9
        )


@settings(max_examples=80, deadline=None)
@given(
    q=st.lists(st.integers(-4, 4), min_size=12, max_size=60),
    m=st.integers(1, 3),
    r_q=st.integers(1, 3),
)
def test_template_counts_include_ties_at_the_tolerance_like_the_pair_count(q, m, r_q):
    """Quantised series (steps of 0.1, like a force plate's) with an absolute tolerance of a
    whole number of steps: many template pairs sit exactly at the tolerance, and the k-d tree
    count (B, A) must include them (``<=``) exactly as the pair-by-pair definition does, both
    when the tree lists the pairs and when it counts them (long series)."""
    x = np.asarray(q, float) * 0.1
    tol = r_q * 0.1
    b = a = 0
    n = len(x)
    for i in range(n - m):  # Richman & Moorman's definition, pair by pair (hand check)
        for j in range(i + 1, n - m):
            if max(abs(x[i + k] - x[j + k]) for k in range(m)) <= tol:
                b += 1
                a += abs(x[i + m] - x[j + m]) <= tol
    assert _match_counts(x, m, tol) == (b, a)
    keep = complexity.PAIR_LIST_MAX
    try:
        complexity.PAIR_LIST_MAX = 0  # the counting path of series longer than the limit
        assert _match_counts(x, m, tol) == (b, a)
    finally:
        complexity.PAIR_LIST_MAX = keep


def test_batched_sample_entropy_equals_one_series_at_a_time(monkeypatch):
    """Several long series (beyond PAIR_LIST_MAX: the k-d tree's count) are counted two at a
    time (threads); each value must equal the series' own single call (the serial path), bit
    for bit."""
    monkeypatch.setattr(complexity, "PAIR_LIST_MAX", 1000)
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.normal(size=(5, 1500)), axis=1)
    x[2] = 1.0  # constant: NaN, skipped by the count
    from pipeline import alongside

    with alongside.allow(1):  # a spare CPU: two threads where the machine has two
        got = sample_entropy(np.diff(x, axis=1), m=2, r=0.2)
    one = [sample_entropy(np.diff(row), m=2, r=0.2) for row in x]
    np.testing.assert_array_equal(got, np.array(one))
    assert np.isnan(got[2]) and np.isfinite(got[[0, 1, 3, 4]]).all()


def test_bit_counts_equal_the_tree_count():
    """The bit-set count (series up to PAIR_LIST_MAX templates) against the k-d tree's
    count_neighbors (the path of longer series) on sway-like increments and on a quantised
    series with many ties at the tolerance; the lengths span several row blocks, and 642
    samples with m = 2 leave exactly 640 template starts (a whole number of 64-bit words)."""
    from pipeline.measures.complexity import _bit_counts

    rng = np.random.default_rng(11)
    walk = np.diff(np.cumsum(rng.normal(size=1201)))
    steps = np.round(rng.normal(size=900) * 3) * 0.1  # force-plate-like steps of 0.1
    whole = rng.normal(size=642)
    keep = complexity.PAIR_LIST_MAX
    cases = ((walk, 0.2 * walk.std()), (steps, 0.2), (steps, 0.3), (whole, 0.2 * whole.std()))
    for x, tol in cases:
        for m in (1, 2, 3):
            try:
                complexity.PAIR_LIST_MAX = 0  # the tree's count
                tree = _match_counts(x, m, tol)
            finally:
                complexity.PAIR_LIST_MAX = keep
            assert tree[0] > tree[1] > 0
            assert _bit_counts(x, m, tol) == tree


def test_bit_shift_moves_every_bit_down_across_words():
    """_shift_down against Python's integer shift of the same bits (hand check: the words
    read as one little-endian integer), for shifts within a word, of whole words and both."""
    from pipeline.measures.complexity import _shift_down

    rng = np.random.default_rng(5)
    words = rng.integers(0, 2**63, size=7, dtype=np.uint64) * np.uint64(2) + np.uint64(1)
    whole = sum(int(w) << (64 * k) for k, w in enumerate(words))
    for s in (1, 2, 31, 63, 64, 65, 130, 447):
        got = _shift_down(words, s)
        want = whole >> s
        assert [int(w) for w in got] == [(want >> (64 * k)) & (2**64 - 1) for k in range(7)]
