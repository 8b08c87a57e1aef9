"""The four postural analyses end to end on a small synthetic study with known truth."""

import numpy as np
import pandas as pd
import pytest
from scipy import signal
from scipy import stats as sst
from scipy.spatial.transform import Rotation

import analyses
from pipeline.preprocess import preprocess_study
from pipeline.results import write_result
from pipeline.store import read_parquet, write_parquet
from pipeline.study import load_study

FS = 30.0
N_SUB = 8
ROMBERG = 1.4  # truth: eyes-closed sway scaled by 1.4 (sway path scales linearly)
BORESIGHT = 1.6  # truth: Boresight sway 1.6 x eyes open
BEST_S = 13.5  # truth: settling envelope minimum at 13.5 s -> bin 5 (12-15 s)

STUDY = """
[study]
name = "synth"
kind = "posture"
[design]
subjects = 8
factors = {viewing = ["EyesClosed", "EyesOpen", "Boresight"], background = ["Crosshair", "Photo"]}
trial_window_s = [0.0, 30.0]
[tracker]
format = "polhemus"
files = "raw/sub-{subject}/{viewing}_{background}.txt"
[eye_offset]
model = "average-skull"
[[analysis]]
name = "sway_conditions"
[[analysis]]
name = "settling_trend"
[[analysis]]
name = "weibull_precision"
[[analysis]]
name = "eye_offset_sensitivity"
"""


def _sway(rng, n, scale):
    """AR(1) sway (time constant ~0.3 s), SD ``scale`` metres, per axis (ML, AP, vertical)."""
    e = rng.normal(size=(n + 200, 3)) * np.array([0.6, 1.0, 0.25])
    x = signal.lfilter([np.sqrt(1 - 0.9**2)], [1, -0.9], e, axis=0)[200:]
    return scale * x


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    (root / "studies" / "synth").mkdir(parents=True)
    (root / "studies" / "synth" / "study.toml").write_text(STUDY)
    rng = np.random.default_rng(np.random.SeedSequence(42))
    n = int(30.2 * FS)
    t = np.arange(n) / FS
    env = 1 + 0.45 * ((t - BEST_S) / BEST_S) ** 2
    frames, trials = [], []
    for i in range(N_SUB):
        s = f"{i + 1:02d}"
        base = 0.002 * np.exp(rng.normal(0, 0.2))
        for v in ("EyesClosed", "EyesOpen", "Boresight"):
            for bg in ("Crosshair", "Photo"):
                k = {"EyesClosed": ROMBERG, "EyesOpen": 1.0, "Boresight": BORESIGHT}[v]
                pos = _sway(rng, n, base * k)
                if v == "Boresight":
                    pos *= env[:, None]
                pos += np.array([0.0, 0.0, 1.7])
                pitch = _sway(rng, n, 0.01)[:, 0]
                q = Rotation.from_euler("x", pitch[:, None]).as_quat(scalar_first=True)
                trial = f"sub-{s}/{v}_{bg}"
                frames.append(
                    pd.DataFrame(
                        {
                            "trial": trial,
                            "sensor": "head",
                            "t_s": t,
                            "x_m": pos[:, 0],
                            "y_m": pos[:, 1],
                            "z_m": pos[:, 2],
                            "qw": q[:, 0],
                            "qx": q[:, 1],
                            "qy": q[:, 2],
                            "qz": q[:, 3],
                            "flags": np.zeros(n, np.uint16),
                        }
                    )
                )
                trials.append(
                    {
                        "study": "synth",
                        "subject": s,
                        "session": "",
                        "trial": trial,
                        "viewing": v,
                        "background": bg,
                        "nominal_rate_hz": FS,
                    }
                )
    d = root / "data" / "synth" / "ingested"
    write_parquet(pd.concat(frames, ignore_index=True), d / "samples.parquet", {"stage": "test"})
    write_parquet(pd.DataFrame(trials), d / "trials.parquet", {"stage": "test"})
    mp = pytest.MonkeyPatch()
    mp.setenv("BORESIGHT_ROOT", str(root))
    preprocess_study("synth")
    yield root
    mp.undo()


def _run(name, **params):
    st = load_study("synth")
    return analyses.run_analysis(st, name, {"name": name, "n_boot": 200, **params})


def test_sway_conditions_recovers_romberg_and_condition_effect(synth):
    res = _run("sway_conditions")
    e = res.estimates
    # truth 1.4 for every subject; each 30 s path (900 steps) has a CV of a few percent, so the
    # mean over 8 subjects of the ratio is within 0.1
    # ROMBERG is the closed / open path ratio of the synthetic data: the thesis's coefficient
    # (open / closed, ch. 3.3.1) is its inverse, the clinical quotient the ratio itself
    assert e["romberg_coefficient_mean"] == pytest.approx(1 / ROMBERG, abs=0.06)
    assert e["romberg_quotient_mean"] == pytest.approx(ROMBERG, abs=0.1)
    per = res.table[res.table.measure == "romberg_coefficient"].set_index("subject").value
    q = res.table[res.table.measure == "romberg_quotient"].set_index("subject").value
    assert len(per) == N_SUB and np.allclose(per * q.loc[per.index], 1.0)
    assert e["romberg_coefficient_mean"] == pytest.approx(per.mean())
    # Boresight sways more than EyesOpen: the Friedman test is significant
    fr = [t for t in res.tests if t.test == "Friedman" and t.name.startswith("sway_path")][0]
    assert fr.p < 0.01 and fr.n == N_SUB and fr.df == 2
    # the test agrees with scipy on the subject means of the table
    tab = res.table[res.table.measure == "sway_path_mm"]
    w = tab.groupby(["subject", "viewing"]).value.mean().unstack()
    assert fr.statistic == pytest.approx(sst.friedmanchisquare(*w.to_numpy().T).statistic)
    assert e["sway_path_mean_mm_Boresight"] > e["sway_path_mean_mm_EyesOpen"]
    env = write_result(res)
    assert env["estimates"]["romberg_coefficient_mean"] == pytest.approx(
        e["romberg_coefficient_mean"]
    )
    for f in res.figures:
        assert (synth / "reports" / "synth" / f).exists()
    # background nested in viewing: no true effect; tests exist for each viewing level
    assert sum("within viewing" in t.name for t in res.tests) == 6


def test_settling_trend_recovers_best_bin(synth):
    res = _run("settling_trend")
    e = res.estimates
    assert abs(e["settling_best_bin"] - 5) <= 1
    assert e["settling_best_bin_ci_low"] <= e["settling_best_bin"] <= e["settling_best_bin_ci_high"]
    assert e["precision_first_bin_mm"] > e["precision_best_bin_mm"]
    assert e["settling_lmm_quadratic_mm"] > 0
    # vertex of the quadratic near the truth of 13.5 s = bin 5.0 (centre of bin b is 3b - 1.5 s)
    assert e["settling_lmm_vertex_bin"] == pytest.approx(BEST_S / 3 + 0.5, abs=1.0)
    assert len(res.figures) == 2 and all(
        (synth / "reports" / "synth" / f).exists() for f in res.figures
    )


def test_weibull_precision_matches_direct_fit(synth):
    res = _run("weibull_precision", n_ad_boot=50, n_boot_weibull=50)
    e = res.estimates
    b = e["weibull_bin"]
    # recompute the distances independently from eye.parquet and fit with scipy
    eye = read_parquet(synth / "data" / "synth" / "preprocessed" / "eye.parquet")
    eye = eye[eye.trial.astype(str).str.contains("Boresight")]
    xs = []
    for _, g in eye.groupby(eye.trial.astype(str)):
        p = g[["eye_x_m", "eye_y_m", "eye_z_m"]].to_numpy()[int((b - 1) * 90) : int(b * 90)]
        xs.append(np.linalg.norm(p - p.mean(0), axis=1) * 1e3)
    x = np.concatenate(xs)
    c, _, scale = sst.weibull_min.fit(x, floc=0)  # scipy
    assert e["weibull_alpha"] == pytest.approx(c, rel=1e-3)
    assert e["weibull_beta"] == pytest.approx(scale, rel=1e-3)
    # distances of a 3-D Gaussian cloud: shape between Rayleigh-like 2 and Maxwell-like ~2.2
    assert 1.5 < e["weibull_alpha"] < 2.8
    assert e["weibull_curve_r"] > 0.9
    assert e["weibull_alpha_ci_low"] < e["weibull_alpha"] < e["weibull_alpha_ci_high"]
    # the bin is fixed in advance (12-15 s of 3 s bins = bin 5), not chosen by the data, and the
    # goodness of fit uses fewer values than the autocorrelated samples
    assert b == 5 and e["weibull_bin_selected_by_data"] == 0
    assert 10 <= e["weibull_n_effective"] < e["weibull_n_values"] / 3


def test_weibull_best_bin_is_the_settling_trends_and_a_fixed_bin_needs_no_trend(synth):
    """bin = "best" fits the settling trend's best bin (the trend is computed for it); a bin
    fixed in advance gets the same binned table and design without the trend."""
    import analyses.settling_trend as S

    st = load_study("synth")
    best = _run("weibull_precision", bin="best", n_boot=20, n_ad_boot=20, n_boot_weibull=20)
    from pipeline.contract import resolve

    mod = analyses.get("weibull_precision")  # its parameters resolved as the runner does
    params = resolve(mod.PARAMETERS, st, {"name": "weibull_precision", "n_boot": 20}, None)
    eye = read_parquet(synth / "data" / "synth" / "preprocessed" / "eye.parquet")
    trials = read_parquet(synth / "data" / "synth" / "preprocessed" / "trials.parquet")
    eye["trial"], trials["trial"] = eye["trial"].astype(str), trials["trial"].astype(str)
    b1, tr1, d1, na1 = S.compute(st, dict(params), eye, trials)
    b0, tr0, d0, na0 = S.compute(st, dict(params), eye, trials, trend=False)
    assert tr1 is not None and tr0 is None
    assert best.estimates["weibull_bin"] == tr1.best_bin
    assert best.estimates["weibull_bin_selected_by_data"] == 1
    pd.testing.assert_frame_equal(b0, b1)
    assert d0.as_dict() == d1.as_dict() and na0 == na1


def test_eye_offset_sensitivity(synth):
    res = _run("eye_offset_sensitivity", n_boot_sensitivity=20)
    e = res.estimates
    # hand estimate: pitch SD 0.01 rad rotating the 130 mm offset moves a sample by ~1 mm
    # (mean |N(0, 1.3)| ≈ 1.04 mm for the offset length); allow a factor of 2
    L = e["eye_offset_length_mm"]
    assert L == pytest.approx(np.hypot(73.75, 107.5), rel=1e-6)
    assert 0.4 < e["eye_offset_correction_mean_mm"] < 2.5
    # pitch (rotation about x) moves the eye in y and z only, mostly AP for a mostly vertical offset
    assert e["eye_offset_correction_ml_mean_mm"] < 1e-6
    assert e["eye_offset_correction_ap_mean_mm"] > e["eye_offset_correction_vertical_mean_mm"]
    t = res.table
    assert set(t.variant) == {"nominal", "sensor", "long", "short"}
    assert e["eye_offset_conclusions_changed"] == int(t.conclusion_changed.sum())
