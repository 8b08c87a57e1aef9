"""Quaternions and frames, checked against scipy.spatial.transform.Rotation and by hand."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from pipeline.errors import InputError
from pipeline.geometry import (
    axes_matrix,
    matrix_to_quat,
    quat_angle_between,
    quat_canonical,
    quat_continuous,
    quat_from_euler,
    quat_from_euler_xyz,
    quat_multiply,
    quat_rotate,
    quat_to_matrix,
    quat_to_rotation,
    remap_positions,
    remap_quaternions,
    rotation_to_quat,
)

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = arrays(float, (8, 4), elements=finite).filter(
    lambda q: (np.linalg.norm(q, axis=1) > 1e-3).all()
)


@settings(max_examples=100, deadline=None)
@given(quats, arrays(float, (8, 3), elements=st.floats(-10, 10)))
def test_rotate_matches_scipy(q, v):
    # reference: scipy's Rotation (scalar-last), normalising the same quaternions
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    np.testing.assert_allclose(quat_rotate(q, v), r.apply(v), atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(q), r.as_matrix(), atol=1e-12)
    # sign invariance
    np.testing.assert_allclose(quat_rotate(-q, v), r.apply(v), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_multiply_is_composition(a, b):
    # (a ⊗ b) rotates as a after b: compare with scipy's composition ra * rb
    ra, rb = quat_to_rotation(a), quat_to_rotation(b)
    ab = quat_multiply(
        a / np.linalg.norm(a, axis=1, keepdims=True), b / np.linalg.norm(b, axis=1, keepdims=True)
    )
    np.testing.assert_allclose(quat_to_matrix(ab), (ra * rb).as_matrix(), atol=1e-9)


def test_matrix_roundtrip_and_canonical_sign():
    rng = np.random.default_rng(1)
    r = Rotation.random(50, random_state=rng)
    q = matrix_to_quat(r.as_matrix())
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(quat_to_matrix(q), r.as_matrix(), atol=1e-12)
    qc = quat_canonical(-q)
    np.testing.assert_allclose(qc, q, atol=1e-15)


def test_continuous_removes_sign_flips():
    # a slow rotation about z with random sign flips: after continuity, neighbours have
    # positive dot products and the rotations are unchanged
    rng = np.random.default_rng(2)
    ang = np.linspace(0, 3 * np.pi, 200)
    q = quat_from_euler("z", ang[:, None], degrees=False)
    flips = rng.choice([-1.0, 1.0], size=200)
    qf = q * flips[:, None]
    qc = quat_continuous(qf)
    assert (np.einsum("ij,ij->i", qc[1:], qc[:-1]) > 0).all()
    np.testing.assert_allclose(quat_to_matrix(qc), quat_to_matrix(q), atol=1e-12)


def test_angle_between_hand_values():
    # 90° about x against identity: hand value π/2; sign-invariant
    q90 = quat_from_euler("x", [[90.0]])
    ident = np.array([[1.0, 0, 0, 0]])
    assert quat_angle_between(ident, q90)[0] == pytest.approx(np.pi / 2, abs=1e-12)
    assert quat_angle_between(ident, -q90)[0] == pytest.approx(np.pi / 2, abs=1e-12)


def test_axes_matrix_by_hand():
    # Polhemus-style source: x anterior, y right, z inferior -> RAS
    m = axes_matrix("ARI")
    np.testing.assert_array_equal(m, [[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    assert np.linalg.det(m) == pytest.approx(1.0)  # ARI is right-handed
    assert np.linalg.det(axes_matrix("RSA")) == pytest.approx(-1.0)  # Unity: left-handed
    np.testing.assert_array_equal(
        remap_positions(np.array([[1.0, 2.0, 3.0]]), "ARI"), [[2.0, 1.0, -3.0]]
    )
    planar = remap_positions(np.array([[0.1, 0.2]]), "RA")
    np.testing.assert_array_equal(planar[:, :2], [[0.1, 0.2]])
    assert np.isnan(planar[0, 2])


@pytest.mark.parametrize("bad", ["RRA", "XYZ", "R", "RASP", 3])
def test_axes_matrix_refuses(bad):
    with pytest.raises(InputError):
        axes_matrix(bad)


@settings(max_examples=60, deadline=None)
@given(
    quats,
    arrays(float, (8, 3), elements=st.floats(-5, 5)),
    st.sampled_from(["ARI", "RSP", "RSA", "LPS", "SRA", "PIR"]),
)
def test_remap_keeps_geometry(q, v, axes):
    # Rotating a body vector in the source frame and mapping the result into RAS must equal
    # rotating the mapped body vector by the mapped quaternion: M (R v) = R' (M v).
    m = axes_matrix(axes)
    qw = remap_quaternions(q, axes)
    lhs = (m @ quat_rotate(q, v).T).T
    rhs = quat_rotate(qw, (m @ v.T).T)
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)
    assert np.allclose(np.linalg.det(quat_to_matrix(qw)), 1.0)


def test_rotation_converters_roundtrip():
    r = Rotation.from_euler("ZYX", [[30, 20, 10]], degrees=True)
    q = rotation_to_quat(r)
    np.testing.assert_allclose(quat_to_rotation(q).as_matrix(), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_from_euler("ZYX", [[30, 20, 10]]), q, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    arrays(float, (6, 3), elements=st.floats(-180, 180)),
    st.sets(st.integers(0, 5)),
    st.sampled_from(["XYZ", "YZX", "ZXY", "XZY"]),
    st.booleans(),
)
def test_euler_angles_with_gaps_as_the_readers_pass_them(ang, gaps, order, intrinsic):
    """Rows with a missing angle give NaN; the others equal SciPy's from_euler of the same
    angles taken in ``order`` from the X, Y, Z columns (by hand: column "XYZ".index(c))."""
    a = ang.copy()
    for i in gaps:
        a[i, i % 3] = np.nan
    q = quat_from_euler_xyz(a, order, intrinsic=intrinsic)
    ok = np.isfinite(a).all(axis=1)
    assert np.isnan(q[~ok]).all()
    if ok.any():
        cols = [{"X": 0, "Y": 1, "Z": 2}[c] for c in order]
        seq = order if intrinsic else order.lower()
        ref = Rotation.from_euler(seq, a[ok][:, cols], degrees=True).as_quat()[:, [3, 0, 1, 2]]
        np.testing.assert_allclose(q[ok], ref, atol=1e-12)
        np.testing.assert_allclose(quat_from_euler(seq, a[:, cols])[ok], ref, atol=1e-12)


_SEQUENCES = [
    s
    for n in (1, 2, 3)
    for t in __import__("itertools").product("xyz", repeat=n)
    if all(t[i] != t[i + 1] for i in range(n - 1))
    for s in ("".join(t), "".join(t).upper())
]


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(_SEQUENCES),
    st.booleans(),
    st.integers(1, 12),
    st.data(),
)
def test_euler_quaternions_are_scipys_to_the_bit(seq, degrees, n, data):
    """Every intrinsic and extrinsic sequence of 1-3 axes, in degrees and radians, with
    zeros, negative zeros, half turns and large angles: the bytes of SciPy's
    Rotation.from_euler(...).as_quat() (scalar first)."""
    big = 720.0 if degrees else 4 * np.pi
    special = [0.0, -0.0, 180.0 if degrees else np.pi, 90.0 if degrees else np.pi / 2]
    angle = st.one_of(st.floats(-big, big, allow_nan=False), st.sampled_from(special))
    a = data.draw(arrays(float, (n, len(seq)), elements=angle))
    want = Rotation.from_euler(seq, a, degrees=degrees).as_quat()[:, [3, 0, 1, 2]]
    got = quat_from_euler(seq, a, degrees=degrees)
    assert got.shape == want.shape and got.tobytes() == want.tobytes()


def test_euler_quaternion_shapes_follow_scipy():
    # scipy: a row of angles or a scalar (one axis) is one rotation, rows are several
    for seq, a in (("z", [30.0]), ("ZX", [10.0, 20.0]), ("x", 45.0), ("yx", [[1.0, 2.0]])):
        want = Rotation.from_euler(seq, a, degrees=True).as_quat()
        got = quat_from_euler(seq, a)
        assert got.shape == want.shape
        np.testing.assert_array_equal(got, want[..., [3, 0, 1, 2]])


@pytest.mark.parametrize(
    "seq, angles, key",
    [("zz", [[1.0, 2.0]], "seq"), ("xYz", [[1.0, 2.0, 3.0]], "seq"), ("ab", [[1.0, 2.0]], "seq"),
     ("ZYX", [[1.0, 2.0]], "angles"), ("xyzx", [[1.0, 2.0, 3.0, 4.0]], "angles")],
)  # fmt: skip
def test_euler_quaternions_refuse_bad_sequences_and_shapes(seq, angles, key):
    with pytest.raises(InputError) as e:
        quat_from_euler(seq, angles)
    assert e.value.key == key
