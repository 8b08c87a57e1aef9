"""Test selection by design (pipeline/stats/design.py) and the role parameters of the analyses
(analyses/_design.py): every test statistic is recomputed here with scipy on hand-averaged
unit means."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sst

from pipeline.errors import InputError
from pipeline.stats.design import compare, describe, design_of, factor_role


def _trials(n_sub, levels, reps, seed=0, between=None):
    """One row per trial: subject, vision level, repetition, a measure with a level effect."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_sub):
        base = rng.normal(10, 2)
        for i, lv in enumerate(levels):
            for r in range(reps):
                rows.append(
                    {
                        "subject": f"{s + 1:02d}",
                        "vision": lv,
                        "repetition": str(r + 1),
                        "trial": f"{s}-{lv}-{r}",
                        "sp": base + 1.5 * i + rng.normal(0, 1),
                    }
                )
    d = pd.DataFrame(rows)
    if between:
        d["group"] = d["subject"].map(between)
    return d


def test_single_trial_gets_no_test_and_says_why():
    d = _trials(1, ["open"], 1)
    c = compare(d, "sp", "vision")
    assert c.tests == [] and "one trial" in c.reason
    assert design_of(d).kind == "single trial"


def test_single_subject_one_trial_per_level_is_descriptive_only():
    d = _trials(1, ["open", "closed"], 1)
    c = compare(d, "sp", "vision")
    assert c.tests == [] and ">= 2 trials per level" in c.reason
    assert design_of(d, factors=["vision"]).kind == "single subject"


def test_single_subject_trials_are_the_units_mann_whitney():
    d = _trials(1, ["open", "closed"], 4, seed=3)
    c = compare(d, "sp", "vision", n_boot=50)
    assert c.role == "trials" and len(c.tests) == 1
    t = c.tests[0]
    x = d.loc[d.vision == "open", "sp"].to_numpy()
    y = d.loc[d.vision == "closed", "sp"].to_numpy()
    ref = sst.mannwhitneyu(x, y, alternative="two-sided")  # scipy on the 8 trials
    assert t.statistic == pytest.approx(ref.statistic)
    assert t.p == pytest.approx(ref.pvalue)
    assert t.n == 8 and "single-subject" in t.note and "N = 8" in t.unit


def test_single_subject_three_levels_kruskal_on_trials():
    d = _trials(1, ["a", "b", "c"], 3, seed=4)
    c = compare(d, "sp", "vision", n_boot=20)
    ref = sst.kruskal(*[d.loc[d.vision == lv, "sp"] for lv in "abc"])
    kw = c.tests[0]
    assert kw.test == "Kruskal-Wallis" and kw.statistic == pytest.approx(ref.statistic)
    assert kw.p == pytest.approx(ref.pvalue) and len(c.tests) == 4  # + 3 Holm pairs


def test_within_subjects_friedman_on_subject_means_of_repetitions():
    d = _trials(6, ["a", "b", "c"], 3, seed=5)
    c = compare(d, "sp", "vision", n_boot=20)
    m = d.groupby(["subject", "vision"])["sp"].mean().unstack()  # repetitions averaged
    ref = sst.friedmanchisquare(m["a"], m["b"], m["c"])
    fr = c.tests[0]
    assert c.role == "within" and fr.test == "Friedman"
    assert fr.statistic == pytest.approx(ref.statistic) and fr.p == pytest.approx(ref.pvalue)
    assert fr.n == 6 and fr.unit == "subjects (N = 6)"


def test_between_subjects_mann_whitney_on_subject_means():
    groups = {
        "01": "young",
        "02": "young",
        "03": "young",
        "04": "old",
        "05": "old",
        "06": "old",
        "07": "old",
    }
    d = _trials(7, ["open"], 3, seed=6, between=groups)
    assert factor_role(d, "group") == "between"
    c = compare(d, "sp", "group", n_boot=20)
    m = d.groupby(["subject", "group"])["sp"].mean().reset_index()
    ref = sst.mannwhitneyu(
        m.loc[m.group == "young", "sp"], m.loc[m.group == "old", "sp"], alternative="two-sided"
    )
    t = c.tests[0]
    assert c.role == "between" and t.test == "Mann-Whitney U" and t.n == 7
    assert t.statistic == pytest.approx(ref.statistic) and t.p == pytest.approx(ref.pvalue)


def test_between_subjects_three_groups_kruskal_on_subject_means():
    groups = {f"{i + 1:02d}": "abc"[i % 3] for i in range(9)}
    d = _trials(9, ["open", "closed"], 2, seed=7, between=groups)
    c = compare(d, "sp", "group", n_boot=20)
    m = d.groupby(["subject", "group"])["sp"].mean().reset_index()
    ref = sst.kruskal(*[m.loc[m.group == g, "sp"] for g in "abc"])
    assert c.tests[0].statistic == pytest.approx(ref.statistic)
    assert c.tests[0].n == 9
    assert design_of(d, factors=["vision", "group"]).kind == "mixed"


def test_without_posthoc_only_the_omnibus_test_the_same_values():
    """posthoc=False (three or more levels) gives the omnibus test alone - Friedman within,
    Kruskal-Wallis between and for one subject's trials - with the same statistic, p and
    bootstrap interval as the full comparison's first test (the pairs draw from their own
    seed); the statistics are scipy's."""
    groups = {f"{i + 1:02d}": "abc"[i % 3] for i in range(9)}
    within = _trials(6, ["a", "b", "c"], 3, seed=5)
    between = _trials(9, ["open", "closed"], 2, seed=7, between=groups)
    one = _trials(1, ["a", "b", "c"], 3, seed=4)
    m = within.groupby(["subject", "vision"])["sp"].mean().unstack()
    g = between.groupby(["subject", "group"])["sp"].mean().reset_index()
    cases = [
        (within, "vision", "Friedman", sst.friedmanchisquare(m["a"], m["b"], m["c"])),
        (
            between,
            "group",
            "Kruskal-Wallis",
            sst.kruskal(*[g.loc[g.group == x, "sp"] for x in "abc"]),
        ),
        (
            one,
            "vision",
            "Kruskal-Wallis",
            sst.kruskal(*[one.loc[one.vision == x, "sp"] for x in "abc"]),
        ),
    ]
    for d, factor, test, ref in cases:
        full = compare(d, "sp", factor, n_boot=50, seed=3)
        omni = compare(d, "sp", factor, n_boot=50, seed=3, posthoc=False)
        assert len(full.tests) == 4 and len(omni.tests) == 1 and omni.tests[0].test == test
        assert omni.tests[0].as_dict() == full.tests[0].as_dict()
        assert omni.tests[0].statistic == pytest.approx(ref.statistic)
        assert omni.tests[0].ci_low <= omni.tests[0].ci_high


def test_describe_averages_units_first():
    d = _trials(3, ["a", "b"], 2, seed=8)
    t = describe(d, "sp", "vision", unit="subject")
    m = d.groupby(["subject", "vision"])["sp"].mean().groupby("vision").mean()
    assert t.set_index("vision")["mean"].to_dict() == pytest.approx(m.to_dict())
    assert set(t["n"]) == {3}


# --------------------------------------------------------------------------- roles
class _St:
    toml_path = "study.toml"


def test_roles_guess_open_closed_levels_and_reject_unknown():
    from analyses._design import check_roles

    tr = pd.DataFrame({"vision": ["eyesOpen", "eyesClosed"]})
    r = check_roles(
        _St(), {"viewing": "vision"}, {"eyes_open": "EyesOpen", "eyes_closed": "EyesClosed"}, tr
    )
    assert (r["eyes_open"], r["eyes_closed"]) == ("eyesOpen", "eyesClosed")
    tr2 = pd.DataFrame({"vision": ["EO", "EC"]})
    r = check_roles(_St(), {"viewing": "vision"}, {}, tr2)
    assert (r["eyes_open"], r["eyes_closed"]) == ("EO", "EC")
    with pytest.raises(InputError, match="analysis.eyes_open"):
        check_roles(_St(), {"viewing": "vision", "eyes_open": "Open"}, {}, tr)
    with pytest.raises(InputError, match="analysis.viewing"):
        check_roles(_St(), {"viewing": "condition"}, {}, tr)
    # a default factor that the design lacks is not an error: the result is not applicable
    assert check_roles(_St(), {}, {"viewing": "viewing"}, tr)["viewing"] is None


def test_romberg_per_subject_is_the_ratio_of_mean_paths():
    from analyses.sway_conditions import romberg

    tm = pd.DataFrame(
        {
            "subject": ["1"] * 4 + ["2"] * 4,
            "v": ["o", "o", "c", "c"] * 2,
            "sway_path_mm": [100, 140, 200, 220, 90, 110, 150, 130.0],
        }
    )
    est, na, per = romberg(
        tm, {"viewing": "v", "subject": "subject", "eyes_open": "o", "eyes_closed": "c"}
    )
    # by hand: subject 1 open 120, closed 210; subject 2 open 100, closed 140
    assert per["romberg_coefficient"].tolist() == pytest.approx([120 / 210, 100 / 140])
    assert est["romberg_coefficient_mean"] == pytest.approx((120 / 210 + 100 / 140) / 2)
    assert est["romberg_quotient_mean"] == pytest.approx((210 / 120 + 140 / 100) / 2)
    assert not na
    est, na, _ = romberg(
        tm, {"viewing": "v", "subject": "subject", "eyes_open": None, "eyes_closed": None}
    )
    assert est == {} and "eyes_open" in na["romberg"]


def test_bin_distances_of_planar_positions_ignore_the_missing_z():
    """Centre-of-pressure data have no z: the distances are planar (numpy by hand)."""
    from analyses._posture import bin_distances

    rng = np.random.default_rng(2)
    n = 200
    xy = rng.normal(size=(n, 2)) * 1e-3
    eye = pd.DataFrame(
        {
            "trial": "t1",
            "t_s": np.arange(n) / 100.0,
            "eye_x_m": xy[:, 0],
            "eye_y_m": xy[:, 1],
            "eye_z_m": np.nan,
        }
    )
    trials = pd.DataFrame({"trial": ["t1"], "subject": ["01"]})
    d, g = bin_distances(eye, trials, ["t1"], 2, n_bins=4, bin_s=0.5)
    part = xy[50:100]
    ref = np.linalg.norm(part - part.mean(axis=0), axis=1) * 1e3
    np.testing.assert_allclose(d, ref, rtol=1e-12)
    assert set(g) == {"01"}
