"""Circularity statistics (pipeline/stats/circularity.py).

References: numpy eigenvalues for Mauchly's W (hand formula 4λ1λ2/(λ1+λ2)²); the chi-square
distribution's size under the null (scipy.stats.binomtest on simulated rejections); the AR(1)
integrated autocorrelation time (1+φ)/(1-φ); Pearson's chi-square computed by hand from the
contingency table; scipy.stats.gaussian_kde's Scott factor n^(-1/5).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sst

from pipeline.stats import circularity as circ


def _rng(seed):
    return np.random.default_rng(np.random.SeedSequence(seed))


def test_sphericity_statistic_matches_eigenvalue_formula():
    rng = _rng(1)
    y, p = rng.normal(0, 0.2, 300), rng.normal(0, 0.3, 300)
    t = circ.isotropy_test(y, p, n_eff=None)
    lam = np.linalg.eigvalsh(np.cov(np.vstack([y, p])))
    w = 4 * lam[0] * lam[1] / (lam.sum() ** 2)
    # Bartlett-corrected -(n - 1 - (2p²+p+2)/(6p)) ln W with p = 2
    assert t.statistic == pytest.approx(-(300 - 1 - 12 / 12) * np.log(w), rel=1e-12)
    assert t.df == 2 and t.p == pytest.approx(sst.chi2.sf(t.statistic, 2), rel=1e-12)
    assert t.effect_size == pytest.approx(np.sqrt(lam[0] / lam[1]), rel=1e-12)


def test_size_under_null_and_power_against_an_ellipse():
    rng = _rng(2)
    rej = sum(
        circ.isotropy_test(*rng.normal(0, 1, (2, 60)), n_eff=None).p < 0.05 for _ in range(600)
    )
    # the rejection rate is consistent with 5 % (binomial test, two-sided, generous alpha)
    assert sst.binomtest(rej, 600, 0.05).pvalue > 0.001
    # an ellipse with SD ratio 1.6 is rejected nearly always with 200 independent samples
    rej2 = sum(
        circ.isotropy_test(rng.normal(0, 1, 200), rng.normal(0, 1.6, 200), n_eff=None).p < 0.05
        for _ in range(100)
    )
    assert rej2 >= 95
    # a rotated ellipse (correlated yaw and pitch, equal SDs) is not circular either
    z = rng.normal(0, 1, (200, 2)) * [1.0, 0.5]
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    zr = z @ np.array([[c, -s], [s, c]]).T
    assert abs(circ.sd_ratio(*zr.T) - 1) < 0.25 and circ.pitch_yaw_correlation(*zr.T) > 0.4
    assert circ.isotropy_test(*zr.T, n_eff=None).p < 1e-6


def _ar1(rng, phi, n, sd=1.0):
    e = rng.normal(0, sd * np.sqrt(1 - phi**2), n)
    x = np.empty(n)
    x[0] = rng.normal(0, sd)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


def test_autocorrelation_time_and_corrected_size():
    rng = _rng(3)
    phi = 0.9
    taus = [circ.integrated_autocorrelation_time(_ar1(rng, phi, 20000)) for _ in range(5)]
    assert np.mean(taus) == pytest.approx((1 + phi) / (1 - phi), rel=0.1)  # = 19
    # circular AR(1) scatter: the naive test over-rejects, the corrected one holds its size
    naive = corr = 0
    for _ in range(200):
        y, p = _ar1(rng, phi, 1500), _ar1(rng, phi, 1500)
        naive += circ.isotropy_test(y, p, n_eff=None).p < 0.05
        corr += circ.isotropy_test(y, p).p < 0.05
    assert naive > 30  # far above 5 % of 200
    assert corr < 25  # near 5 % (binomial 97.5 % quantile is ~16; tau is estimated)


def test_table_fraction_and_modes():
    rng = _rng(4)
    rows = []
    for d in range(40):
        aniso = d >= 30  # ten datasets made elliptical on purpose
        y = rng.normal(0, 0.2, 400)
        p = rng.normal(0, 0.2 * (2.0 if aniso else 1.0), 400)
        rows.append(pd.DataFrame({"dataset": d, "yaw_deg": y, "pitch_deg": p}))
    data = pd.concat(rows)
    tab = circ.circularity_table(data, "dataset", n_eff=None)
    assert len(tab) == 40
    assert tab.loc[tab.dataset >= 30, "circular"].sum() == 0
    frac = circ.circular_fraction(tab)
    # 30 circular datasets of n = 400: the lower 90 % bound of the axis ratio is above 0.8 for
    # most (SE of ln a = 0.05; the sample ratio of a circle is biased a little below 1)
    assert 0.55 <= frac <= 0.75 + 1e-12
    np.testing.assert_allclose(
        tab.correlation[:3],
        [np.corrcoef(g.yaw_deg, g.pitch_deg)[0, 1] for _, g in data.groupby("dataset")][:3],
        rtol=1e-12,
    )
    # KDE mode of normal values is near the mean; the bandwidth is Scott's sigma n^(-1/5)
    v = rng.normal(1.0, 0.1, 2000)
    mode, h = circ.kde_mode(v)
    assert abs(mode - 1.0) < 0.03
    assert h == pytest.approx(np.std(v, ddof=1) * 2000 ** (-1 / 5), rel=1e-9)


def test_marginal_independence_chi2_by_hand():
    rng = _rng(5)
    r = rng.normal(0, 0.2, 90)
    s = 1 + 0.5 * r + rng.normal(0, 0.05, 90)  # strongly associated margins
    t = circ.marginal_independence_chi2(r, s, bins=3)
    # hand: tertile classes, expected = row total x column total / N
    cr = np.searchsorted(np.quantile(r, [1 / 3, 2 / 3]), r, side="right")
    cs = np.searchsorted(np.quantile(s, [1 / 3, 2 / 3]), s, side="right")
    o = np.zeros((3, 3))
    np.add.at(o, (cr, cs), 1)
    e = o.sum(1, keepdims=True) * o.sum(0, keepdims=True) / o.sum()
    assert t.statistic == pytest.approx(((o - e) ** 2 / e).sum(), rel=1e-12)
    assert t.df == 4 and t.p < 1e-6
    assert t.effect_size == pytest.approx(np.sqrt(t.statistic / (90 * 2)), rel=1e-12)


def test_second_moment_autocorrelation_time_of_ar1():
    # Gaussian AR(1): the squares have autocorrelation phi^(2k), so tau_2 = (1 + phi²)/(1 - phi²)
    from pipeline.stats.autocorrelation import (
        effective_sample_size_second_moments,
        integrated_autocorrelation_time,
    )

    rng = _rng(11)
    phi = 0.9
    y = _ar1(rng, phi, 40000)
    tau2 = integrated_autocorrelation_time((y - y.mean()) ** 2)
    assert tau2 == pytest.approx((1 + phi**2) / (1 - phi**2), rel=0.15)  # = 9.5
    n2 = effective_sample_size_second_moments(y, _ar1(rng, phi, 40000))
    assert 40000 / n2 == pytest.approx((1 + phi**2) / (1 - phi**2), rel=0.2)


def test_isotropy_size_with_second_moment_sample_size():
    # circular AR(1) scatter: with n' of second moments the test is near its nominal 5 %
    # (with n / tau of the mean it rejected about 1 %)
    rng = _rng(12)
    rej = sum(
        circ.isotropy_test(_ar1(rng, 0.9, 1500), _ar1(rng, 0.9, 1500)).p < 0.05 for _ in range(300)
    )
    assert 3 <= rej <= 30  # 5 % of 300 = 15; binomial 99.9 % range ~ 4-29


def test_axis_ratio_equivalence_holds_its_level_at_the_margin():
    # true axis ratio exactly at the margin 0.8: "circular" (lower 90 % bound above 0.8) is
    # a false claim and should happen at most ~5 % of the time; at a = 1 it should be common
    rng = _rng(13)
    at_margin = sum(
        circ.axis_ratio_interval(rng.normal(0, 1, 400), rng.normal(0, 0.8, 400), None)[1] > 0.8
        for _ in range(400)
    )
    assert at_margin <= 32  # 5 % of 400 = 20; binomial 99 % upper ~ 32
    circle = sum(
        circ.axis_ratio_interval(*rng.normal(0, 1, (2, 400)), None)[1] > 0.8 for _ in range(200)
    )
    assert circle > 120


def test_axis_ratio_interval_holds_both_tails_and_meets_the_asymptote():
    # independent Gaussian samples (n' = n): the Wishart test inversion puts the truth below
    # the lower end and above the upper end 5 % of the time each (binomial 400, 99 % band
    # 8-33); at a large n and a ratio far from 1 the interval meets Anderson's asymptote
    # exp(ln a -+ z / sqrt(n)) (2003, thm. 13.5.1; z = 1.645 for 90 %)
    rng = _rng(15)
    low = high = 0
    for _ in range(400):
        a, lo, hi, _ = circ.axis_ratio_interval(rng.normal(0, 1, 60), rng.normal(0, 0.5, 60), None)
        assert lo <= a <= hi
        low += lo > 0.5
        high += hi < 0.5
    assert 8 <= low <= 33 and 8 <= high <= 33
    y, p = rng.normal(0, 1, 500), rng.normal(0, 0.3, 500)
    a, lo, hi, ne = circ.axis_ratio_interval(y, p, 20000.0)
    z = sst.norm.ppf(0.95)
    assert ne == 20000.0
    assert lo == pytest.approx(a * np.exp(-z / np.sqrt(20000)), rel=2e-3)
    assert hi == pytest.approx(a * np.exp(z / np.sqrt(20000)), rel=2e-3)
    # deterministic: the reference draws have a fixed seed
    assert circ.axis_ratio_interval(y, p, 80.0) == circ.axis_ratio_interval(y, p, 80.0)


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.05, 0.99), nu=st.floats(3.0, 500.0))
def test_closed_form_ratio_intervals_match_the_eigenvalues(a, nu):
    # the roots of the quadratic in a0² against the brute force: the eigenvalues of every
    # reference matrix on a grid of true ratios (numpy, closed-form 2 x 2)
    draws = circ._bartlett_draws(nu, 500)
    g_lo, g_hi = circ._ratio_at_least(a, draws)
    grid = np.linspace(0.001, 1.0, 400)
    ratio = circ._wishart_axis_ratios(nu, grid, draws)  # (grid, draws)
    inside = (grid[:, None] >= g_lo) & (grid[:, None] <= g_hi)
    near = np.isclose(ratio, a, rtol=1e-6, atol=0)  # a grid point on a root: either side
    assert np.array_equal((ratio >= a) | near, inside | near)


def test_across_subject_tests_against_scipy():
    rng = _rng(14)
    tab = pd.DataFrame(
        {
            "subject": np.repeat(np.arange(8), 10),
            "axis_ratio": np.clip(rng.normal(0.9, 0.05, 80), 0.01, 1),
            "correlation": rng.normal(0, 0.2, 80),
            "sd_ratio": rng.normal(1, 0.2, 80),
        }
    )
    t = circ.subject_axis_ratio_test(tab, "subject", 0.8)
    m = np.log(tab.axis_ratio).groupby(tab.subject).mean()
    ref = sst.ttest_1samp(m, np.log(0.8), alternative="greater")  # scipy
    assert t.statistic == pytest.approx(ref.statistic) and t.p == pytest.approx(ref.pvalue)
    assert t.n == 8 and t.df == 7 and t.ci_low < t.effect_size < t.ci_high
    a = circ.clustered_association(tab, "correlation", "sd_ratio", "subject")
    z = [
        np.arctanh(sst.spearmanr(g.correlation, g.sd_ratio).statistic)
        for _, g in tab.groupby("subject")
    ]
    assert a.p == pytest.approx(sst.ttest_1samp(z, 0).pvalue) and a.n == 8


def _table_loop(data, by, n_eff, alpha, margin):
    """The per-dataset loop circularity_table ran before it read whole columns: a groupby
    and the public functions (isotropy test, axis_ratio_interval, pitch_yaw_correlation,
    sd_ratio) on each dataset."""
    rows = []
    for key, g in data.groupby(by, sort=True, observed=True):
        key = key if isinstance(key, tuple) else (key,)
        y, p = circ._pair(g["yaw_deg"], g["pitch_deg"])
        w, ne, stat, pv, axis = circ._sphericity(y, p, n_eff)
        _, lo, hi, _ = circ.axis_ratio_interval(y, p, ne, 1 - 2 * alpha)
        rows.append(
            {
                **dict(zip(by, key)),
                "n": len(y),
                "n_eff": ne,
                "correlation": circ.pitch_yaw_correlation(y, p),
                "sd_ratio": circ.sd_ratio(y, p),
                "sd_yaw": float(np.std(y, ddof=1)),
                "sd_pitch": float(np.std(p, ddof=1)),
                "sphericity_w": w,
                "chi2": stat,
                "df": 2,
                "p": pv,
                "axis_ratio": axis,
                "axis_ratio_ci_low": lo,
                "axis_ratio_ci_high": hi,
                "circular": bool(np.isfinite(lo) and lo > margin),
            }
        )
    return pd.DataFrame(rows)


@pytest.mark.parametrize("n_eff", ["auto", None, 40.0])
def test_table_equals_the_per_dataset_loop_exactly(n_eff):
    """circularity_table (positions into whole columns, shared eigenvalues, one chi-square
    call) against the groupby loop of the public functions: every value equal (exact frame
    comparison), with two keys, shuffled rows, NaN samples and a row without a key."""
    rng = _rng(11)
    parts = []
    for s in range(3):
        for r in range(2):
            n = int(rng.integers(30, 200))
            y = np.cumsum(rng.normal(0, 0.05, n)) * 0.2 + rng.normal(0, 0.1, n)
            p = rng.normal(0, 0.1 + 0.05 * s, n) + 0.3 * y
            y[rng.integers(0, n, 2)] = np.nan
            parts.append(pd.DataFrame({"subject": f"s{s}", "rep": r, "yaw_deg": y, "pitch_deg": p}))
    data = pd.concat(parts, ignore_index=True).sample(frac=1.0, random_state=3)
    data.loc[data.index[0], "subject"] = None  # in no dataset
    ref = _table_loop(data, ["subject", "rep"], n_eff, 0.05, 0.8)
    got = circ.circularity_table(data, ["subject", "rep"], n_eff=n_eff)
    pd.testing.assert_frame_equal(got, ref, check_exact=True)
    one = circ.circularity_table(data, "subject", n_eff=n_eff)
    pd.testing.assert_frame_equal(one, _table_loop(data, ["subject"], n_eff, 0.05, 0.8))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 400),
    st.floats(-0.95, 0.95),
    st.integers(0, 3),
    st.integers(0, 2**32 - 1),
)
def test_autocorrelation_times_of_many_series_equal_one_by_one(n, phi, kind, seed):
    """The autocorrelation times of several series in one FFT equal those of
    integrated_autocorrelation_time on each series (==): AR(1) series, a constant one, one
    with a NaN (one by one), short ones."""
    from pipeline.stats.autocorrelation import (
        _autocorrelation_times,
        integrated_autocorrelation_time,
    )

    rng = _rng(seed)
    xs = [_ar1(rng, phi, n) for _ in range(3)]
    if kind == 1:
        xs[1] = np.full(n, 0.25)
    elif kind == 2 and n > 1:
        xs[2][n // 2] = np.nan
    elif kind == 3:
        xs = [x * x for x in xs]
    assert _autocorrelation_times(xs) == [integrated_autocorrelation_time(x) for x in xs]


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.integers(0, 4), min_size=1, max_size=12),
    st.floats(-0.9, 0.9),
    st.integers(1, 5),
    st.integers(0, 2**32 - 1),
)
def test_effective_sample_sizes_of_many_datasets_equal_one_by_one(kinds, phi, chunk, seed):
    """The second-moment effective sample sizes of many datasets, those of one length through
    shared FFTs (in chunks), equal effective_sample_size_second_moments of each dataset
    alone (==): datasets of two lengths, a constant series, a NaN, a short dataset. The
    lengths are long enough (over 4096 spectrum values per dataset) for NumPy's complex product
    over several datasets at once to round differently from the product over one."""
    from pipeline.stats.autocorrelation import (
        effective_sample_size_second_moments,
        effective_sample_sizes_second_moments,
    )

    rng = _rng(seed)
    datasets = []
    for kind in kinds:
        n = 3 if kind == 4 else (1500 if kind % 2 else 1400)
        y, p = _ar1(rng, phi, n), _ar1(rng, phi, n) * 0.5 + 0.1
        if kind == 2:
            p = np.full(n, 0.25)
        elif kind == 3:
            y[n // 3] = np.nan
        datasets.append((y, p))
    got = effective_sample_sizes_second_moments(datasets, chunk=chunk)
    assert got == [effective_sample_size_second_moments(y, p) for y, p in datasets]


def test_autocorrelation_times_of_stacked_datasets_keep_each_datasets_bits():
    """Many datasets' products stacked in one FFT, the power spectrum taken per dataset: the
    times equal those of each dataset's own FFT (==). (Taken over all rows at once, NumPy's
    complex product of a long array rounds some values differently here, and some times then
    differ in the last bits.)"""
    from pipeline.stats.autocorrelation import (
        _autocorrelation_times,
        _times_of_rows,
        effective_sample_size_second_moments,
        effective_sample_sizes_second_moments,
    )

    rng = _rng(1)
    prods, datasets = [], []
    for _ in range(8):
        y, p = _ar1(rng, 0.9, 1400), _ar1(rng, 0.9, 1400)
        datasets.append((y, p))
        xs = [y - y.mean(), p - p.mean()]
        prods.append([a * b for i, a in enumerate(xs) for b in xs[i:]])
    x = np.stack([v for pr in prods for v in pr])
    ref = [t for pr in prods for t in _autocorrelation_times(pr)]
    assert _times_of_rows(x, 5.0, 3) == ref
    # these datasets' sizes come out different in the last bits without the grouping
    assert effective_sample_sizes_second_moments(datasets) == [
        effective_sample_size_second_moments(y, p) for y, p in datasets
    ]
