"""Simulator models (sway, aiming, eye, tracker) against their configuration and the thesis.

Tolerances are derived from the sample size: k standard errors of the statistic with the SE
computed from the simulated sample itself (sd / sqrt(n)), or from the statistic's known
sampling distribution (chi-square for a variance, F for a variance ratio).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from pipeline.geometry.quaternion import quat_rotate
from pipeline.simulate.aiming import (
    direction_from_angles,
    head_rotation_quaternions,
    hmd_orientation,
    hud_orientation,
    jitter_quaternions,
    look_rotation,
)
from pipeline.simulate.eye import draw_eye_offsets, eye_from_sensor, sensor_from_eye, skull_model
from pipeline.simulate.sway import (
    SwayModel,
    distance_from_center_point,
    lowpass_noise,
    settling_envelope,
    sway_path,
    sway_trajectories,
)
from pipeline.simulate.tracker import TrackerModel, measure

K_SE = 3.0  # tolerance: three standard errors


def test_lowpass_noise_has_unit_stationary_variance():
    # hand calculation (Parseval): dividing by sqrt(sum h^2) makes the stationary variance 1;
    # the last sample of n independent series has variance 1, and (n-1) s^2 ~ chi2(n-1)
    n = 3000
    w = np.random.default_rng(1).standard_normal((n, 2000, 1))
    y = lowpass_noise(w, 120.0, 0.5)[:, -1, 0]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1)
    assert lo < y.var(ddof=1) < hi


def test_sway_spectrum_is_below_1hz_and_ap_exceeds_ml():
    m = SwayModel()
    n_tr = 40
    rngs = [np.random.default_rng(i) for i in range(n_tr)]
    one = np.ones(n_tr)
    d = sway_trajectories(rngs, 3600, 120.0, m, one, one, np.full(n_tr, 0.25))
    f, p = signal.welch(d[:, :, 1], fs=120.0, nperseg=1024, axis=-1)
    frac = p[:, f <= 1.0].sum(axis=1) / p.sum(axis=1)
    # analytic fraction of the slow + fast + breathing power below 1 Hz from the filters'
    # frequency responses (scipy.signal.freqz), the same model written out by hand
    ff = np.linspace(0, 60, 20001)
    out = np.zeros_like(ff)
    for sd, fc in ((m.slow_sd_m[1], m.slow_corner_hz), (m.fast_sd_m[1], m.fast_corner_hz)):
        b, a = signal.butter(2, fc, fs=120.0)
        _, h = signal.freqz(b, a, worN=ff, fs=120.0)
        out += sd**2 * np.abs(h) ** 2 / np.trapezoid(np.abs(h) ** 2, ff)
    expected = (np.trapezoid(out[ff <= 1], ff[ff <= 1]) + m.breathing_m**2 / 2) / (
        np.trapezoid(out, ff) + m.breathing_m**2 / 2
    )
    assert expected > 0.9  # "most power below 1 Hz"
    se = frac.std(ddof=1) / np.sqrt(n_tr)
    assert abs(frac.mean() - expected) < K_SE * se + 0.01  # + Welch leakage of 1 bin
    sd = d.std(axis=1)
    assert (sd[:, 1] > sd[:, 0]).mean() > 0.9  # AP > ML in nearly every trial


def test_sway_path_and_spread_scale_with_their_factors():
    # path is linear in the fast amplitude and spread in the slow one: doubling both doubles
    # the path and DCP exactly (same random numbers), a hand calculation on the linear model
    m = SwayModel(breathing_m=0.0)
    rng_a = [np.random.default_rng(i) for i in range(5)]
    rng_b = [np.random.default_rng(i) for i in range(5)]
    one = np.ones(5)
    a = sway_trajectories(rng_a, 1200, 120.0, m, one, one, one * 0.25)
    b = sway_trajectories(rng_b, 1200, 120.0, m, 2 * one, 2 * one, one * 0.25)
    np.testing.assert_allclose(sway_path(b), 2 * sway_path(a), rtol=1e-12)
    np.testing.assert_allclose(
        distance_from_center_point(b), 2 * distance_from_center_point(a), rtol=1e-12
    )


def test_settling_envelope_matches_paper_ii_ratio():
    # thesis 7.1.1: 16 mm at the start, 11 mm after 12-15 s -> a(0) / a(13.5) = 16 / 11
    a = settling_envelope(np.array([0.0, 13.5]), best_s=13.5, depth=16 / 11 - 1)
    assert a[0] / a[1] == pytest.approx(16 / 11, rel=1e-12)
    t = np.linspace(0, 30, 3601)
    assert 12.0 <= t[np.argmin(settling_envelope(t))] <= 15.0


def test_look_rotation_is_a_proper_rotation_pointing_forward():
    f = np.random.default_rng(3).standard_normal((50, 3))
    f[:, 1] = np.abs(f[:, 1]) + 0.5
    R = look_rotation(f)
    np.testing.assert_allclose(
        np.einsum("nij,nik->njk", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[:, :, 1], f / np.linalg.norm(f, axis=1, keepdims=True), atol=1e-12)
    assert R[:, 2, 0] == pytest.approx(0.0, abs=1e-12)  # head x axis stays horizontal


def test_hmd_orientation_puts_the_pixel_on_the_marker():
    rng = np.random.default_rng(4)
    eye = np.array([0.0, 0.0, 1.65]) + 0.02 * rng.standard_normal((200, 3))
    marker = np.array([0.0, 0.0, 1.65]) + 3.4 * direction_from_angles(30.0, 10.0)
    e = np.array([0.03, -0.02, -0.08])
    pix = e + np.array([0.01, 1.0, 0.02])
    q = hmd_orientation(eye, marker, e, pix)
    ray = quat_rotate(q, np.broadcast_to(pix - e, eye.shape))
    u = marker - eye
    cos = np.einsum("ij,ij->i", ray, u) / np.linalg.norm(ray, axis=1) / np.linalg.norm(u, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def test_aiming_jitter_gives_001_deg_after_sway_removal():
    # thesis 6.3.2: precision about 0.01 deg once sway is compensated. With the pixel held on
    # the marker exactly, what remains is the jitter: its mean angle from the centre direction
    # is sd * sqrt(pi / 2) for an isotropic 2-D normal (Rayleigh mean), hand calculation.
    sd = 0.008
    vals = []
    for i in range(30):
        jq = jitter_quaternions(np.random.default_rng(i), 3600, 120.0, sd)
        f = quat_rotate(jq, np.broadcast_to([0.0, 1.0, 0.0], (3600, 3)))
        c = f.mean(0) / np.linalg.norm(f.mean(0))
        vals.append(np.degrees(np.arccos(np.clip(f @ c, -1, 1))).mean())
    vals = np.array(vals)
    se = vals.std(ddof=1) / np.sqrt(len(vals))
    assert abs(vals.mean() - sd * np.sqrt(np.pi / 2)) < K_SE * se + 0.0005
    assert abs(vals.mean() - 0.01) < 0.002


def test_head_rotation_has_the_configured_pitch_and_yaw_sd():
    # [simulate.head]: pitch about the head's x axis, yaw about its z axis, no roll; each
    # angle unit-variance low-pass noise times its SD. 10 series of 300 s at 0.3 Hz: the
    # pooled sample SD against the configured one, with the chi-square interval of a variance
    # on the effective number of independent samples (white noise through a 2nd-order
    # Butterworth at fc has an equivalent noise bandwidth of about 1.11 fc, so about
    # 2 x 1.11 fc x T independent values per series; hand calculation, a lenient bound).
    from scipy.spatial.transform import Rotation

    n, fs, fc = 36000, 120.0, 0.3
    sds = []
    for i in range(10):
        q = head_rotation_quaternions(np.random.default_rng(i), n, fs, 1.5, 0.75, fc)
        rv = np.degrees(Rotation.from_quat(q, scalar_first=True).as_rotvec())
        assert np.abs(rv[:, 1]).max() < 1e-12  # no roll
        sds.append(rv.std(axis=0))
    sds = np.array(sds)
    n_eff = 10 * 2 * 1.11 * fc * n / fs
    lo, hi = np.sqrt(stats.chi2.ppf([0.0005, 0.9995], n_eff) / n_eff)
    for axis, target in ((0, 1.5), (2, 0.75)):
        pooled = np.sqrt((sds[:, axis] ** 2).mean())
        assert lo * 0.97 < pooled / target < hi * 1.03  # + the finite-trial mean removed


def test_head_rotation_pivots_about_the_eye_so_the_sensor_moves_by_the_rotated_offset():
    # thesis 6.2.1: the head pitches about the eye; the eye stays where the sway puts it (on
    # the sight line to the far crosshair) and the sensor, offset from it by the skull model,
    # moves. Hand calculation for the eye at the crosshair's height looking straight ahead
    # (base orientation = identity, no sway tilt, no jitter) and a pure pitch theta about x:
    # R e = (e_x, e_y cos th - e_z sin th, e_y sin th + e_z cos th), the sensor s = eye - R e.
    e = np.array([0.0, 0.07375, -0.1075])  # average skull (pipeline/preprocess/eye.py)
    n = 400
    eye = np.broadcast_to([0.0, 0.0, 1.60], (n, 3)).copy()
    target = np.array([0.0, 13.8, 1.60])
    th = np.radians(1.5) * np.sin(np.linspace(0, 4 * np.pi, n))
    from scipy.spatial.transform import Rotation

    from pipeline.geometry.quaternion import rotation_to_quat

    hq = rotation_to_quat(Rotation.from_rotvec(np.outer(th, [1.0, 0.0, 0.0])))
    q = hud_orientation(eye, target, 1.55, 0.8, None, head_q=hq)
    s = sensor_from_eye(eye, q, e)
    expect = eye - np.column_stack(
        [
            np.full(n, e[0]),
            e[1] * np.cos(th) - e[2] * np.sin(th),
            e[1] * np.sin(th) + e[2] * np.cos(th),
        ]
    )
    np.testing.assert_allclose(s, expect, atol=1e-12)
    # the eye recovered from the sensor pose with the same offset is the eye, to rounding
    np.testing.assert_allclose(eye_from_sensor(s, q, e), eye, atol=1e-12)
    # at 1.5 deg the sensor has moved e_y (1 - cos) + e_z sin = 0.025 - 2.814 = -2.79 mm along
    # AP, the eye not at all
    k = int(np.argmax(th))
    assert (s[k, 1] - s[0, 1]) * 1e3 == pytest.approx(-2.79, abs=0.01)
    # the head's forward axis is pitched by theta from the sight line to the crosshair
    f = quat_rotate(q, np.broadcast_to([0.0, 1.0, 0.0], (n, 3)))
    np.testing.assert_allclose(np.arcsin(f[:, 2]), th, atol=1e-12)


def test_eye_offset_correction_of_the_head_term_by_hand():
    # The correction of thesis 6.2.2, mean |o_t - mean(o)| with o_t = R_t e: for small pitch
    # and yaw angles (p, y) about the eye, o_t - o_0 = (-e_y y, -e_z p, e_y p) to first order
    # (e_x = 0), so the correction of a pure pitch is sqrt(e_y^2 + e_z^2) |p| = 130.5 mm |p|:
    # with p ~ N(0, sd^2), its mean is 130.5 mm x sd x sqrt(2 / pi) (a half-normal mean),
    # 2.73 mm at hud-boresight's sd = 1.5 deg (its yaw, 0.75 deg, brings it to about 2.9 mm).
    # Checked on long series, where the trial mean removes little.
    e = np.array([0.0, 0.07375, -0.1075])
    sd = 1.5
    n, fs = 36000, 120.0
    vals = []
    for i in range(6):
        q = head_rotation_quaternions(np.random.default_rng(100 + i), n, fs, sd, 0.0, 0.3)
        o = quat_rotate(q, np.broadcast_to(e, (n, 3)))
        vals.append(np.linalg.norm(o - o.mean(0), axis=1).mean())
    expect = np.hypot(e[1], e[2]) * np.radians(sd) * np.sqrt(2 / np.pi)
    assert np.mean(vals) == pytest.approx(expect, rel=0.05)
    assert expect * 1e3 == pytest.approx(2.73, abs=0.01)


def test_eye_offset_round_trip_and_model_moments():
    rng = np.random.default_rng(5)
    mean, sd = skull_model("hmd")
    e = draw_eye_offsets(rng, mean, sd, 4000)
    # per-axis mean within 3 SE, per-axis SD within the chi-square interval
    assert np.all(np.abs(e.mean(0) - mean) < K_SE * sd / np.sqrt(len(e)))
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], len(e) - 1) / (len(e) - 1)
    assert np.all((e.var(0, ddof=1) / sd**2 > lo) & (e.var(0, ddof=1) / sd**2 < hi))
    q = np.random.default_rng(6).standard_normal((20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    eye = np.random.default_rng(7).standard_normal((20, 3))
    s = sensor_from_eye(eye, q, e[0])
    np.testing.assert_allclose(eye_from_sensor(s, q, e[0]), eye, atol=1e-12)
    # the preprocessing's eye_positions (pipeline/preprocess/eye.py) inverts the same relation
    from pipeline.preprocess.eye import eye_positions

    np.testing.assert_allclose(eye_positions(s, q, e[0]), eye, atol=1e-12)


def test_average_skull_is_the_preprocessing_model():
    from pipeline.preprocess.eye import AVERAGE_SKULL

    m, s = skull_model("average-skull")
    np.testing.assert_array_equal(m, AVERAGE_SKULL["mean_m"])
    np.testing.assert_array_equal(s, AVERAGE_SKULL["sd_m"])


def test_magnetic_noise_grows_with_distance_squared():
    n = 5000
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    tm = TrackerModel(
        kind="magnetic", position_sd_m=1e-4, reference_distance_m=0.5, emitter_m=(0.0, 0.0, 0.0)
    )
    sds = []
    for d in (0.3, 0.6):
        pos = np.tile([0.0, d, 0.0], (n, 1))
        m = measure(np.random.default_rng(int(d * 10)), pos, q, tm)
        sds.append((m.position_m - pos).std(ddof=1))
    # variance ratio (0.6 / 0.3)^4 = 16; F(3n-1, 3n-1) interval for the sample ratio
    ratio = sds[1] ** 2 / sds[0] ** 2 / 16.0
    lo, hi = stats.f.ppf([0.0005, 0.9995], 3 * n - 1, 3 * n - 1)
    assert lo < ratio < hi
    assert sds[0] == pytest.approx(1e-4 * (0.3 / 0.5) ** 2, rel=0.05)


def test_optical_noise_constant_spikes_dropouts_and_volume():
    n = 20000
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    pos = np.zeros((n, 3))
    pos[:, 0] = np.linspace(-1.0, 3.0, n)  # leaves the volume at x > 2
    tm = TrackerModel(
        kind="optical",
        position_sd_m=1e-4,
        spike_rate=0.001,
        spike_m=0.05,
        dropout_rate=0.001,
        dropout_mean_samples=5,
        volume_min_m=(-2, -2, -1),
        volume_max_m=(2, 2, 2),
    )
    m = measure(np.random.default_rng(8), pos, q, tm)
    assert np.isnan(m.position_m[pos[:, 0] > 2]).all()
    assert m.out_of_volume.sum() == int((pos[:, 0] > 2).sum())
    # spikes: Binomial(n_valid, p): within 4 SD of its mean
    valid = ~m.dropout
    k = m.spike.sum()
    mu, sdv = valid.sum() * 0.001, np.sqrt(valid.sum() * 0.001 * 0.999)
    assert abs(k - mu) < 4 * sdv
    err = np.linalg.norm(m.position_m - pos, axis=1)
    assert np.all(err[m.spike] > 0.04)
    assert np.nanmax(err[valid & ~m.spike]) < 0.001
    inside = valid & ~m.spike
    assert np.std(m.position_m[inside, 1]) == pytest.approx(1e-4, rel=0.05)
    # dropout runs: starts ~ Binomial, mean run length ~ geometric mean 5 (3 SE)
    runs = np.diff(np.concatenate([[0], (m.dropout & ~m.out_of_volume).astype(int), [0]]))
    lengths = np.flatnonzero(runs == -1) - np.flatnonzero(runs == 1)
    se = lengths.std(ddof=1) / np.sqrt(len(lengths))
    assert abs(lengths.mean() - 5.0) < K_SE * se + 0.5  # + overlap of runs merging


def test_timestamp_jitter_is_bounded_and_monotonic():
    n = 2000
    m = measure(
        np.random.default_rng(9),
        np.zeros((n, 3)),
        np.tile([1.0, 0, 0, 0], (n, 1)),
        TrackerModel(kind="optical", rate_hz=100.0, timestamp_jitter_s=0.002),
    )
    dt = np.diff(m.t_s)
    assert np.all(dt > 0)
    assert np.abs(m.t_s - np.arange(n) / 100.0 - (m.t_s[0] - 0)).max() <= 0.4 / 100.0 + 1e-12


def test_component_rotation_and_norms_equal_quat_rotate_and_linalg_norm_to_the_bit():
    """The simulator's rotation of vectors by quaternions a component at a time, and its row
    norms, against pipeline.geometry.quaternion.quat_rotate and np.linalg.norm (the
    references): the same bits on non-unit quaternions, NaN rows, a broadcast vector and
    zeros of both signs; sensor_from_eye gives eye - quat_rotate(q, e) exactly."""
    from pipeline.geometry.quaternion import quat_rotate
    from pipeline.simulate._quatcols import norm3, norm4, rotate
    from pipeline.simulate.eye import sensor_from_eye

    rng = np.random.default_rng(5)
    q = rng.normal(size=(3000, 4)) * rng.uniform(0.5, 2.0, size=(3000, 1))
    q[7] = np.nan
    q[8, 2] = np.nan
    q[9] = [1.0, -0.0, 0.0, -0.0]
    v = rng.normal(size=(3000, 3))
    for vec in (v, np.broadcast_to(np.array([0.03, -0.02, -0.08]), v.shape)):
        ref = quat_rotate(q, vec)
        got = np.stack(rotate(q, vec), axis=-1)
        assert got.tobytes() == ref.tobytes()
    assert norm4(*q.T).tobytes() == np.linalg.norm(q, axis=-1).tobytes()
    assert norm3(*v.T).tobytes() == np.linalg.norm(v, axis=-1).tobytes()
    e = np.array([0.0317, -0.02, -0.08])
    ref = v - quat_rotate(q, np.broadcast_to(e, v.shape))
    assert sensor_from_eye(v, q, e).tobytes() == ref.tobytes()


def _look_rotation_rows(forward, up=(0.0, 0.0, 1.0)):
    """look_rotation as rows of vectors (the earlier form): np.linalg.norm, np.cross, stack."""
    f = np.asarray(forward, float)
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    x = np.cross(f, np.broadcast_to(np.asarray(up, float), f.shape))
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, f)
    return np.stack([x, f, z], axis=-1)


def test_look_rotation_a_component_at_a_time_equals_the_row_form_to_the_bit():
    """look_rotation against the row form above (np.linalg.norm, np.cross, np.stack: the
    reference) for (N, 3), (1, 3) and (3,) directions, a per-row up and NaN and zero rows."""
    from pipeline.simulate.aiming import look_rotation

    rng = np.random.default_rng(2)
    f = rng.normal(size=(4000, 3))
    f[5] = np.nan
    f[6] = 0.0
    f[7] = [0.0, -0.0, 1.0]
    ups = rng.normal(size=(4000, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        for args in ((f,), (f[:1],), (f[3],), (f, ups), (f, (1.0, 0.0, 0.0))):
            got, ref = look_rotation(*args), _look_rotation_rows(*args)
            assert got.shape == ref.shape
            assert got.tobytes() == ref.tobytes()


def test_optical_noise_is_the_unscaled_draws_in_their_order():
    """Optical tracker noise does not depend on distance: the measured positions are the true
    ones plus the second draw of the stream (after the timestamp jitter) times
    ``position_sd_m``, bit for bit (the form with a scale of 1 everywhere gives the same
    products), and the orientation noise is the third draw as rotation vectors (hand check
    of the angle against scipy's rotation magnitude)."""
    from scipy.spatial.transform import Rotation

    from pipeline.geometry.quaternion import quat_angle_between

    n = 400
    rng = np.random.default_rng(21)
    pos = rng.normal(0.0, 0.1, (n, 3)) + [0.0, 0.0, 1.6]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    tm = TrackerModel(kind="optical", position_sd_m=0.001, orientation_sd_deg=0.5)
    out = measure(np.random.default_rng(5), pos, q, tm)
    ref = np.random.default_rng(5)
    ref.standard_normal(n)  # timestamp jitter
    z = ref.standard_normal((n, 3))
    rv = ref.standard_normal((n, 3)) * np.radians(0.5)
    np.testing.assert_array_equal(out.position_m, pos + z * (0.001 * np.ones(n))[:, None])
    ang = np.degrees(quat_angle_between(out.quat, q))
    np.testing.assert_allclose(ang, np.degrees(Rotation.from_rotvec(rv).magnitude()), atol=1e-9)
