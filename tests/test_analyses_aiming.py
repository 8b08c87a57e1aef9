"""The head-aiming analyses on synthetic studies with known truth (tiny, built in a tmp project).

Each study is written as the preprocessing stage would leave it (ingested/trials.parquet and
preprocessed/eye.parquet with eye position and forward vector). Truth comes from the
generator: the eye sways, the head looks exactly at the marker from the eye (perfect
compensatory rotation) plus a jitter rotation with known per-axis SD σ. References: the
Rayleigh mean σ sqrt(π/2) of an isotropic 2-D normal (compensated precision); an independent
numpy arccos computation of ADCD from the generated directions; scipy.stats.friedmanchisquare
and statsmodels anova_lm for the tests.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sst

from pipeline import paths
from pipeline.results import write_result
from pipeline.store import provenance, write_parquet
from pipeline.study import load_study

FS = 50.0
DUR = 30.0
DIST = 2.0


def _ar1(rng, phi, n, sd):
    """Stationary AR(1) with coefficient phi and marginal SD sd (scipy.signal.lfilter)."""
    from scipy.signal import lfilter

    e = rng.normal(0, sd * np.sqrt(1 - phi**2), n)
    e[0] = rng.normal(0, sd)
    return lfilter([1.0], [1.0, -phi], e)


def _dirs(az, el):
    a, e = np.radians(az), np.radians(el)
    return np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)])


def make_study(
    root,
    name="aim",
    subjects=4,
    azimuths=(0, 30, 60),
    elevations=(0, 10),
    reps=2,
    viewing=("EyesOpen", "EyesClosed", "Boresight"),
    jitter_deg=(0.01, 0.01),
    jitter_phi=0.0,
    sway_m=(0.002, 0.004),
    side_jitter_factor=1.0,
    seed=1,
    duration_s=DUR,
    frame_sd_deg=0.0,
    bias=None,
):
    """Write a synthetic aiming study; returns the per-trial truth table.

    ``frame_sd_deg``: each subject x repetition sees the world through a tracker frame rotated
    by a random yaw and pitch of this SD (what renormalisation to the reference removes);
    ``bias``: {(azimuth, elevation): (yaw, pitch)} aiming offsets in degrees.
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(np.random.SeedSequence(seed))
    sd = root / "studies" / name
    sd.mkdir(parents=True)
    subs = [f"{i + 1:02d}" for i in range(subjects)]
    sd.joinpath("study.toml").write_text(f'''
[study]
name = "{name}"
kind = "aiming"
[design]
subjects = {json.dumps(subs)}
factors = {{ viewing = {json.dumps(list(viewing))}, azimuth_deg = {json.dumps([str(a) for a in azimuths])}, elevation_deg = {json.dumps([str(e) for e in elevations])} }}
[tracker]
format = "motive"
files = "raw/sub-{{subject}}/{{viewing}}_{{azimuth_deg}}_{{elevation_deg}}_{{repetition}}.csv"
[[analysis]]
name = "aiming_precision"
n_boot = 200
[[analysis]]
name = "sway_compensation"
target_distance_m = {DIST}
n_boot = 200
[[analysis]]
name = "aiming_accuracy"
[[analysis]]
name = "circularity"
''')
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    trials, rows, truth, frames = [], [], [], {}
    cells = [("Boresight", a, e) for a in azimuths for e in elevations]
    cells += [(v, 0, 0) for v in viewing if v != "Boresight"]
    for s in subs:
        for v, a, e in cells:
            for r in range(1, reps + 1):
                trial = f"sub-{s}/{v}_{a}_{e}_{r}"
                frame = frames.setdefault(
                    (s, r), Rotation.from_euler("zx", rng.normal(0, frame_sd_deg, 2), degrees=True)
                )
                by, bp = (bias or {}).get((a, e), (0.0, 0.0))
                eye0 = np.array([0.0, 0.0, 1.7])
                eye = (
                    eye0
                    + np.c_[
                        _ar1(rng, 0.995, n, sway_m[0]),
                        _ar1(rng, 0.995, n, sway_m[1]),
                        _ar1(rng, 0.995, n, 0.0005),
                    ]
                )
                marker = eye0 + DIST * _dirs(a + by, e + bp)
                u = marker - eye
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                k = side_jitter_factor if abs(a) >= 30 else 1.0
                jy = np.radians(_ar1(rng, jitter_phi, n, jitter_deg[0] * k))
                jp = np.radians(_ar1(rng, jitter_phi, n, jitter_deg[1] * k))
                right = np.cross(u, [0, 0, 1.0])
                right /= np.linalg.norm(right, axis=1, keepdims=True)
                up = np.cross(right, u)
                d = u + jy[:, None] * right + jp[:, None] * up
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                d, eye = frame.apply(d), frame.apply(eye)
                m = d.sum(0) / np.linalg.norm(d.sum(0))
                truth.append(
                    {
                        "trial": trial,
                        "subject": s,
                        "viewing": v,
                        "azimuth": a,
                        "elevation": e,
                        "adcd_deg": np.degrees(np.arccos(np.clip(d @ m, -1, 1))).mean(),
                    }
                )
                trials.append(
                    {
                        "study": name,
                        "subject": s,
                        "session": "",
                        "trial": trial,
                        "viewing": v,
                        "azimuth_deg": str(a),
                        "elevation_deg": str(e),
                        "repetition": str(r),
                    }
                )
                rows.append(
                    pd.DataFrame(
                        {
                            "trial": trial,
                            "sensor": "head",
                            "t_s": t,
                            "eye_x_m": eye[:, 0],
                            "eye_y_m": eye[:, 1],
                            "eye_z_m": eye[:, 2],
                            "forward_x": d[:, 0],
                            "forward_y": d[:, 1],
                            "forward_z": d[:, 2],
                        }
                    )
                )
    prov = provenance(stage="test")
    write_parquet(pd.DataFrame(trials), paths.ingested_dir(name) / "trials.parquet", prov)
    write_parquet(
        pd.concat(rows, ignore_index=True), paths.preprocessed_dir(name) / "eye.parquet", prov
    )
    return pd.DataFrame(truth)


def _run(name, analysis, **over):
    from analyses import run_analysis

    st = load_study(name)
    params = {**next(a for a in st.analyses if a["name"] == analysis), **over}
    return st, run_analysis(st, analysis, params)


def test_aiming_precision_recovers_per_trial_truth(project):
    truth = make_study(project, side_jitter_factor=3.0)
    st, res = _run("aim", "aiming_precision", figures=False)
    tab = res.table.merge(truth, on="trial", suffixes=("", "_true"))
    assert len(tab) == len(truth)
    # per-trial ADCD equals the independent arccos computation
    np.testing.assert_allclose(tab.adcd_deg, tab.adcd_deg_true, rtol=1e-9)
    b = truth[truth.viewing == "Boresight"]
    assert res.estimates["precision_straight_deg"] == pytest.approx(
        b[b.azimuth == 0].adcd_deg.mean(), rel=1e-9
    )
    assert res.estimates["precision_side_deg"] == pytest.approx(
        b[b.azimuth >= 30].adcd_deg.mean(), rel=1e-9
    )
    lo, hi = res.estimates["precision_side_ci_low_deg"], res.estimates["precision_side_ci_high_deg"]
    assert lo <= res.estimates["precision_side_deg"] <= hi
    # Friedman across |azimuth| agrees with scipy on the subject means
    fr = next(t for t in res.tests if t.test == "Friedman" and "abs_azimuth" in t.name)
    w = b.groupby(["subject", "azimuth"]).adcd_deg.mean().unstack()
    ref = sst.friedmanchisquare(*[w[c] for c in w.columns])
    assert fr.statistic == pytest.approx(ref.statistic, rel=1e-9)
    assert fr.p == pytest.approx(ref.pvalue, rel=1e-9)
    pairs = [t for t in res.tests if "abs_azimuth" in t.name and "Holm" in t.test.title()]
    assert len(pairs) == 3  # 0-30, 0-60, 30-60
    env = write_result(res)
    assert "precision_straight_deg" in env["estimates"]
    assert "hmd_to_hud_sway_path_ratio" not in res.estimates  # no HUD study here


def test_sway_compensation_recovers_jitter_and_shrinks_precision(project):
    sigma = 0.005  # jitter SD per axis, degrees
    make_study(
        project,
        subjects=4,
        jitter_deg=(sigma, sigma),
        sway_m=(0.006, 0.010),
        viewing=("Boresight",),
        reps=1,
    )
    st, res = _run("aim", "sway_compensation", figures=False)
    est = res.estimates
    # truth: the burn-pattern spread seen from the mean eye is the jitter angle, whose mean is
    # the Rayleigh mean σ sqrt(π/2); the interval is 5 standard errors of the mean over all
    # samples (SD of a Rayleigh angle σ sqrt((4-π)/2)) plus 1 % for the sway/distance parallax
    n_samples = 4 * 6 * int(DUR * FS)
    pred = sigma * np.sqrt(np.pi / 2)
    tol = 5 * sigma * np.sqrt((4 - np.pi) / 2) / np.sqrt(n_samples) + 0.01 * pred
    assert abs(est["precision_compensated_deg"] - pred) < tol
    assert (
        est["precision_compensated_ci_low_deg"]
        <= est["precision_compensated_deg"]
        <= est["precision_compensated_ci_high_deg"]
    )
    # compensation shrinks the precision by at least ten times
    assert est["compensation_factor"] >= 10
    assert est["precision_uncompensated_deg"] / est["precision_compensated_deg"] == pytest.approx(
        est["compensation_factor"]
    )
    # the 10 bins of 3 s: iid jitter has no trend, every bin is near the prediction
    bins = res.table[res.table["kind"] == "bin_mean"]
    assert len(bins) == 10
    assert np.all(np.abs(bins["mean"] - pred) < 0.1 * pred)
    assert 1 <= est["best_bin_compensated"] <= 10
    assert any("quadratic" in t.name for t in res.tests)
    # the thesis's Kruskal-Wallis over bins counts subject x bin means (4 x 10), and says so;
    # the within-subject bin tests (Friedman, linear and quadratic terms) count the 4 subjects
    kw = [t for t in res.tests if t.role == "replication"]
    assert len(kw) == 1 and kw[0].n == 40
    assert kw[0].unit.startswith("bins (N = 40) as independent groups")
    trend = [t for t in res.tests if "bin" in t.name and t.role != "replication"]
    assert len(trend) == 3 and all(t.unit == "subjects (N = 4)" for t in trend)
    write_result(res)


def test_sway_compensation_alongside_gives_the_values_computed_in_one_process(project):
    """The time bins and tests computed in a forked process (a spare CPU) equal those of one
    process: the reference is the same analysis run without a spare CPU (bit for bit: the
    estimates, every test, the tables and the figures' bytes)."""
    from pipeline import alongside

    make_study(project, subjects=3, azimuths=(0, 60), elevations=(0,), reps=2, duration_s=6.0)
    out = {}
    for spare in (0, 1):
        with alongside.allow(spare):
            st, res = _run("aim", "sway_compensation", bin_width_s=0.6)
        figs = {f: (paths.reports_dir("aim") / f).read_bytes() for f in res.figures}
        out[spare] = (res, figs)
    (a, fa), (b, fb) = out[0], out[1]
    assert a.estimates == b.estimates and len(a.estimates) >= 7
    assert "best_bin_compensated" in b.estimates
    assert [(t.name, t.test, t.statistic, t.p) for t in a.tests] == [
        (t.name, t.test, t.statistic, t.p) for t in b.tests
    ]
    assert len(b.tests) >= 4
    pd.testing.assert_frame_equal(a.table, b.table, check_exact=True)
    pd.testing.assert_frame_equal(a.per_trial, b.per_trial, check_exact=True)
    assert (b.table["kind"] == "bin_mean").sum() == 10
    assert sorted(fa) == sorted(fb) and len(fb) == 4 and all(fa[f] == fb[f] for f in fa)


def test_sway_compensation_bins_of_all_trials_filtered_equal_the_bins_of_the_kept(project):
    """:func:`_bins_and_tests` measures the bins of every trial and keeps those of the trials
    analysed: the same frame as :func:`binned` on those trials alone (exact)."""
    from analyses import _aiming as A
    from analyses.sway_compensation import binned

    make_study(project, subjects=2, azimuths=(0, 30), elevations=(0,), reps=1, duration_s=6.0)
    from pipeline.contract import Inputs

    st = load_study("aim")
    samples, _, _ = A.load(Inputs(st, ["ingested", "preprocessed"]), {"forward": "y"})
    names = A.grouped(samples).names
    kept = [n for i, n in enumerate(names) if i % 2 == 0]
    every = binned(samples, names, DIST, 10, 0.6, start_s=0.0)
    direct = binned(samples, kept, DIST, 10, 0.6, start_s=0.0)
    got = every[every["trial"].isin(set(kept))].reset_index(drop=True)
    assert len(direct) == 10 * len(kept) and len(every) > len(direct)
    pd.testing.assert_frame_equal(got, direct, check_exact=True)


def test_sway_compensation_needs_the_marker_distance(project):
    from pipeline.errors import InputError

    make_study(
        project,
        subjects=2,
        azimuths=(0,),
        elevations=(0,),
        reps=1,
        viewing=("Boresight",),
        duration_s=3.0,
    )
    from analyses import run_analysis

    st = load_study("aim")
    with pytest.raises(InputError, match="target_distance_m"):
        run_analysis(st, "sway_compensation")


def test_aiming_accuracy_renormalises_and_finds_a_bias(project):
    make_study(
        project,
        subjects=4,
        reps=2,
        viewing=("Boresight",),
        sway_m=(0.0005, 0.001),
        frame_sd_deg=1.5,
        bias={(60, 10): (0.0, 0.5)},
        side_jitter_factor=3.0,
        jitter_deg=(0.02, 0.02),
    )
    st, res = _run("aim", "aiming_accuracy", figures=False)
    tab = res.table[res.table["kind"] == "dataset"]
    assert len(tab) == 4 * 2 * 6
    # before renormalisation the frames put the mean directions far off their markers
    raw = np.hypot(
        tab.mean_azimuth_deg - tab.azimuth_nominal_deg,
        tab.mean_elevation_deg - tab.elevation_nominal_deg,
    )
    assert raw.max() > 1.0
    # after it, the reference is exact and unbiased directions are within sway noise
    ref = tab[tab.reference]
    assert np.abs(ref[["yaw_offset_deg", "pitch_offset_deg"]].to_numpy()).max() < 1e-9
    plain = tab[
        ~tab.reference & ~((tab.azimuth_nominal_deg == 60) & (tab.elevation_nominal_deg == 10))
    ]
    assert np.abs(plain[["yaw_offset_deg", "pitch_offset_deg"]].to_numpy()).max() < 0.06
    e = res.estimates
    assert e["accuracy_60_10_pitch_deg"] == pytest.approx(0.5, abs=0.05)
    assert e["accuracy_60_10_yaw_deg"] == pytest.approx(0.0, abs=0.05)
    # two-way ANOVA: hand-computed F of azimuth for the balanced design (type II = type I here)
    f = next(
        t
        for t in res.tests
        if t.name == "sd_yaw_deg: effect of azimuth_nominal_deg "
        "(datasets as independent, as in the thesis)"
    )
    assert f.role == "replication"
    y = tab.sd_yaw_deg.to_numpy()
    gm = y.mean()
    ss_a = sum(
        len(g) * (g.sd_yaw_deg.mean() - gm) ** 2 for _, g in tab.groupby("azimuth_nominal_deg")
    )
    cell = tab.groupby(["azimuth_nominal_deg", "elevation_nominal_deg"]).sd_yaw_deg.transform(
        "mean"
    )
    ss_res = ((y - cell) ** 2).sum()
    F = (ss_a / 2) / (ss_res / (len(y) - 6))
    assert f.statistic == pytest.approx(F, rel=1e-9)
    assert f.df == [2.0, float(len(y) - 6)] and f.p < 1e-6  # the jitter triples at the sides
    # the inference: repeated-measures ANOVA of log SD on subject x direction means, F equal
    # to statsmodels' AnovaRM on the same means (repetitions averaged)
    from statsmodels.stats.anova import AnovaRM

    rm = next(t for t in res.tests if t.name == "log sd_yaw_deg: effect of azimuth_nominal_deg")
    d = tab.assign(ly=np.log(tab.sd_yaw_deg))
    ref = (
        AnovaRM(
            d,
            "ly",
            "subject",
            within=["azimuth_nominal_deg", "elevation_nominal_deg"],
            aggregate_func="mean",
        )
        .fit()
        .anova_table
    )
    assert rm.statistic == pytest.approx(ref.loc["azimuth_nominal_deg", "F Value"], rel=1e-9)
    assert rm.n == 4 and rm.role == "primary" and "4 subjects" in rm.unit
    write_result(res)
    assert res.figures == []  # figures = false


@pytest.mark.parametrize("pitch_factor", [1.0, 2.0])
def test_circularity_detected_where_circular_rejected_where_elliptical(project, pitch_factor):
    # autocorrelated isotropic jitter (AR(1), phi = 0.9) dominates a small sway; the
    # anisotropic variant doubles the pitch SD on purpose
    make_study(
        project,
        subjects=4,
        reps=1,
        viewing=("Boresight",),
        sway_m=(0.0002, 0.0004),
        jitter_deg=(0.1, 0.1 * pitch_factor),
        jitter_phi=0.9,
        duration_s=60.0,
        seed=7,
    )
    st, res = _run("aim", "circularity", figures=False)
    e = res.estimates
    assert e["n_datasets"] == 24
    # n_eff of second moments: tau_2 = (1 + phi²) / (1 - phi²) = 9.5 for AR(1) (the squares'
    # autocorrelation is phi^2k), not the tau = 19 of a mean
    n = float(res.table["n"].median())
    assert 0.6 * n / 9.5 < e["median_effective_samples"] < 1.6 * n / 9.5
    if pitch_factor == 1.0:
        # equivalence: the lower 90 % bound of the axis ratio (SE of ln a = 1/sqrt(n') ~ 0.06)
        # clears the margin 0.8 for most circular datasets
        assert e["circular_fraction"] >= 0.7
        assert abs(e["correlation_mode"]) < 0.15
        assert abs(e["sd_ratio_mode"] - 1.0) < 0.15
    else:
        assert e["circular_fraction"] == 0  # a = 0.5 is never shown above 0.8
        assert abs(e["sd_ratio_mode"] - 2.0) < 0.25
    ar = next(t for t in res.tests if t.name.startswith("axis ratio above"))
    assert ar.n == 4 and ar.df == 3 and (ar.p < 0.05) == (pitch_factor == 1.0)
    chi = next(t for t in res.tests if "independence" in t.name)
    assert chi.df == 4 and chi.n == 24 and chi.role == "replication"
    env = write_result(res)
    assert env["estimates"]["circular_fraction"] == pytest.approx(e["circular_fraction"])


def test_figures_6_3_to_6_11_written_deterministically(project):
    make_study(
        project,
        subjects=3,
        azimuths=(0, 60),
        elevations=(0, 10),
        reps=2,
        duration_s=6.0,
        frame_sd_deg=0.5,
    )
    names = {
        "aiming_precision": [
            "fig6_3_sway_path_viewing",
            "fig6_4_adcd_viewing",
            "fig6_5_adcd_directions",
        ],
        "sway_compensation": ["fig6_6_compensated_directions", "fig6_7_compensated_bins"],
        "aiming_accuracy": ["fig6_8_accuracy_directions", "fig6_9_accuracy_subjects"],
        "circularity": ["fig6_10_correlation", "fig6_11_sd_ratio"],
    }
    first = {}
    for analysis, figs in names.items():
        over = {"bin_width_s": 0.6} if analysis == "sway_compensation" else {}
        st, res = _run("aim", analysis, **over)
        assert sorted(res.figures) == sorted(
            f"figures/{n}.{e}" for n in figs for e in ("png", "svg")
        )
        for f in res.figures:
            first[f] = (paths.reports_dir("aim") / f).read_bytes()
    # PNG at 300 dpi: pHYs chunk holds pixels per metre, 300 / 0.0254 = 11811 (PNG spec)
    png = first["figures/fig6_4_adcd_viewing.png"]
    i = png.index(b"pHYs")
    assert int.from_bytes(png[i + 4 : i + 8], "big") == 11811
    # the same inputs give the same figure bytes
    st, res = _run("aim", "circularity")
    for f in res.figures:
        assert (paths.reports_dir("aim") / f).read_bytes() == first[f]


def test_hmd_to_hud_sway_path_ratio_from_the_hud_results(project):
    from pipeline.store import write_json

    truth = make_study(project, subjects=2, azimuths=(0,), elevations=(0,), reps=1, duration_s=5.0)
    # the HUD study's envelope as analyses/sway_conditions.py writes it (mean Sway Path, mm)
    hud = {"EyesOpen": 200.0, "EyesClosed": 300.0, "Boresight": 250.0}
    write_json(
        paths.results_dir("hud-boresight") / "sway_conditions.json",
        {"estimates": {f"sway_path_mean_mm_{k}": v for k, v in hud.items()}},
    )
    st, res = _run("aim", "aiming_precision", figures=False)
    # hand: per viewing level, this study's mean 3-D eye path (mm) over the HUD's, averaged
    samples = pd.read_parquet(paths.preprocessed_dir("aim") / "eye.parquet")
    sp = {
        t: np.sum(
            np.linalg.norm(np.diff(g[["eye_x_m", "eye_y_m", "eye_z_m"]].to_numpy(), axis=0), axis=1)
        )
        * 1e3
        for t, g in samples.groupby("trial")
    }
    truth["sp_mm"] = truth.trial.map(sp)
    want = np.mean([truth[truth.viewing == k].sp_mm.mean() / v for k, v in hud.items()])
    assert res.estimates["hmd_to_hud_sway_path_ratio"] == pytest.approx(want, rel=1e-9)
    assert any("hud-boresight" in i["path"] for i in res.inputs)


def test_load_shares_one_table_per_version_of_the_files(project):
    """Analyses of one process that read the same files get one table: each its own shallow
    copy (the same column memory; a column one adds is not seen by the next) with the same
    provenance as a fresh read; a rewritten eye.parquet is read again."""
    from analyses import _aiming as A
    from pipeline.contract import Inputs

    make_study(project, subjects=2, azimuths=(0,), elevations=(0,), reps=1, duration_s=4.0)
    st = load_study("aim")
    opts = {"forward": "y"}
    A._LOADED.clear()
    s1, t1, p1 = A.load(Inputs(st, ["ingested", "preprocessed"]), opts)
    s2, t2, p2 = A.load(Inputs(st, ["ingested", "preprocessed"]), opts)
    assert s1 is not s2 and np.shares_memory(s1["t_s"].to_numpy(), s2["t_s"].to_numpy())
    assert p1 == p2 and {r["path"] for r in p1} == {
        "ingested/trials.parquet",
        "preprocessed/eye.parquet",
    }
    s1["extra"] = 1.0
    t1["subject"] = "x"
    s3, t3, _ = A.load(Inputs(st, ["ingested", "preprocessed"]), opts)
    assert "extra" not in s3.columns and (t3["subject"] != "x").all()
    eye = pd.read_parquet(paths.preprocessed_dir("aim") / "eye.parquet")
    eye["eye_x_m"] += 0.5
    write_parquet(eye, paths.preprocessed_dir("aim") / "eye.parquet", provenance(stage="test"))
    s4, _, p4 = A.load(Inputs(st, ["ingested", "preprocessed"]), opts)
    assert p4 != p1
    np.testing.assert_allclose(s4["eye_x_m"].to_numpy(), s2["eye_x_m"].to_numpy() + 0.5)
