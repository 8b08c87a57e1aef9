"""The SPAAM session simulation's shared and batched steps (pipeline/simulate/spaam.py): the
head orientations of a session in one batch, and the press sway simulated once for sessions
that differ only in the eye and display terms.

References: the per-alignment :func:`pipeline.simulate.aiming.hmd_orientation` (bit for bit)
and the alignment condition by hand (the rotated ray points from the eye at the marker); the
sessions and the generator's later draws without the memo (bit for bit), and the press sway
from a direct :func:`_press_sway` call with the same seed.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.geometry.quaternion import quat_rotate
from pipeline.simulate.aiming import hmd_orientation
from pipeline.simulate.spaam import (
    MODEL_TERMS,
    _hmd_orientations,
    _press_sway,
    simulate_session,
    with_terms,
)

EYE = np.array([0.302, -0.196, -0.073])

CFG = {
    "spaam": {
        "alignment_model": "pointing",
        "press_latency_s": 0.213,
        "jitter_deg": 0.008,
        "marker_m": [0.0, 3.0, 1.2],
    },
    "sway": {
        "slow_sd_m": [0.00266, 0.01029, 0.00634],
        "fast_sd_m": [0.00159, 0.00231, 0.00077],
        "breathing_m": 0.00021,
    },
    "tracker": {"kind": "optical", "rate_hz": 120.0},
    "eye": {
        "model": "hmd",
        "mean_m": [0.30, -0.20, -0.07],
        "rotation_centre_m": 0.0135,
        "gaze_pitch_deg": -15.0,
    },
    "display": {
        "cant_deg": 4.0,
        "virtual_image_m": 1.0,
        "panel_tilt_deg": 5.4,
        "viewpoint_offset_m": [0.0, 0.0, 0.045],
    },
}


def _u64(a):
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


coord = st.floats(-2.0, 2.0, allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**32 - 1),
    marker=st.tuples(coord, coord, coord),
    zero_x=st.booleans(),
)
def test_batched_head_orientations_are_the_per_alignment_ones(n, seed, marker, zero_x):
    rng = np.random.default_rng(seed)
    m = np.asarray(marker) + np.array([0.0, 3.0, 0.0])
    X_h = np.column_stack(
        [rng.normal(0.0, 0.4, n), rng.uniform(0.8, 3.0, n), rng.normal(0.0, 0.4, n)]
    )
    if zero_x:  # crosshairs on the display's vertical centre line, signed zeros among them
        X_h[:, 0] = 0.0
        X_h[: n // 2, 2] = -0.0
    eye = m - np.outer(rng.uniform(0.8, 3.0, n), [0.0, 1.0, 0.0]) + rng.normal(0, 0.05, (n, 3))
    q = _hmd_orientations(eye, m, X_h)
    ref = np.stack([hmd_orientation(eye[i : i + 1], m, np.zeros(3), X_h[i])[0] for i in range(n)])
    np.testing.assert_array_equal(_u64(q), _u64(ref))
    # by hand: the head-frame ray, rotated into the world, points from the eye at the marker
    ray = quat_rotate(q, X_h / np.linalg.norm(X_h, axis=1, keepdims=True))
    u = m - eye
    np.testing.assert_allclose(ray, u / np.linalg.norm(u, axis=1, keepdims=True), atol=1e-12)


def _session(seed, on, memo):
    rng = np.random.default_rng(seed)
    ses = simulate_session(rng, with_terms(CFG, on), "Magic", EYE, memo)
    return ses, rng.standard_normal(4)  # the draws after the session


def test_press_sway_memo_gives_the_same_sessions_and_later_draws():
    memo: dict = {}
    configs = [(), ("finite virtual image",), tuple(MODEL_TERMS)]
    for seed in (11, 12):
        for on in configs:
            a, after_a = _session(seed, on, None)
            b, after_b = _session(seed, on, memo)
            np.testing.assert_array_equal(_u64(a["rows"]), _u64(b["rows"]))
            np.testing.assert_array_equal(
                _u64(a["press_displacement_m"]), _u64(b["press_displacement_m"])
            )
            assert a["device"] == b["device"]
            np.testing.assert_array_equal(_u64(after_a), _u64(after_b))
    # one press sway per session, shared by its three configurations
    assert len(memo) == 2
    # the shared displacement is the one _press_sway draws after the session's first draws
    # (depth jitter 25, standing offsets 75, rotation errors 75, alignment times 25)
    rng = np.random.default_rng(12)
    rng.standard_normal(25), rng.standard_normal((25, 3)), rng.standard_normal((25, 3))
    t = np.cumsum(8.0 * (0.75 + 0.5 * rng.random(25)))
    t -= t[0]
    d = _press_sway(rng, CFG, t, 0.213)
    b, _ = _session(12, configs[1], memo)
    np.testing.assert_array_equal(_u64(b["press_displacement_m"]), _u64(d))
    # a different latency is not taken from the memo
    cfg = with_terms(CFG, ())
    cfg["spaam"] = {**cfg["spaam"], "press_latency_s": 0.3}
    simulate_session(np.random.default_rng(12), cfg, "Magic", EYE, memo)
    assert len(memo) == 3
