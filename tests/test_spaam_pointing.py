"""The SPAAM pointing model (pipeline/simulate/spaam.py, alignment_model = "pointing"): the
registration error built from the sway during the press latency and the aiming jitter.

References: the displacement recomputed from an independent sway trajectory with the same
seed (pipeline.simulate.sway); the pixel error of each alignment recomputed by hand from the
ideal marker ray, the displacement and the pinhole K; the error's size against the
closed-form expectation f^2 E|d_perp|^2 E[1/Z^2].
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.geometry.quaternion import quat_to_matrix
from pipeline.simulate.spaam import R_CAM_HEAD, _display, _press_sway, simulate_session
from pipeline.simulate.sway import SwayModel, sway_trajectories

SWAY = {
    "slow_sd_m": [0.0099, 0.026, 0.013],
    "fast_sd_m": [0.00092, 0.00135, 0.00045],
    "slow_corner_hz": 0.10,
    "fast_corner_hz": 1.2,
    "subject_sd_log": 0.0,
    "breathing_sd_hz": 0.0,
}
EYE = np.array([0.0317, -0.02, -0.08])


def _cfg(latency=0.25, jitter=0.0) -> dict:
    return {
        "spaam": {
            "alignment_model": "pointing",
            "press_latency_s": latency,
            "jitter_deg": jitter,
            "device_sd_m": 0.0,
            "marker_m": [0.0, 3.0, 1.5],
        },
        "sway": dict(SWAY),
        "tracker": {
            "kind": "optical",
            "rate_hz": 120.0,
            "position_sd_m": 0.0,
            "orientation_sd_deg": 0.0,
        },
        "eye": {"model": "hmd"},
    }


def test_press_sway_is_the_trajectory_moved_on_by_the_latency():
    t = np.array([0.0, 7.3, 15.1041, 22.8])
    d = _press_sway(np.random.default_rng(8), _cfg(), t, 0.25)
    # the same draws by hand: amplitude factor exp(0) = 1, rate 0.25 Hz, then the trajectory
    # at 120 Hz; the press arrives 0.25 s after each aligned moment and the tracker's latest
    # sample then is recorded, floor((t + 0.25) 120); the aligned position is interpolated
    rng = np.random.default_rng(8)
    rng.standard_normal(), rng.standard_normal()
    j = [math.floor((ti + 0.25) * 120) for ti in t]
    p = sway_trajectories(
        [rng],
        j[-1] + 2,
        120.0,
        SwayModel.from_config(SWAY),
        np.ones(1),
        np.ones(1),
        np.full(1, 0.25),
    )[0]
    for k, ti in enumerate(t):
        i = math.floor(ti * 120)
        w = ti * 120 - i
        assert np.allclose(d[k], p[j[k]] - ((1 - w) * p[i] + w * p[i + 1]), atol=1e-15)
    # 15.1041 s lies 0.49 samples past sample 1812: recorded sample 1842, 29.51 samples on
    assert j[2] == 1842
    # no latency, aligned on a sample: nothing moves
    zero = _press_sway(np.random.default_rng(8), _cfg(), np.array([0.0, 2.0, 4.5]), 0.0)
    assert np.abs(zero).max() == 0.0


def test_pointing_error_is_the_sway_across_the_line_of_sight_over_depth():
    ses = simulate_session(np.random.default_rng(2), _cfg(), "Magic", EYE)
    disp = _display(_cfg())
    rows, d = ses["rows"], ses["press_displacement_m"]
    R = quat_to_matrix(rows[:, 5:9])  # head orientation (tracker noise 0, jitter 0)
    S = rows[:, 2:5]
    # by hand: the marker seen from the eye displaced by d, the head not turned
    eye = S + np.einsum("nij,j->ni", R, EYE)
    Xh = np.einsum("nji,nj->ni", R, rows[:, 11:14] - eye)  # marker from the eye, head frame
    xc = Xh @ R_CAM_HEAD.T @ disp.K().T
    err = xc[:, :2] / xc[:, 2:3] - rows[:, 9:11]
    assert np.allclose(err, ses["pixel_error_px"], atol=1e-6)
    # to first order: f times the displacement across the ray over the depth,
    # du = -f (d_x - (x / z) d_z) / z in camera axes (x / z: the crosshair off the axis)
    dh = np.einsum("nji,nj->ni", R, d) @ R_CAM_HEAD.T  # displacement in camera axes
    xcam = Xh @ R_CAM_HEAD.T
    z = xcam[:, 2:3]
    first = -disp.f_px * (dh[:, :2] - xcam[:, :2] / z * dh[:, 2:3]) / z
    assert np.abs(err - first).max() < 0.02 * np.abs(first).max() + 0.01
    assert np.abs(err).max() > 0.5  # the sway does move the click


def test_pointing_error_size_and_bad_model():
    # many sessions: RMS error vs f sqrt(E|d_perp|^2 E[1/Z^2]) computed from the draws
    errs, pred = [], []
    for s in range(12):
        ses = simulate_session(np.random.default_rng(100 + s), _cfg(), "Magic", EYE)
        R = quat_to_matrix(ses["rows"][:, 5:9])
        dh = np.einsum("nji,nj->ni", R, ses["press_displacement_m"]) @ R_CAM_HEAD.T
        errs.append(ses["pixel_error_px"])
        pred.append(dh[:, :2])
    f = _display(_cfg()).f_px
    depth = np.linspace(1.0, 3.0, 25)  # the Magic levels of the default 1-3 m workspace
    d2 = (np.concatenate(pred) ** 2).sum(axis=1).mean()
    rms = np.sqrt((np.concatenate(errs) ** 2).sum(axis=1).mean())
    assert rms == pytest.approx(f * math.sqrt(d2 * np.mean(1.0 / depth**2)), rel=0.25)
    with pytest.raises(InputError) as e:
        cfg = _cfg()
        cfg["spaam"]["alignment_model"] = "sway"
        simulate_session(np.random.default_rng(0), cfg, "Magic", EYE)
    assert e.value.key == "simulate.spaam.alignment_model"


def test_default_spaam_studies_share_hmd_aimings_sway():
    # one sway model for both postures: spaam-patterns (standing) uses hmd-aiming's sway as
    # it is; seated-spaam scales its amplitudes by the thesis's seated / standing head-aiming
    # precision 0.09 / 0.21 deg (7.1.2), rounded to 0.01 mm; both build their registration
    # error from it with the same latency and jitter
    from pipeline.study import load_study

    root = Path(__file__).resolve().parents[1] / "studies"
    sim = {
        n: load_study(root / n).config["simulate"]
        for n in ("hmd-aiming", "spaam-patterns", "seated-spaam")
    }
    ref, standing, seated = (
        sim["hmd-aiming"]["sway"],
        sim["spaam-patterns"]["sway"],
        sim["seated-spaam"]["sway"],
    )
    assert standing == ref
    for key in ("slow_sd_m", "fast_sd_m"):
        assert np.allclose(seated[key], np.array(ref[key]) * 0.09 / 0.21, atol=5e-6)
    assert seated["breathing_m"] == pytest.approx(ref["breathing_m"] * 0.09 / 0.21, abs=5e-6)
    for key in ("slow_corner_hz", "fast_corner_hz", "breathing_hz", "subject_sd_log"):
        assert seated[key] == ref[key]
    a, b = sim["spaam-patterns"]["spaam"], sim["seated-spaam"]["spaam"]
    for key in ("alignment_model", "press_latency_s", "jitter_deg"):
        assert a[key] == b[key]
    assert a["alignment_model"] == "pointing"
    assert a["jitter_deg"] == sim["hmd-aiming"]["aiming"]["jitter_deg"]
