"""pipeline.stats.reliability: Shrout & Fleiss's (1979) published example, a hand computation
from the ANOVA mean squares, and TOST against two one-sided t tests done with scipy."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sst

from pipeline.errors import InputError
from pipeline.stats.reliability import (
    anova_mean_squares,
    equivalence,
    reliabilities,
    reliability,
    reliability_tests,
)

# Shrout & Fleiss (1979), Table 2: 6 targets rated by 4 judges
SF = np.array(
    [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]], float
)


def _tidy(wide):
    n, k = wide.shape
    return pd.DataFrame(
        {
            "subject": np.repeat([f"s{i}" for i in range(n)], k),
            "repetition": np.tile([f"r{j}" for j in range(k)], n),
            "v": wide.ravel(),
        }
    )


def test_shrout_fleiss_published_values():
    # Table 3 of Shrout & Fleiss: BMS = 11.24, JMS = 32.49, EMS = 1.02; Table 4:
    # ICC(2,1) = .29, ICC(3,1) = .71, ICC(3,k) = .91
    rel = reliability(_tidy(SF), "v")
    ms = rel["mean_squares"]
    assert ms["ms_rows"] == pytest.approx(11.24, abs=0.005)
    assert ms["ms_cols"] == pytest.approx(32.49, abs=0.005)
    assert ms["ms_error"] == pytest.approx(1.02, abs=0.005)
    icc = rel["icc"].set_index("form")["icc"]
    assert icc["ICC(2,1)"] == pytest.approx(0.29, abs=0.005)
    assert icc["ICC(3,1)"] == pytest.approx(0.71, abs=0.005)
    assert icc["ICC(3,k)"] == pytest.approx(0.91, abs=0.005)
    assert rel["sem"] == pytest.approx(math.sqrt(ms["ms_error"]))
    assert rel["mdc95"] == pytest.approx(1.96 * math.sqrt(2) * rel["sem"])


def test_icc_equals_the_hand_computation_from_mean_squares():
    rng = np.random.default_rng(12)
    true = rng.normal(10, 2, 15)
    wide = true[:, None] + np.array([0.0, 0.4, 0.8]) + rng.normal(0, 0.7, (15, 3))
    rel = reliability(_tidy(wide), "v")
    # two-way ANOVA by hand (numpy), then Shrout & Fleiss's formulas
    n, k = wide.shape
    g = wide.mean()
    msr = k * ((wide.mean(1) - g) ** 2).sum() / (n - 1)
    msc = n * ((wide.mean(0) - g) ** 2).sum() / (k - 1)
    mse = ((wide - wide.mean(1, keepdims=True) - wide.mean(0) + g) ** 2).sum() / ((n - 1) * (k - 1))
    icc = rel["icc"].set_index("form")
    assert icc.loc["ICC(2,1)", "icc"] == pytest.approx(
        (msr - mse) / (msr + (k - 1) * mse + k * (msc - mse) / n)
    )
    assert icc.loc["ICC(3,1)", "icc"] == pytest.approx((msr - mse) / (msr + (k - 1) * mse))
    assert icc.loc["ICC(3,k)", "icc"] == pytest.approx((msr - mse) / msr)
    # ICC(3,1) interval (Shrout & Fleiss eq. 10-11 / McGraw & Wong case 3)
    f0 = msr / mse
    fl = f0 / sst.f.ppf(0.975, n - 1, (n - 1) * (k - 1))
    fu = f0 * sst.f.ppf(0.975, (n - 1) * (k - 1), n - 1)
    assert icc.loc["ICC(3,1)", "ci_low"] == pytest.approx((fl - 1) / (fl + k - 1), abs=1e-9)
    assert icc.loc["ICC(3,1)", "ci_high"] == pytest.approx((fu - 1) / (fu + k - 1), abs=1e-9)
    assert rel["sem"] == pytest.approx(math.sqrt(mse))
    assert anova_mean_squares(pd.DataFrame(wide))["ms_error"] == pytest.approx(mse)
    tests = reliability_tests(rel, "v", "mm")
    assert [t.effect_size_name for t in tests] == ["ICC(2,1)", "ICC(3,1)", "ICC(3,k)"]
    assert tests[1].apa.startswith("ICC(3,1) = .") and "MDC95" in tests[1].note


def test_incomplete_subjects_are_dropped_and_counted():
    d = _tidy(SF)
    d = d[~((d["subject"] == "s0") & (d["repetition"] == "r3"))]
    rel = reliability(d, "v")
    assert rel["n"] == 5 and rel["n_dropped"] == 1
    with pytest.raises(InputError, match="repetition"):
        reliability(d[d["repetition"] == "r0"], "v")


def test_equivalence_is_two_one_sided_t_tests():
    rng = np.random.default_rng(5)
    a = rng.normal(20, 3, 14)
    b = a + rng.normal(0.3, 1.0, 14)
    d = pd.DataFrame(
        {
            "subject": np.tile(np.arange(14), 2),
            "cond": ["A"] * 14 + ["B"] * 14,
            "v": np.concatenate([a, b]),
        }
    )
    margin = 1.5
    t = equivalence(d, "v", "cond", "subject", margin)
    diff = b - a
    se = diff.std(ddof=1) / math.sqrt(14)
    p_lower = sst.t.sf((diff.mean() + margin) / se, 13)  # H0: diff <= -margin
    p_upper = sst.t.cdf((diff.mean() - margin) / se, 13)  # H0: diff >= +margin
    assert t.p == pytest.approx(max(p_lower, p_upper), rel=1e-6)
    assert t.statistic == pytest.approx(diff.mean())
    assert t.ci_level == pytest.approx(0.90)
    assert ("equivalent" in t.note) and ("±1.5" in t.apa)
    with pytest.raises(InputError, match="margin"):
        equivalence(d, "v", "cond", "subject", 0.0)


def test_tost_p_is_pingouins_bit_for_bit():
    """tost_paired_p against pingouin.tost(paired=True) itself: the same p to the bit on
    random pairs (small and large n, differences inside and outside the margin), pairs with a
    missing value, and a shifted series equal to the other (NaN)."""
    import pingouin as pg

    from pipeline.stats.reliability import tost_paired_p

    rng = np.random.default_rng(12)
    cases = []
    for n in (3, 5, 12, 40):
        for shift in (0.0, 0.5, 3.0):
            a = rng.normal(10, 2, n)
            cases.append((a + shift + rng.normal(0, 1, n), a, float(rng.uniform(0.2, 2.0))))
    x = rng.normal(size=9)
    y = x + rng.normal(size=9)
    x[2], y[5] = np.nan, np.nan
    cases.append((x, y, 0.7))
    cases.append((np.array([1.0, 2.0, 4.0]), np.array([2.0, 3.0, 5.0]), 1.0))  # x + 1 == y
    for x, y, bound in cases:
        want = float(pg.tost(x, y, bound=bound, paired=True)["pval"].iloc[0])
        got = float(tost_paired_p(x, y, bound))
        assert got == want or (np.isnan(got) and np.isnan(want))
    assert np.isnan(tost_paired_p(np.array([1.0, 2.0, 4.0]), np.array([2.0, 3.0, 5.0]), 1.0))


def test_intervals_agree_with_pingouins_rounded_ones():
    # pingouin's documentation example (its 'icc' data set, 8 wines x 4 judges): pingouin
    # prints the intervals rounded to two decimals
    import pingouin as pg

    d = pg.read_dataset("icc")
    rel = reliability(d, "Scores", subject="Wine", repetition="Judge")
    ref = pg.intraclass_corr(data=d, targets="Wine", raters="Judge", ratings="Scores")
    ci = next(c for c in ref.columns if c.upper().startswith("CI"))
    names = {
        "ICC(2,1)": ("ICC(A,1)", "ICC2"),
        "ICC(3,1)": ("ICC(C,1)", "ICC3"),
        "ICC(3,k)": ("ICC(C,k)", "ICC3k"),
    }
    ref = ref.set_index("Type")
    for r in rel["icc"].itertuples():
        row = ref.loc[next(n for n in names[r.form] if n in ref.index)]
        assert r.icc == pytest.approx(float(row["ICC"]))
        assert r.ci_low == pytest.approx(float(row[ci][0]), abs=0.005)
        assert r.ci_high == pytest.approx(float(row[ci][1]), abs=0.005)


def _same_result(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key, va in a.items():
        if isinstance(va, pd.DataFrame):
            pd.testing.assert_frame_equal(va, b[key], check_exact=True)
        else:
            assert va == b[key] or (va != va and b[key] != b[key]), key


def test_reliabilities_equal_reliability_bit_for_bit():
    """One pass over many measures gives what reliability() (pingouin's intraclass_corr)
    gives for each, exactly: subjects whose text order is not their number order, repeated
    trials averaged, ties, a large offset, skewed values, a measure missing for one subject
    (its own complete subjects), one refused (too few values) and one with a NaN-only cell."""
    rng = np.random.default_rng(3)
    for n, k, reps in ((12, 2, 1), (11, 3, 2), (5, 4, 1), (4, 2, 1)):
        subj = [f"sub-{i + 1}" for i in range(n)]
        d = pd.DataFrame(
            [(s, f"r{r + 1}") for s in subj for r in range(k) for _ in range(reps)],
            columns=["subject", "repetition"],
        )
        level = rng.normal(size=n)[pd.factorize(d["subject"])[0]]
        dvs = []
        for j in range(6):
            v = level * rng.uniform(0.2, 3) + rng.normal(size=len(d)) * rng.uniform(0.05, 2)
            v = [v, np.round(v * 2) / 2, v * 1e-3 + 500.0, np.exp(v), v, v][j]
            if j == 4:
                v[d["subject"].to_numpy() == subj[-1]] = np.nan  # one subject missing
            if j == 5:
                v[(d["subject"].to_numpy() != subj[0])] = np.nan  # one subject only: refused
            d[f"m{j}"] = v
            dvs.append(f"m{j}")
        got = reliabilities(d, dvs)
        for dv in dvs:
            try:
                ref = reliability(d, dv)  # pingouin's intraclass_corr, one call
            except InputError:
                assert dv not in got
                continue
            _same_result(ref, got[dv])
        assert "m5" not in got and "m0" in got
