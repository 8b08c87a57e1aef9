"""Unit quaternions, scalar first ``(w, x, y, z)``, rotating sensor to world.

A quaternion ``q`` maps a vector ``v`` given in the sensor (body) frame into the world frame:
``v_world = q ⊗ (0, v) ⊗ q*``. Arrays are ``(..., 4)``. SciPy's
:class:`scipy.spatial.transform.Rotation` is scalar last; the converters here are the only
place the order is swapped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:  # scipy is imported where it is used: readers that never convert skip it
    from scipy.spatial.transform import Rotation


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Return ``q / |q|`` along the last axis (NaN rows stay NaN)."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return q / n


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Return the sign-canonical form: ``w >= 0`` (``q`` and ``-q`` are one rotation).

    Ties at ``w == 0`` are broken by the first non-zero of ``x, y, z`` being positive.
    """
    q = np.array(q, dtype=float, copy=True)
    key = q[..., 0].copy()
    for i in (1, 2, 3):
        zero = key == 0
        key[zero] = q[..., i][zero]
    q[key < 0] *= -1.0
    return q


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs so that consecutive quaternions of an ``(N, 4)`` series lie in one hemisphere.

    Each sample is negated where its dot product with the previous (already flipped) sample is
    negative, so the series has no sign jumps; rotations are unchanged. NaN rows are skipped.
    """
    q = np.array(q, dtype=float, copy=True)
    if q.ndim != 2 or len(q) < 2:
        return q
    ok = ~np.isnan(q).any(axis=1)
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return q
    v = q[idx]
    d = np.einsum("ij,ij->i", v[1:], v[:-1])
    # sign of sample k relative to sample 0 is the product of the pairwise signs up to k
    s = np.concatenate([[1.0], np.cumprod(np.where(d < 0, -1.0, 1.0))])
    q[idx] = v * s[:, None]
    return q


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Return ``q* = (w, -x, -y, -z)`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def hamilton_components(a, b) -> tuple:
    """Hamilton product ``a ⊗ b`` of quaternions given as their four components ``(w, x, y,
    z)`` (arrays or floats that broadcast): the four components of the result, each summed
    in the order written here (what :func:`quat_multiply` stacks)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.stack(
        hamilton_components(
            (a[..., 0], a[..., 1], a[..., 2], a[..., 3]),
            (b[..., 0], b[..., 1], b[..., 2], b[..., 3]),
        ),
        axis=-1,
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (normalised first)."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (``(..., 3)``, sensor frame) by ``q`` into the world frame.

    Uses ``v' = v + 2 w (u × v) + 2 u × (u × v)`` with ``u = (x, y, z)``; ``q`` is normalised.
    Sign-invariant: ``q`` and ``-q`` give the same result.
    """
    q = quat_normalize(q)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` along the last axis (broadcast): the products and differences ``np.cross``
    computes (``a1 b2 - a2 b1``, ...), without its axis handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def matrix_to_quat(m: np.ndarray, orthonormal: bool = False) -> np.ndarray:
    """Unit quaternions (scalar first, ``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    ``orthonormal=True`` skips SciPy's determinant and orthogonality checks (its
    ``assume_valid``), for matrices that are rotations by construction (built from
    orthonormal frames, to rounding): the quaternions are the same as with the checks, which
    leave such matrices unchanged; anything else would give a wrong result.
    """
    m = np.asarray(m, dtype=float)
    shape = m.shape[:-2]
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(m.reshape(-1, 3, 3), assume_valid=orthonormal)
    return quat_canonical(rotation_to_quat(r)).reshape(shape + (4,))


def quat_to_rotation(q: np.ndarray) -> Rotation:
    """SciPy ``Rotation`` of scalar-first quaternions ``(N, 4)`` or ``(4,)``."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def rotation_to_quat(r: Rotation) -> np.ndarray:
    """Scalar-first quaternions of a SciPy ``Rotation``."""
    q = r.as_quat()
    return q[..., [3, 0, 1, 2]]


def quat_from_euler(seq: str, angles, degrees: bool = True) -> np.ndarray:
    """Quaternions from Euler angles, SciPy's convention for ``seq``.

    ``seq`` upper case (``"ZYX"``) is intrinsic, lower case (``"zyx"``) extrinsic; ``angles``
    is ``(N, len(seq))`` in the order of ``seq`` (or one row). A row with a missing
    (non-finite) angle gives a NaN quaternion, so a reader passes whole columns with gaps.

    The numbers of ``scipy.spatial.transform.Rotation.from_euler(seq, angles, degrees)``
    (tests/test_geometry.py compares them bit for bit), computed a column at a time: the
    elementary rotation about axis ``k`` by ``θ`` is the quaternion with ``cos(θ/2)`` as its
    scalar and ``sin(θ/2)`` as its ``k`` component, and the elementary quaternions are
    composed left to right, ``q1 ⊗ q2 ⊗ q3``, for an intrinsic sequence and right to left,
    ``q3 ⊗ q2 ⊗ q1``, for an extrinsic one (Shuster and Markley 2006; SciPy's
    documentation of ``from_euler``), each product summed in SciPy's order
    (:func:`_euler_product`). SciPy builds a small array object per row and product, which
    takes about 4 µs a row; this takes well under a tenth of that.
    """
    a = np.asarray(angles, float)
    n_axes = len(seq)
    single = a.ndim < 2  # one rotation (SciPy's shapes: a scalar or one row of angles)
    rows = a.reshape(1, -1) if single else a
    if not 1 <= n_axes <= 3 or rows.shape[-1] != n_axes or rows.ndim != 2:
        raise InputError(
            f"expected angles of shape (N, {n_axes}) for the sequence {seq!r}, got {a.shape}",
            key="angles",
        )
    if not (seq.isupper() or seq.islower()) or any(c not in "xyz" for c in seq.lower()):
        raise InputError(
            f"expected an axis sequence of x, y, z, all upper case (intrinsic) or all lower "
            f"case (extrinsic), got {seq!r}",
            key="seq",
        )
    if any(seq[i] == seq[i + 1] for i in range(n_axes - 1)):
        raise InputError(f"expected consecutive axes to differ, got {seq!r}", key="seq")
    ok = np.isfinite(rows).all(axis=-1)
    with np.errstate(invalid="ignore"):
        r = np.deg2rad(rows) if degrees else rows
        q = None
        for k, axis in enumerate(seq.lower()):
            half = r[:, k] / 2
            zero = np.zeros(len(half))
            e = [zero, zero, zero, np.cos(half)]  # (x, y, z, w), as SciPy stores them
            e["xyz".index(axis)] = np.sin(half)
            if q is None:
                q = e
            else:
                q = _euler_product(q, e) if seq.isupper() else _euler_product(e, q)
    assert q is not None
    out = np.stack([q[3], q[0], q[1], q[2]], axis=-1)
    out[~ok] = np.nan
    return out[0] if single else out


def _euler_product(p: list, q: list) -> list:
    """``p ⊗ q`` of scalar-last quaternions given as component arrays ``(x, y, z, w)``, each
    component summed as SciPy's rotation code sums it: ``w_p q_v + w_q p_v + p_v × q_v``
    and ``w_p w_q - x_p x_q - y_p y_q - z_p z_q``, left to right."""
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    cx = py * qz - pz * qy
    cy = pz * qx - px * qz
    cz = px * qy - py * qx
    return [
        pw * qx + qw * px + cx,
        pw * qy + qw * py + cy,
        pw * qz + qw * pz + cz,
        pw * qw - px * qx - py * qy - pz * qz,
    ]


def quat_from_euler_xyz(
    angles_xyz, order: str, intrinsic: bool = True, degrees: bool = True
) -> np.ndarray:
    """Quaternions from angles stored as columns about X, Y and Z (``(N, 3)``, as Motive and
    Vicon export them), composed in ``order`` (e.g. ``"YZX"``: Y first), about the rotating
    axes (``intrinsic``) or the fixed ones. Rows with a missing angle give NaN."""
    order = order.upper()
    idx = ["XYZ".index(c) for c in order]
    seq = order if intrinsic else order.lower()
    return quat_from_euler(seq, np.asarray(angles_xyz, float)[:, idx], degrees=degrees)


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle in radians between orientations ``a`` and ``b`` (sign-invariant).

    ``θ = 2 arccos(|a · b|)`` for unit quaternions, computed as ``2 atan2(|a×b part|, |a·b|)``
    for accuracy at small angles.
    """
    a = quat_normalize(a)
    b = quat_normalize(b)
    d = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
