"""simulate_study: determinism, split invariance, simulate -> ingest, and the thesis's figures.

The thesis-figure tests simulate reduced designs of the default studies (fewer subjects or
cells, the same parameters) and compare the per-subject statistic with the figure reported in
the thesis, with a tolerance of K_SE standard errors computed from the simulated sample
(sd of the per-subject statistic / sqrt(n)); where the thesis gives a between-subject SD
(Romberg 0.73, SD 0.09) that SD is used.
"""

from __future__ import annotations

import copy
import hashlib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import pipeline as bs
from pipeline.simulate.study import simulate_study
from pipeline.store import read_parquet
from pipeline.study import Study, load_study

REPO = Path(__file__).resolve().parent.parent
K_SE = 3.0
DEFAULT_STUDIES = ["hud-boresight", "hmd-aiming", "spaam-patterns", "seated-spaam"]


def _study(name: str, subjects=None, duration_s=None, cells=None, sim=None) -> Study:
    st = load_study(REPO / "studies" / name)
    cfg = copy.deepcopy(st.config)
    if subjects is not None:
        cfg["design"]["subjects"] = subjects
    if duration_s is not None:
        cfg["simulate"]["duration_s"] = duration_s
    if cells is not None:
        cfg["design"]["cells"] = cells
    for k, v in (sim or {}).items():
        cfg["simulate"][k] = v
    return Study(name=st.name, folder=st.folder, config=cfg, toml_path=st.toml_path)


def _hashes(root: Path, name: str) -> dict:
    raw = root / "data" / name / "raw"
    return {
        p.relative_to(raw).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(raw.rglob("*"))
        if p.is_file() and p.name != "truth.parquet"
    }


HMD_FEW = [
    {"viewing": "EyesOpen", "azimuth_deg": 0, "elevation_deg": 0, "repetition": 1},
    {"viewing": "Boresight", "azimuth_deg": 60, "elevation_deg": 10, "repetition": 1},
]


@pytest.mark.parametrize(
    "name,kw",
    [
        ("hud-boresight", {"subjects": 3, "duration_s": 2.0}),
        ("hmd-aiming", {"subjects": 3, "duration_s": 2.0, "cells": HMD_FEW}),
        ("spaam-patterns", {"subjects": 3}),
    ],
)
def test_same_seed_same_bytes_whatever_the_split(tmp_path, monkeypatch, name, kw):
    st = _study(name, **kw)
    roots = [tmp_path / "a", tmp_path / "b", tmp_path / "c"]
    for r in roots:
        (r / "studies").mkdir(parents=True)
    monkeypatch.setenv("BORESIGHT_ROOT", str(roots[0]))
    simulate_study(st)
    monkeypatch.setenv("BORESIGHT_ROOT", str(roots[1]))
    simulate_study(st)
    monkeypatch.setenv("BORESIGHT_ROOT", str(roots[2]))
    simulate_study(st, subjects=["03"])  # another split, another order
    simulate_study(st, subjects=["02", "01"])
    a, b, c = (_hashes(r, name) for r in roots)
    assert a and a == b == c
    # the truth of the full runs is byte-identical too
    ta = (roots[0] / "data" / name / "raw" / "truth.parquet").read_bytes()
    tb = (roots[1] / "data" / name / "raw" / "truth.parquet").read_bytes()
    assert ta == tb


def test_another_seed_gives_other_bytes(tmp_path, monkeypatch):
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    st = _study("hud-boresight", subjects=1, duration_s=1.0)
    simulate_study(st)
    a = _hashes(tmp_path, st.name)
    st.config["simulate"]["seed"] += 1
    simulate_study(st)
    b = _hashes(tmp_path, st.name)
    assert set(a) == set(b) and all(a[k] != b[k] for k in a)


@pytest.mark.parametrize("name", DEFAULT_STUDIES)
def test_simulate_then_ingest_every_default_study(tmp_path, monkeypatch, name):
    from pipeline.ingest.stage import ingest_study

    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    kw = {"subjects": 2}
    if name in ("hud-boresight", "hmd-aiming"):
        kw["duration_s"] = 2.0
    if name == "hmd-aiming":
        kw["cells"] = HMD_FEW + [
            {"viewing": "EyesClosed", "azimuth_deg": 0, "elevation_deg": 0, "repetition": 1}
        ]
    st = _study(name, **kw)
    res = simulate_study(st)
    out = ingest_study(st, quiet=True)
    trials = read_parquet(out["trials"])
    truth = read_parquet(res["truth"])
    assert len(trials) == len(truth) == res["files"]
    m = trials.merge(truth, on=["subject", "trial"], suffixes=("", "_truth"))
    assert len(m) == len(truth)
    if "dropouts_truth" in m:  # every lost sample is counted by the reader
        np.testing.assert_array_equal(m["dropouts"].to_numpy(), m["dropouts_truth"].to_numpy())


def test_default_study_folders_validate():
    from pipeline.run import TEMPLATES_DIR

    for name in DEFAULT_STUDIES + ["template"]:
        st = load_study(REPO / "studies" / name if name != "template" else TEMPLATES_DIR / name)
        assert st.name == name
        if name != "template":
            src = st.config["simulate"].get("sources", {})
            assert src, f"{name}: [simulate.sources] is empty"


# --------------------------------------------------------------------------- thesis figures
@pytest.fixture(scope="module")
def hud16(tmp_path_factory):
    """hud-boresight with 16 subjects (the thesis had 12) for tighter checks."""
    root = tmp_path_factory.mktemp("hud16")
    mp = pytest.MonkeyPatch()
    mp.setenv("BORESIGHT_ROOT", str(root))
    st = _study("hud-boresight", subjects=16)
    st.config["design"]["factors"]["background"] = ["Crosshair"]
    res = simulate_study(st)
    yield st, root, read_parquet(res["truth"])
    mp.undo()


def test_romberg_coefficient_matches_paper_i(hud16):
    # thesis 6.1.2: Romberg coefficient (eyes-open / eyes-closed sway path) 0.73, SD 0.09
    _, _, t = hud16
    per = t.groupby(["subject", "viewing"])["true_sway_path_m"].mean().unstack()
    rom = per["EyesOpen"] / per["EyesClosed"]
    n = len(rom)
    assert abs(rom.mean() - 0.73) < K_SE * max(rom.std(ddof=1), 0.09) / np.sqrt(n)
    assert (per["EyesClosed"] > per["EyesOpen"]).mean() > 0.9  # eyes closed sway more


def test_romberg_match_sample_gives_the_stated_sample_mean_and_sd(tmp_path, monkeypatch):
    # [simulate.romberg] match = "sample": the 12 subjects' coefficients have exactly the
    # thesis's sample mean 0.73 and SD 0.09 (numpy mean / std ddof=1 of the truth), and each
    # subject keeps the rank of its own independent draw ("population")
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    st = _study("hud-boresight", duration_s=0.5)
    st.config["design"]["factors"] = {"viewing": ["EyesOpen"], "background": ["Crosshair"]}
    assert st.config["simulate"]["romberg"]["match"] == "sample"
    r = read_parquet(simulate_study(st)["truth"]).groupby("subject")["romberg"].first()
    assert len(r) == 12
    assert abs(r.mean() - 0.73) < 1e-12 and abs(r.std(ddof=1) - 0.09) < 1e-12
    pop = copy.deepcopy(st.config["simulate"]["romberg"])
    pop["match"] = "population"
    st2 = _study("hud-boresight", duration_s=0.5, sim={"romberg": pop})
    st2.config["design"]["factors"] = st.config["design"]["factors"]
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path / "pop"))
    r2 = read_parquet(simulate_study(st2)["truth"]).groupby("subject")["romberg"].first()
    assert abs(r2.mean() - 0.73) > 1e-6  # independent draws: not exact
    assert (r.rank() == r2.rank()).all()


def test_boresight_sways_more_than_eyes_open(hud16):
    # thesis 6.1.2 (Paper I): Sway Path and Distance from Center Point greater in Boresight;
    # paired t-test (scipy.stats.ttest_rel) over subjects
    _, _, t = hud16
    for col in ("true_sway_path_m", "true_dcp_m"):
        per = t.groupby(["subject", "viewing"])[col].mean().unstack()
        res = stats.ttest_rel(per["Boresight"], per["EyesOpen"], alternative="greater")
        assert res.pvalue < 0.01


def test_boresight_precision_best_12_to_15_s(tmp_path, monkeypatch):
    # thesis 6.1.2 / 7.1.1: precision best 12-15 s into the recording. From the raw files as
    # read back (sensor positions, tracker noise and quantisation included): Distance from
    # Center Point within each 3-s bin (the precision of a reading taken then), relative to
    # each trial's mean over bins. 48 Boresight trials (a 3-s window's precision varies a lot
    # from trial to trial; the thesis's 24 detected the trend with a Friedman test).
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    st = _study("hud-boresight", subjects=48)
    st.config["design"]["factors"] = {"viewing": ["Boresight"], "background": ["Crosshair"]}
    t = read_parquet(simulate_study(st)["truth"])
    root = tmp_path
    rel = []
    for src in t.loc[t.viewing == "Boresight", "source"]:
        rec = bs.read(root / "data" / st.name / src, format="polhemus", **st.reader_options())
        p = rec.samples[["x_m", "y_m", "z_m"]].to_numpy()
        w = p[:3600].reshape(10, 360, 3)  # ten 3-s bins, each about its centre
        b = np.linalg.norm(w - w.mean(1, keepdims=True), axis=2).mean(1)
        rel.append(b / b.mean())
    rel = np.array(rel)
    m = rel.mean(0)
    se = rel.std(0, ddof=1) / np.sqrt(len(rel))
    assert m[4] <= m.min() + 2 * se[4]  # 12-15 s indistinguishable from best
    # Paper I fitted a quadratic trend: its vertex, with a bootstrap SE over trials
    centres = np.arange(10) * 3.0 + 1.5

    def vertex(r):
        c2, c1, _ = np.polyfit(centres, r.mean(0), 2)
        return -c1 / (2 * c2)

    boot = np.random.default_rng(0).integers(0, len(rel), (300, len(rel)))
    v_se = np.std([vertex(rel[b]) for b in boot], ddof=1)
    assert abs(vertex(rel) - 13.5) < K_SE * v_se
    assert 12.0 - K_SE * v_se < vertex(rel) < 15.0 + K_SE * v_se
    diff = rel[:, 0] - rel[:, 4]  # paired: 0-3 s worse than 12-15 s
    assert diff.mean() > K_SE * diff.std(ddof=1) / np.sqrt(len(diff))


def test_head_rotation_about_the_eye_gives_the_thesis_eye_offset_correction(hud16):
    # thesis 6.2.2 (Paper II): where the correction for head rotation had an effect it was
    # 2.9 mm on average. truth.parquet's true_offset_correction_m is mean |o_t - mean(o)| with
    # o = sensor - eye (the true skull offset rotated by the head), per trial; the per-subject
    # mean against 2.9 mm within K_SE SE. The eye itself does not carry the rotation: the
    # sensor's Sway Path exceeds the eye's in most trials.
    _, _, t = hud16
    per = t.groupby("subject")["true_offset_correction_m"].mean() * 1e3
    assert abs(per.mean() - 2.9) < K_SE * per.std(ddof=1) / np.sqrt(len(per)) + 0.05
    assert (t["true_sensor_sway_path_m"] > t["true_sway_path_m"]).mean() > 0.9


def test_eye_offset_recovers_the_eye(hud16):
    # the true eye offset from truth.parquet, applied by the preprocessing's eye_positions to
    # the read-back sensor poses, gives back the eye's Distance from Center Point
    from pipeline.preprocess.eye import eye_positions

    st, root, t = hud16
    for _, row in t[t.viewing == "Boresight"].head(6).iterrows():
        rec = bs.read(
            root / "data" / st.name / row["source"], format="polhemus", **st.reader_options()
        )
        s = rec.samples
        e = eye_positions(
            s[["x_m", "y_m", "z_m"]].to_numpy(),
            s[["qw", "qx", "qy", "qz"]].to_numpy(),
            [row.eye_offset_x_m, row.eye_offset_y_m, row.eye_offset_z_m],
        )
        dcp = np.linalg.norm(e - e.mean(0), axis=1).mean()
        # tracker noise (<0.1 mm) and 0.1 mm quantisation against a ~10 mm DCP: within 3 %
        assert dcp == pytest.approx(row.true_dcp_m, rel=0.03)


def test_hmd_sway_path_about_twice_the_huds(tmp_path, monkeypatch):
    # thesis 6.3.2 / 7.1.2: Sway Path with the HMD "about twice as long for all viewing
    # conditions" as with the HUD, read as analyses/aiming_precision.py reads it: the mean over
    # the viewing levels of mean SP(HMD, straight ahead) / mean SP(HUD). Each ratio's SE by the
    # delta method from the simulated samples; the three share subjects, so the SE of their
    # mean is bounded by the mean of their SEs (fully correlated), the tolerance used here.
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    n = 12
    hud = _study("hud-boresight", subjects=n, duration_s=30.0)
    hud.config["design"]["factors"]["background"] = ["Crosshair"]
    cells = [
        {"viewing": v, "azimuth_deg": 0, "elevation_deg": 0, "repetition": 1}
        for v in ("EyesClosed", "EyesOpen", "Boresight")
    ]
    hmd = _study("hmd-aiming", subjects=n, duration_s=30.0, cells=cells)
    a = read_parquet(simulate_study(hud)["truth"])
    b = read_parquet(simulate_study(hmd)["truth"])
    ratios, ses = [], []
    for v in ("EyesClosed", "EyesOpen", "Boresight"):
        x = a.loc[a.viewing == v, "true_sway_path_m"].to_numpy()
        y = b.loc[b.viewing == v, "true_sway_path_m"].to_numpy()
        r = y.mean() / x.mean()
        ratios.append(r)
        cv = (x.std(ddof=1) / x.mean()) ** 2 / len(x) + (y.std(ddof=1) / y.mean()) ** 2 / len(y)
        ses.append(r * np.sqrt(cv))
    assert abs(np.mean(ratios) - 2.0) < K_SE * np.mean(ses)
    assert min(ratios) > 1.0  # longer with the HMD in every condition


def test_hmd_aiming_precision_021_and_026_deg(tmp_path, monkeypatch):
    # thesis 6.3.3 / 7.1.2: 0.21 deg straight ahead and 0.26 deg at >= 30 deg azimuth
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    cells = [
        {"viewing": "Boresight", "azimuth_deg": az, "elevation_deg": 0, "repetition": 1}
        for az in (0, 30, -60)
    ]
    st = _study("hmd-aiming", subjects=16, cells=cells)
    t = read_parquet(simulate_study(st)["truth"])
    t["side"] = t["azimuth_deg"].astype(float).abs() >= 30
    per = t.groupby(["subject", "side"])["true_adcd_deg"].mean().unstack()
    n = len(per)
    for side, target in ((False, 0.21), (True, 0.26)):
        v = per[side]
        assert abs(v.mean() - target) < K_SE * v.std(ddof=1) / np.sqrt(n)
    assert per[True].mean() > per[False].mean()  # worse to the sides


def _spaam_residuals(root: Path, name: str):
    """Per alignment: recorded crosshair minus the marker's projection by the true camera
    through the recorded head pose, and the marker depth along the line of sight."""
    from pipeline.geometry.quaternion import quat_to_matrix
    from pipeline.ingest.alignments import read_alignments
    from pipeline.simulate.spaam import R_CAM_HEAD

    truth = read_parquet(root / "data" / name / "raw" / "truth.parquet")
    out = []
    for _, row in truth.iterrows():
        rec = read_alignments(root / "data" / name / row["source"])
        s = rec.samples
        R = quat_to_matrix(s[["qw", "qx", "qy", "qz"]].to_numpy())
        M = np.asarray(rec.meta["markers_m"])
        uv = np.asarray(rec.meta["pixels_px"])
        Xh = np.einsum("nji,nj->ni", R, M - s[["x_m", "y_m", "z_m"]].to_numpy())
        P = np.array([[row[f"P{r}{c}"] for c in range(4)] for r in range(3)])
        x = np.column_stack([Xh, np.ones(len(Xh))]) @ P.T
        e = np.array([row.eye_offset_x_m, row.eye_offset_y_m, row.eye_offset_z_m])
        z = (Xh - e) @ R_CAM_HEAD[2]
        out.append((row, uv - x[:, :2] / x[:, 2:3], uv, z))
    return out


@pytest.mark.parametrize("name,target", [("spaam-patterns", 4.3), ("spaam-patterns", 1.7)])
def test_spaam_alignment_noise(tmp_path, monkeypatch, name, target):
    # the "scaled" alignment model: the stated registration error, as the RMS Euclidean
    # error on the image plane (thesis 5.1); 4.3 px standing, 1.7 px seated (thesis 6.7.2).
    # The default studies build theirs from the sway instead (alignment_model = "pointing",
    # tests/test_spaam_pointing.py). Per axis the SD is target / sqrt(2); the SE of an SD
    # estimate from N values is sd / sqrt(2 N).
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    spaam = copy.deepcopy(load_study(REPO / "studies" / name).config["simulate"]["spaam"])
    spaam.update(alignment_model="scaled", alignment_sd_px=target)
    simulate_study(_study(name, sim={"spaam": spaam}))
    res = np.concatenate([r for _, r, _, _ in _spaam_residuals(tmp_path, name)])
    rms = np.sqrt(np.mean((res**2).sum(axis=1)))
    sd_axis = target / np.sqrt(2)
    assert abs(rms / np.sqrt(2) - sd_axis) < K_SE * sd_axis / np.sqrt(2 * res.size) + 0.05
    assert abs(res.std(axis=0, ddof=1) - sd_axis).max() < K_SE * sd_axis / np.sqrt(len(res)) + 0.05


def test_magic_pattern_has_equal_row_and_column_mean_depths(tmp_path, monkeypatch):
    # thesis fig. 7.2: with the Magic pattern every crosshair row and column has the same mean
    # depth (up to the depth jitter: SE jitter / sqrt(k)); Sequential's column means grow
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    st = _study("spaam-patterns", subjects=2)
    simulate_study(st)
    jit = st.config["simulate"]["spaam"]["depth_jitter_m"]
    k = st.config["simulate"]["spaam"]["grid_k"]
    for row, _, uv, z in _spaam_residuals(tmp_path, st.name):
        cols = np.unique(uv[:, 0])
        rows = np.unique(uv[:, 1])
        col_mean = np.array([z[uv[:, 0] == c].mean() for c in cols])
        row_mean = np.array([z[uv[:, 1] == r].mean() for r in rows])
        tol = 2 * K_SE * jit / np.sqrt(k)  # difference of two means
        if row["pattern"] == "Magic":
            assert np.ptp(col_mean) < tol and np.ptp(row_mean) < tol
        elif row["pattern"] == "Sequential":
            assert np.all(np.diff(col_mean) > 0) and np.ptp(col_mean) > 1.0
        else:
            assert np.ptp(z) < 8 * jit  # Static: one depth


def test_cli_simulate_refuses_a_study_without_simulate_table(monkeypatch, capsys):
    from pipeline.cli import main
    from pipeline.run import TEMPLATES_DIR

    monkeypatch.setenv("BORESIGHT_ROOT", str(REPO))
    assert main(["simulate", str(TEMPLATES_DIR / "template")]) == 2
    err = capsys.readouterr().err
    assert "simulate" in err and "template" in err


def test_cli_simulate_one_subject(tmp_path, monkeypatch):
    import shutil

    from pipeline.cli import main

    shutil.copytree(REPO / "studies" / "seated-spaam", tmp_path / "studies" / "seated-spaam")
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    assert main(["-q", "simulate", "seated-spaam", "--subject", "02"]) == 0
    files = sorted(p.name for p in (tmp_path / "data" / "seated-spaam" / "raw").rglob("*.csv"))
    assert files == ["Magic_rep1.csv", "Magic_rep2.csv", "Magic_rep3.csv"]


@pytest.mark.parametrize(
    "head,key",
    [
        ({"pitch_sd_deg": 1.0, "pitch_sd": 1.0}, "simulate.head.pitch_sd"),
        ({"pitch_sd_deg": -1.0}, "simulate.head.pitch_sd_deg"),
        ({"yaw_sd_deg": "1"}, "simulate.head.yaw_sd_deg"),
        ({"pitch_sd_deg": 1.0, "corner_hz": 0.0}, "simulate.head.corner_hz"),
    ],
)
def test_bad_head_table_is_named(tmp_path, monkeypatch, head, key):
    from pipeline.errors import InputError

    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    st = _study("hud-boresight", subjects=1, duration_s=0.5, sim={"head": head})
    with pytest.raises(InputError) as e:
        simulate_study(st)
    assert e.value.key == key
    assert not (tmp_path / "data" / st.name / "raw").exists()  # nothing half-written
