"""pipeline.preprocess: filters against scipy/numpy and hand definitions; eye offset geometry;
the stage end to end on a tiny study."""

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.spatial.transform import Rotation

from pipeline.errors import InputError
from pipeline.ingest.recording import Flag
from pipeline.preprocess import (
    butterworth_lowpass,
    eye_positions,
    hampel,
    offset_variants,
    preprocess_study,
    quaternion_hygiene,
    resample_uniform,
    skull_offset,
    trial_window,
)
from pipeline.preprocess.filters import MAD_SCALE, quaternion_lowpass
from pipeline.store import read_parquet, read_provenance, write_parquet


def _hampel_loop(x, k, t):
    """Direct implementation of the documented definition (nearest-sample edges)."""
    n = len(x)
    xp = np.concatenate([[x[0]] * k, x, [x[-1]] * k])
    med = np.array([np.median(xp[i : i + 2 * k + 1]) for i in range(n)])
    r = np.abs(x - med)
    rp = np.concatenate([[r[0]] * k, r, [r[-1]] * k])
    s = MAD_SCALE * np.array([np.median(rp[i : i + 2 * k + 1]) for i in range(n)])
    bad = r > t * s
    return np.where(bad, med, x), bad


def test_hampel_equals_direct_loop_and_finds_spikes():
    rng = np.random.default_rng(0)
    t = np.arange(600) / 120
    x = 0.01 * np.sin(2 * np.pi * 0.3 * t) + rng.normal(0, 1e-4, len(t))
    spikes = rng.choice(len(t), 6, replace=False)
    x[spikes] += 0.02
    ours, bad = hampel(x, 3, 3.0)
    ref, refbad = _hampel_loop(x, 3, 3.0)
    assert np.array_equal(bad, refbad) and np.allclose(ours, ref)
    assert set(spikes) <= set(np.flatnonzero(bad))  # every injected spike found
    assert np.abs(ours[spikes] - 0.01 * np.sin(2 * np.pi * 0.3 * t[spikes])).max() < 1e-3
    # batched (trials, N, D) equals per-column calls
    xb = np.stack([np.c_[x, x[::-1]]] * 2)
    ob, sb = hampel(xb, 3, 3.0)
    assert np.allclose(ob[1, :, 1], hampel(x[::-1], 3, 3.0)[0])
    assert np.array_equal(sb[0], bad | hampel(x[::-1], 3, 3.0)[1])


def test_resample_matches_numpy_interp_and_counts():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.005, 0.012, 400))
    t -= t[0]
    v = np.c_[np.sin(t), np.cos(3 * t)]
    tn, out, fl, n_int = resample_uniform(t, v, 100.0, snap_fraction=0.0)
    assert np.allclose(out[:, 0], np.interp(tn, t, v[:, 0]))  # numpy
    assert np.allclose(np.diff(tn), 0.01)
    assert n_int == int((fl & Flag.INTERPOLATED).astype(bool).sum()) and n_int >= len(tn) - 2
    # an already uniform series at its own rate is not interpolated
    tu = np.arange(100) / 50
    _, o2, f2, n2 = resample_uniform(tu, np.c_[tu], 50.0)
    assert n2 == 0 and np.array_equal(o2[:, 0], tu) and not f2.any()
    with pytest.raises(InputError):
        resample_uniform(np.array([0.0, 0.0, 1.0]), np.zeros((3, 1)), 10.0)


def test_resample_keeps_rounded_timestamps_and_fills_only_gaps():
    # 120 Hz written with 6 decimals (0.008333 / 0.008334 s steps), frames 50-52 lost:
    # only the 3 lost frames are interpolated (hand count); the others keep their values
    t = np.round(np.arange(600) / 120.0, 6)
    keep = np.ones(600, bool)
    keep[50:53] = False
    v = np.sin(t)[:, None]
    tn, out, fl, n_int = resample_uniform(t[keep], v[keep], 120.0)
    assert len(tn) == 600 and n_int == 3
    assert np.array_equal(out[keep, 0], v[keep, 0])
    assert np.array_equal(np.flatnonzero(fl & Flag.INTERPOLATED), [50, 51, 52])
    # the gap is filled by linear interpolation between its neighbours (numpy.interp)
    np.testing.assert_allclose(out[50:53, 0], np.interp(tn[50:53], t[keep], v[keep, 0]), rtol=1e-12)


def test_butterworth_is_zero_phase_and_half_amplitude_at_cutoff():
    fs = 1000.0
    t = np.arange(20000) / fs
    x = np.c_[np.sin(2 * np.pi * 2 * t), np.sin(2 * np.pi * 10 * t)]
    y = butterworth_lowpass(x, fs, 10.0, 4)
    b, a = signal.butter(4, 10.0, fs=fs)
    assert np.allclose(y, signal.filtfilt(b, a, x, axis=0))  # scipy
    mid = slice(5000, 15000)
    # 2 Hz passes unchanged in phase and amplitude; at the cutoff filtfilt gives |H|^2 = 1/2
    assert np.max(np.abs(y[mid, 0] - x[mid, 0])) < 1e-3
    assert np.max(np.abs(y[mid, 1])) == pytest.approx(0.5, abs=0.01)
    assert np.corrcoef(y[mid, 1], x[mid, 1])[0, 1] > 0.9999  # no phase lag
    with pytest.raises(InputError, match="Nyquist"):
        butterworth_lowpass(x, 20.0, 10.0)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 60.0))
def test_quaternion_lowpass_filters_the_rotation_vectors_about_the_mean(seed, spread_deg):
    # scipy: the rotation vectors of the samples about their chordal mean (scipy Rotation),
    # filtered by scipy.signal.filtfilt with the same Butterworth, mapped back; any base
    # orientation, head-aiming excursions up to tens of degrees, random sign flips (q and -q
    # are one rotation and the output keeps each sample's sign)
    rng = np.random.default_rng(seed)
    n, fs, fc = 300, 120.0, 10.0
    base = Rotation.random(random_state=seed)
    drift = np.cumsum(rng.normal(0, 1, (n, 3)), axis=0)
    drift *= np.radians(spread_deg) / max(np.abs(drift).max(), 1e-9)
    rv = drift + rng.normal(0, np.radians(0.05), (n, 3))
    q = (base * Rotation.from_rotvec(rv)).as_quat(scalar_first=True)
    sign = rng.choice([-1.0, 1.0], n)
    qs = q * sign[:, None]
    out = quaternion_lowpass(qs[None], fs, fc, 4)[0]
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    assert np.all(np.sign(np.einsum("ij,ij->i", out, qs)) > 0)  # each sample's hemisphere
    al = qs * np.sign(qs @ qs[0])[:, None]
    m = Rotation.from_quat(al.sum(0) / np.linalg.norm(al.sum(0)), scalar_first=True)
    r = (m.inv() * Rotation.from_quat(qs, scalar_first=True)).as_rotvec()
    b, a = signal.butter(4, fc, fs=fs)
    expect = m * Rotation.from_rotvec(signal.filtfilt(b, a, r, axis=0))
    got = Rotation.from_quat(out, scalar_first=True)
    assert np.allclose((expect.inv() * got).magnitude(), 0.0, atol=1e-9)
    # a constant orientation is returned unchanged
    const = np.broadcast_to(q[0], (n, 4))
    np.testing.assert_allclose(quaternion_lowpass(const[None], fs, fc)[0], const, atol=1e-12)


def test_quaternion_lowpass_removes_white_orientation_noise_as_the_position_filter_does():
    # white rotation noise of SD s per axis through the zero-phase 4th-order Butterworth at
    # 10 Hz of 120 Hz samples keeps the fraction sum(h^2) of its variance, h the impulse
    # response of filtfilt (computed here by filtering a unit impulse with scipy)
    n, fs, fc, s = 6000, 120.0, 10.0, np.radians(0.01)
    rng = np.random.default_rng(3)
    q = Rotation.from_rotvec(rng.normal(0, s, (n, 3))).as_quat(scalar_first=True)
    out = quaternion_lowpass(q[None], fs, fc)[0]
    rv = Rotation.from_quat(out, scalar_first=True).as_rotvec()
    b, a = signal.butter(4, fc, fs=fs)
    imp = np.zeros(2001)
    imp[1000] = 1.0
    gain = np.sqrt((signal.filtfilt(b, a, imp) ** 2).sum())
    mid = slice(200, n - 200)
    assert rv[mid].std(axis=0) / s == pytest.approx(np.full(3, gain), rel=0.05)
    assert 0.35 < gain < 0.45  # 0.01 deg of noise becomes about 0.004 deg


def test_quaternion_lowpass_refuses_rotations_where_rotation_vectors_wrap():
    # one sample at 0 deg, 59 at 178 deg about z: the mean lies near 178 deg, the first
    # sample about 176 deg from it
    ang = np.r_[0.0, np.full(59, 178.0)]
    q = Rotation.from_rotvec(np.radians(ang)[:, None] * [0, 0, 1]).as_quat(scalar_first=True)
    with pytest.raises(InputError, match="170 deg"):
        quaternion_lowpass(q[None], 120.0, 10.0)


def test_trial_window_counts():
    t = np.arange(0, 32, 0.5)
    keep, dropped = trial_window(t, 0.0, 30.0)
    assert keep.sum() == 60 and dropped == 4


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_quaternion_hygiene_keeps_rotations(seed):
    rng = np.random.default_rng(seed)
    r = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (40, 3)), axis=0))
    q = r.as_quat(scalar_first=True)
    sign = rng.choice([-1.0, 1.0], 40)
    scale = rng.uniform(0.9, 1.1, 40)
    messy = q * (sign * scale)[:, None]
    clean, changed, n_renorm, n_flip = quaternion_hygiene(messy)
    assert np.allclose(np.linalg.norm(clean, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", clean[1:], clean[:-1]) > 0)  # one hemisphere
    # same rotations as scipy's
    assert np.allclose(Rotation.from_quat(clean, scalar_first=True).as_matrix(), r.as_matrix())
    assert n_renorm == int((np.abs(scale - 1) > 1e-6).sum())
    assert changed.sum() >= max(n_renorm, n_flip)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_eye_stays_put_when_head_rotates_about_it(seed):
    """Rotation about the eye: the sensor moves, the eye position computed from it does not."""
    rng = np.random.default_rng(seed)
    eye = np.array([0.1, -0.2, 1.6])
    o = np.array([0.03, 0.08, -0.115])
    rot = Rotation.from_rotvec(rng.normal(0, 0.05, (30, 3)))
    q = rot.as_quat(scalar_first=True)
    sensor = eye - rot.apply(o)  # scipy Rotation
    e = eye_positions(sensor, q, o, "sensor")
    assert np.allclose(e, eye, atol=1e-12)
    # "mean" reference: the offset given at the mean orientation; a constant pre-rotation of
    # the sensor (mounting) then does not change the result
    mount = Rotation.from_euler("z", 30, degrees=True)
    q2 = (rot * mount).as_quat(scalar_first=True)
    e1 = eye_positions(sensor, q, o, "mean")
    e2 = eye_positions(sensor, q2, o, "mean")
    assert np.allclose(e1, e2, atol=1e-9)


def test_offset_variants_and_model():
    m = skull_offset()
    o = np.array(m["vector_m"])
    v = offset_variants(o, m["pooled_sd_m"], 1.0)
    L = np.linalg.norm(o)
    assert np.linalg.norm(v["long"]) == pytest.approx(L + 0.0075)
    assert np.linalg.norm(v["short"]) == pytest.approx(L - 0.0075)
    assert np.allclose(np.cross(v["long"], o), 0)  # same direction
    # a vector in tracker letters (ARI: anterior, right, inferior) is mapped into RAS
    s = skull_offset({"vector_m": [0.08, 0.0317, 0.115]}, "ARI")
    assert np.allclose(s["vector_m"], [0.0317, 0.08, -0.115])
    with pytest.raises(InputError, match="eye_offset"):
        skull_offset({"vectr_m": [0, 0, 0]})


STUDY = """
[study]
name = "tiny"
[design]
subjects = ["01", "02"]
factors = {viewing = ["EyesOpen", "Boresight"]}
trial_window_s = [0.0, 4.0]
[tracker]
format = "polhemus"
files = "raw/sub-{subject}/{viewing}.txt"
[preprocess]
spike_window_s = 0.05
lowpass_hz = 8.0
[eye_offset]
model = "average-skull"
"""


def _tiny_project(project, spike=True):
    (project / "studies" / "tiny").mkdir(parents=True)
    (project / "studies" / "tiny" / "study.toml").write_text(STUDY)
    frames, trials = [], []
    fs = 60.0
    for s in ("01", "02"):
        for v in ("EyesOpen", "Boresight"):
            trial = f"sub-{s}/{v}"
            n = int(4.5 * fs)
            t = np.arange(n) / fs
            pos = np.c_[0.002 * np.sin(t), 0.003 * np.cos(t), 1.6 + 0 * t]
            if spike:
                pos[100, 1] += 0.05
            rv = np.c_[0.02 * np.sin(2 * t), 0 * t, 0 * t]
            q = Rotation.from_rotvec(rv).as_quat(scalar_first=True)
            q[::7] *= -1
            flags = np.zeros(n, np.uint16)
            t[50] = t[49]
            flags[50] = Flag.DUPLICATE_TIME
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
                        "flags": flags,
                    }
                )
            )
            trials.append(
                {
                    "study": "tiny",
                    "subject": s,
                    "session": "",
                    "trial": trial,
                    "viewing": v,
                    "nominal_rate_hz": fs,
                }
            )
    d = project / "data" / "tiny" / "ingested"
    write_parquet(pd.concat(frames, ignore_index=True), d / "samples.parquet", {"stage": "test"})
    write_parquet(pd.DataFrame(trials), d / "trials.parquet", {"stage": "test"})


def test_preprocess_study_end_to_end(project):
    _tiny_project(project)
    out = preprocess_study("tiny")
    eye = read_parquet(out["eye"])
    schema = json.loads(
        (
            __import__("pathlib").Path(__file__).parents[1] / "data_schema" / "eye.schema.json"
        ).read_text()
    )
    assert list(eye.columns) == [c["name"] for c in schema["columns"]]
    c = out["counts"]
    # per trial: 1 duplicate stamp dropped -> irregular -> resampled; window keeps 4 s at 60 Hz
    assert c["dropped_timestamps"] == 4
    assert c["samples_out"] == 4 * 240
    assert c["spikes"] >= 4  # the injected spike in every trial
    assert c["sign_flipped"] > 0
    assert ((eye["flags"].to_numpy() & int(Flag.SPIKE)) > 0).sum() == c["spikes"]
    g = eye[eye.trial == "sub-01/EyesOpen"]
    assert g.t_s.max() < 4.0 and np.allclose(np.diff(g.t_s), 1 / 60)
    # forward vector is unit length; the long variant is farther from the sensor than nominal
    assert np.allclose(np.linalg.norm(g[["forward_x", "forward_y", "forward_z"]], axis=1), 1)
    dn = np.linalg.norm(
        g[["eye_x_m", "eye_y_m", "eye_z_m"]].to_numpy()
        - g[["sensor_x_m", "sensor_y_m", "sensor_z_m"]].to_numpy(),
        axis=1,
    )
    dl = np.linalg.norm(
        g[["eye_long_x_m", "eye_long_y_m", "eye_long_z_m"]].to_numpy()
        - g[["sensor_x_m", "sensor_y_m", "sensor_z_m"]].to_numpy(),
        axis=1,
    )
    assert np.allclose(dl - dn, 0.0075)
    prov = read_provenance(out["eye"])
    assert prov["stage"] == "preprocess" and prov["parameters"]["lowpass_hz"] == 8.0
    assert len(prov["inputs"]) == 2
    tr = read_parquet(out["trials"])
    assert {"spikes", "interpolated", "dropped_window"} <= set(tr.columns) and len(tr) == 4
    # same inputs -> same bytes
    b1 = out["eye"].read_bytes()
    preprocess_study("tiny")
    assert out["eye"].read_bytes() == b1


def test_preprocess_unknown_key_is_named(project):
    _tiny_project(project)
    p = project / "studies" / "tiny" / "study.toml"
    p.write_text(STUDY.replace("lowpass_hz = 8.0", "lowpas_hz = 8.0"))
    # the study schema names the table and the key, and lists the known keys
    with pytest.raises(InputError, match="preprocess: unknown key 'lowpas_hz'; expected one of"):
        preprocess_study("tiny")


def test_hampel_min_deviation_on_quantised_data():
    """Quantised output (0.1 mm steps, noise below a step) makes the running MAD 0; without a
    floor every step off the running median is a "spike". With the 2 mm floor only the
    injected 20 mm spike is found."""
    rng = np.random.default_rng(0)
    t = np.arange(1200) / 120
    x = np.round((0.004 * np.sin(2 * np.pi * 0.2 * t) + rng.normal(0, 5e-5, len(t))) / 1e-4) * 1e-4
    x[500] += 0.02
    _, bad0 = hampel(x, 3, 3.0)
    _, bad = hampel(x, 3, 3.0, min_deviation=0.002)
    assert bad0.sum() > 10  # the failure the floor prevents
    assert np.flatnonzero(bad).tolist() == [500]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_rotate_fixed_equals_scipy(seed):
    from pipeline.preprocess.eye import rotate_fixed

    rng = np.random.default_rng(seed)
    q = rng.normal(size=(20, 4)) * rng.uniform(0.5, 2.0)  # unnormalised on purpose
    v = rng.normal(size=3)
    ref = Rotation.from_quat(q, scalar_first=True).apply(v)  # scipy normalises too
    assert np.allclose(rotate_fixed(q, v), ref, atol=1e-12)


def test_planar_centre_of_pressure_trial_is_kept():
    """Force-plate data has no z and no orientation: rows are not 'missing' for that."""
    from pipeline.preprocess import preprocess_params, preprocess_trials

    t = np.arange(600) / 100
    pos = np.c_[0.01 * np.sin(t), 0.01 * np.cos(t), np.full_like(t, np.nan)]
    tr = {
        "trial": "cop",
        "t_s": t,
        "position_m": pos,
        "quaternion": np.full((600, 4), np.nan),
        "flags": np.zeros(600, np.uint16),
        "nominal_rate_hz": 100.0,
    }
    eye, counts = preprocess_trials(
        [tr], preprocess_params(None, {"lowpass_hz": 10.0}), skull_offset()
    )
    assert counts[0].dropped_missing == 0 and len(eye) == 600
    # without orientation the eye position is the (filtered) sensor position
    assert np.allclose(eye.eye_x_m, eye.sensor_x_m) and eye.eye_z_m.isna().all()


def test_cut_trials_equals_a_pandas_group_per_trial():
    """Trials cut from whole columns at offsets equal the pandas groups the stage used
    (``groupby(trial as str, sort=False)``): same trials in order of first row, same rows in
    table order, same dtypes; rows shuffled and trial ids given as categories or numbers."""
    import numpy as np
    import pandas as pd

    from pipeline.preprocess.stage import _str_codes, cut_trials

    rng = np.random.default_rng(5)
    n = 500
    df = pd.DataFrame(
        {
            "trial": rng.choice(["b", "a", "c10", "c2"], n),
            "sensor": rng.choice(["head", "hand"], n),
            "t_s": rng.random(n),
            "x_m": rng.random(n),
            "y_m": rng.random(n),
            "z_m": np.where(rng.random(n) < 0.1, np.nan, rng.random(n)),
            "qw": rng.random(n),
            "qx": rng.random(n),
            "qy": rng.random(n),
            "qz": rng.random(n),
            "flags": rng.integers(0, 9, n).astype(np.uint16),
        }
    )
    for trial in (
        df["trial"],
        df["trial"].astype("category"),
        df["trial"].map({"b": 2, "a": 1, "c10": 10, "c2": 3}),
    ):
        d = df.assign(trial=trial)
        code, names = _str_codes(d["sensor"])
        got = cut_trials(d, code == names.index("head"))
        s = d[d["sensor"].astype(str) == "head"]
        ref = list(s.groupby(s["trial"].astype(str), sort=False, observed=True))
        assert [g["trial"] for g in got] == [k for k, _ in ref]
        for g, (_, r) in zip(got, ref):
            np.testing.assert_array_equal(g["t_s"], r["t_s"].to_numpy(float))
            np.testing.assert_array_equal(g["position_m"], r[["x_m", "y_m", "z_m"]].to_numpy())
            np.testing.assert_array_equal(
                g["quaternion"], r[["qw", "qx", "qy", "qz"]].to_numpy(float)
            )
            assert g["flags"].dtype == np.uint16
            np.testing.assert_array_equal(g["flags"], r["flags"].to_numpy(np.uint16))


def _messy_trial(rng, n, *, planar=False, no_q=False):
    """A tracker trial with what preprocessing repairs: flagged and backward stamps, gaps,
    missing values, unnormalised and sign-flipped quaternions, a near-180 deg step."""
    t = np.cumsum(rng.choice([1 / 120, 1 / 120, 2 / 120, 0.0083], n))
    t = np.round(t, 6)
    back = rng.choice(n, 3, replace=False)
    t[back] -= 0.02  # backward stamps, not flagged
    flags = np.where(rng.random(n) < 0.02, np.uint16(Flag.DUPLICATE_TIME), np.uint16(0))
    pos = rng.normal(0, 0.01, (n, 3)) + [0.0, 0.0, 1.6]
    if planar:
        pos[:, 2] = np.nan
    pos[rng.random(n) < 0.01, 1] = np.nan
    q = rng.normal(0, 0.05, (n, 4)) + [1.0, 0.0, 0.0, 0.0]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[rng.random(n) < 0.3] *= -1.0  # sign flips
    q[rng.random(n) < 0.1] *= 1.001  # renormalised
    q[rng.random(n) < 0.01, 2] = np.nan
    k = n // 2
    q[k] = [0.0, 1.0, 0.0, 0.0]  # orthogonal to its neighbours: a dot product near 0
    q[k + 1] = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 1e-17]
    if no_q:
        q[:] = np.nan
    return t, pos, q, flags


def _phase1_rows(t, pos, q, flags, nominal_hz, p) -> tuple:
    """The stage's per-trial steps on ``(N, 3)`` / ``(N, 4)`` row arrays, as the stage ran them
    before it worked on 1-D columns: the reference of the column path (drop bad rows,
    quaternion hygiene, resample, trial window)."""
    from pipeline.preprocess.filters import (
        is_uniform,
        quaternion_hygiene,
        resample_uniform,
        trial_window,
    )
    from pipeline.preprocess.stage import TrialCounts

    c = TrialCounts(samples_in=len(t))
    flags = np.asarray(flags, dtype=np.uint16).copy()
    bad_t = (flags & np.uint16(Flag.DUPLICATE_TIME | Flag.NONMONOTONIC_TIME)) != 0
    # after dropping flagged stamps, anything still not increasing goes too
    keep = ~bad_t
    c.dropped_timestamps = int(bad_t.sum())
    tk = t[keep]
    if len(tk) > 1:
        runmax = np.maximum.accumulate(tk)
        later = np.concatenate([[True], tk[1:] > runmax[:-1]])
        idx = np.flatnonzero(keep)
        keep[idx[~later]] = False
        c.dropped_timestamps += int((~later).sum())
    has_q = np.isfinite(q).any()
    present = np.isfinite(pos).any(axis=0)  # a force plate provides no z
    missing = ~np.isfinite(pos[:, present]).all(axis=1)
    if has_q:
        missing |= ~np.isfinite(q).all(axis=1)
    missing &= keep
    c.dropped_missing = int(missing.sum())
    keep &= ~missing
    t, pos, q, flags = t[keep], pos[keep], q[keep], flags[keep]
    if len(t) < 4:
        raise InputError(f"only {len(t)} usable samples", key="samples")
    if has_q:
        q, changed, c.renormalised, c.sign_flipped = quaternion_hygiene(q, p["quaternion_tol"])
        flags[changed] |= np.uint16(Flag.RENORMALISED)
    rate = p["resample_hz"]
    uniform = is_uniform(t)
    if rate is None and not uniform:
        rate = nominal_hz if nominal_hz and np.isfinite(nominal_hz) else 1.0 / np.median(np.diff(t))
    if rate is not None:
        vals = np.concatenate([pos, q], axis=1)
        t, vals, flags, c.interpolated = resample_uniform(
            t, vals, float(rate), flags, quaternion_columns=slice(3, 7) if has_q else None
        )
        pos, q = vals[:, :3], vals[:, 3:]
        c.resampled = True
        c.rate_hz = float(rate)
    else:
        c.rate_hz = float(1.0 / np.median(np.diff(t)))
    tw = p["trial_window_s"]
    if tw is not None:
        t0 = t[0]
        w, c.dropped_window = trial_window(t - t0, float(tw[0]), float(tw[1]))
        t, pos, q, flags = t[w] - t0, pos[w], q[w], flags[w]
    return t, pos, q, flags, c


def test_phase1_on_columns_equals_the_row_path_bit_for_bit():
    """The stage's per-trial steps on separate 1-D columns (``_phase1_columns``) against the
    row-array path (``_phase1_rows`` above, the earlier implementation): the same arrays bit for bit
    and the same counts, on trials with every kind of repair, planar and orientation-free
    trials, with and without resampling and a trial window."""
    from pipeline.preprocess import preprocess_params
    from pipeline.preprocess.stage import _phase1_columns

    rng = np.random.default_rng(11)
    for case in range(12):
        t, pos, q, flags = _messy_trial(rng, 700, planar=case % 4 == 1, no_q=case % 4 == 2)
        over = {"trial_window_s": [0.5, 4.0] if case % 3 else None}
        if case % 4 == 3:
            over["resample_hz"] = 100.0
        p = preprocess_params(None, over)
        nominal = 120.0 if case % 2 else None
        rt, rpos, rq, rfl, rc = _phase1_rows(t, pos, q, flags, nominal, p)
        cols = [pos[:, k] for k in range(3)] + [q[:, k] for k in range(4)]
        ct, ccols, cfl, cc = _phase1_columns(t, cols, flags, nominal, p)
        np.testing.assert_array_equal(ct, rt, strict=True)
        np.testing.assert_array_equal(np.column_stack(ccols[:3]), rpos)
        np.testing.assert_array_equal(np.column_stack(ccols[3:]), rq)
        np.testing.assert_array_equal(cfl, rfl, strict=True)
        assert cc == rc and rc.dropped_timestamps > 0 and rc.dropped_missing > 0
        if case % 4 != 2:
            assert rc.renormalised > 0 and rc.sign_flipped > 0
    with pytest.raises(InputError, match="only 2 usable"):
        _phase1_columns(t[:2], [c[:2] for c in cols], flags[:2], None, p)


def test_norm_in_order_equals_numpy_norm():
    """The column form of the quaternion norm adds the squares in order, as
    ``np.linalg.norm(axis=-1)`` does (numpy): equal bit for bit on random rows."""
    from pipeline.preprocess.filters import _norm4

    rng = np.random.default_rng(3)
    q = rng.standard_normal((20000, 4)) * rng.uniform(1e-3, 1e3, (20000, 1))
    np.testing.assert_array_equal(_norm4(*q.T), np.linalg.norm(q, axis=-1))


def test_stacks_filtered_a_few_trials_at_a_time_equal_one_stack(monkeypatch):
    """Groups of equal-length trials filtered a few trials at a time (the stage) against the
    whole group as one stack (the earlier code): the same eye table bit for bit and the
    same counts, with interleaved trial lengths (groups that are not consecutive), spikes,
    both low-passes and the mean-orientation offset."""
    import pipeline.preprocess.stage as stage
    from pipeline.preprocess import preprocess_params, preprocess_trials

    rng = np.random.default_rng(8)
    trials = []
    for i in range(7):
        n = 600 if i % 2 else 480
        t = np.arange(n) / 120.0
        pos = rng.normal(0, 0.002, (n, 3)).cumsum(axis=0)
        pos[rng.choice(n, 3, replace=False)] += 0.05  # spikes
        q = rng.normal(0, 0.01, (n, 4)) + [1.0, 0.05, 0.0, 0.0]
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        flags = np.zeros(n, np.uint16)
        trials.append(
            {
                "trial": f"t{i}",
                "t_s": t,
                "position_m": pos,
                "quaternion": q,
                "flags": flags,
                "nominal_rate_hz": 120.0,
            }
        )
    p = preprocess_params(None, {"lowpass_hz": 10.0, "lowpass_orientation": True})
    for ref in ("sensor", "mean"):
        off = skull_offset({"reference": ref})
        monkeypatch.setattr(stage, "_STACK_ROWS", 10**9)
        whole, c_whole = preprocess_trials(trials, p, off)
        monkeypatch.setattr(stage, "_STACK_ROWS", 1000)  # one or two trials per stack
        parts, c_parts = preprocess_trials(trials, p, off)
        pd.testing.assert_frame_equal(parts, whole, check_exact=True)
        assert c_parts == c_whole and sum(c.spikes for c in c_whole) >= 7
        assert list(whole["trial"].unique()) == [f"t{i}" for i in range(7)]


def _quaternion_lowpass_rows(q, rate_hz, cutoff_hz, order=4):
    """The orientation low-pass on (..., N, 4) rows with quat_multiply and np.linalg.norm
    (the earlier implementation of quaternion_lowpass, kept as the reference)."""
    from pipeline.geometry.quaternion import quat_conjugate, quat_multiply

    qa = np.asarray(q, dtype=float)
    s0 = np.sign(np.einsum("...nk,...k->...n", qa, qa[..., 0, :]))
    s0[s0 == 0] = 1.0
    aligned = qa * s0[..., None]
    m = aligned.sum(axis=-2)
    m /= np.linalg.norm(m, axis=-1, keepdims=True)
    d = quat_multiply(quat_conjugate(m)[..., None, :], aligned)
    d *= np.where(d[..., :1] < 0, -1.0, 1.0)
    v = d[..., 1:]
    sv = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(sv, d[..., 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(sv > 1e-12, ang / np.where(sv > 0, sv, 1.0), 2.0)
    r = butterworth_lowpass(v * k[..., None], rate_hz, cutoff_hz, order)
    a = np.linalg.norm(r, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc = np.where(a > 1e-12, np.sin(a / 2) / np.where(a > 0, a, 1.0), 0.5)
    e = np.concatenate([np.cos(a / 2)[..., None], r * sinc[..., None]], axis=-1)
    return quat_multiply(m[..., None, :], e) * s0[..., None]


def test_quaternion_lowpass_by_components_equals_the_row_version():
    """quaternion_lowpass computed component by component equals the row version (quat_multiply,
    np.linalg.norm; the earlier code) bit for bit: stacks and one series, mixed signs, a
    constant series and one with a sample at the mean orientation."""
    rng = np.random.default_rng(21)
    q = rng.normal(0, 0.03, (3, 400, 4)) + [0.9, 0.1, -0.3, 0.2]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[rng.random((3, 400)) < 0.4] *= -1.0
    q[1] = q[1, 0]  # constant: every rotation vector 0
    for x in (q, q[2]):
        np.testing.assert_array_equal(
            quaternion_lowpass(x, 120.0, 10.0), _quaternion_lowpass_rows(x, 120.0, 10.0)
        )


def test_samples_read_column_by_column_equal_read_parquet(tmp_path, monkeypatch):
    """The stage's read of ingested samples (Arrow columns one at a time) against
    store.read_parquet (Table.to_pandas): the same frame, dtypes included, with nulls in a
    float column (NaN), a null in an integer column (pandas' conversion), two row groups and
    the trial / sensor dictionaries; and a column subset."""
    import pyarrow as pa
    import pyarrow.parquet

    import pipeline.store as store
    from pipeline.preprocess.stage import _read_samples

    n = 30
    tab = pa.table(
        {
            "trial": pa.array(["b"] * 10 + ["a"] * 20).dictionary_encode(),
            "sensor": pa.array(["head"] * n).dictionary_encode(),
            "t_s": pa.array(np.arange(n) / 10.0),
            "x_m": pa.array([None if i % 7 == 0 else i * 0.5 for i in range(n)], pa.float64()),
            "flags": pa.array(np.arange(n, dtype=np.uint16)),
            "n": pa.array([None] + list(range(n - 1)), pa.int64()),
        }
    )
    path = tmp_path / "samples.parquet"
    monkeypatch.setattr(store, "ROW_GROUP_ROWS", 16)  # two row groups: two chunks a column
    write_parquet(tab, path, {"stage": "test"})
    assert pa.parquet.ParquetFile(path).metadata.num_row_groups == 2
    for cols in (None, ["trial", "sensor", "t_s", "x_m", "flags"]):
        ref = read_parquet(path, columns=cols)
        ref.attrs.clear()
        got = _read_samples(path, cols)
        pd.testing.assert_frame_equal(got, ref, check_exact=True)
        assert got.attrs == {}
    assert np.isnan(got["x_m"].to_numpy()[[0, 7, 14]]).all() and got["x_m"][1] == 0.5
    assert str(got["flags"].dtype) == "uint16" and list(got["trial"].cat.categories) == ["b", "a"]
