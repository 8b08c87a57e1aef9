"""Head aiming: compensatory head rotation that holds a line of sight while the body sways.

Two alignment tasks of the thesis:

* **HUD boresight** (Papers I-II, thesis 6.1-6.2): the eye is translated onto the line
  through a near marker and a far crosshair, so alignment is mainly head *translation*; the
  head keeps looking at the far crosshair and pitches with the inverted-pendulum sway of the
  body, only partly compensated by the neck, pivoting about the eye (Paper II found pitch
  correlated with anterior-posterior translation).
* **HMD head-slaved pixel** (Papers III-IV, thesis 6.3-6.4): a pixel fixed in the display is
  held on a background marker, so the head *rotates* to compensate every translation of the
  eye: ``R (p - e) / |p - e| = (M - E) / |M - E|`` with ``e`` the eye and ``p`` the pixel in
  the HMD frame, ``E`` the eye and ``M`` the marker in the world. What remains after this
  compensation is the aiming jitter (about 0.01 deg, thesis 6.3.2).

Orientations are unit quaternions, scalar first, head (sensor) to world, RAS: the head's
forward axis is +y, up +z.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.quaternion import matrix_to_quat, quat_multiply, rotation_to_quat
from ._quatcols import norm3
from .sway import lowpass_noise

__all__ = [
    "look_rotation",
    "hud_orientation",
    "hmd_orientation",
    "jitter_quaternions",
    "head_rotation_quaternions",
    "direction_from_angles",
    "angles_from_direction",
    "torso_heading_deg",
]

FORWARD = np.array([0.0, 1.0, 0.0])
UP = np.array([0.0, 0.0, 1.0])


def direction_from_angles(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit vector at azimuth (positive to the right, from +y) and elevation (up), RAS."""
    az = np.radians(np.asarray(azimuth_deg, float))
    el = np.radians(np.asarray(elevation_deg, float))
    return np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], axis=-1)


def angles_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`direction_from_angles`: (azimuth_deg, elevation_deg)."""
    d = np.asarray(d, float)
    az = np.degrees(np.arctan2(d[..., 0], d[..., 1]))
    el = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    return az, el


def look_rotation(forward: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """Rotation matrices (…, 3, 3) taking +y to ``forward`` with +z as close to ``up`` as can be.

    Columns are the world directions of the head's x (right), y (forward), z (up) axes:
    ``x = f × u / |f × u|``, ``y = f``, ``z = x × y`` (a right-handed orthonormal frame).
    """
    f = np.asarray(forward, float)
    u = np.broadcast_to(np.asarray(up, float), f.shape)
    # a component at a time: the products, differences and in-order row norms of
    # np.linalg.norm and np.cross on (..., 3) rows (a1 b2 - a2 b1, ...), without their
    # reductions and stacks
    n = norm3(f[..., 0], f[..., 1], f[..., 2])
    f0, f1, f2 = f[..., 0] / n, f[..., 1] / n, f[..., 2] / n
    x0 = f1 * u[..., 2] - f2 * u[..., 1]
    x1 = f2 * u[..., 0] - f0 * u[..., 2]
    x2 = f0 * u[..., 1] - f1 * u[..., 0]
    n = norm3(x0, x1, x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    out = np.empty(f.shape + (3,))
    for i, (a, b) in enumerate(((x0, f0), (x1, f1), (x2, f2))):
        out[..., i, 0] = a
        out[..., i, 1] = b
    out[..., 0, 2] = x1 * f2 - x2 * f1
    out[..., 1, 2] = x2 * f0 - x0 * f2
    out[..., 2, 2] = x0 * f1 - x1 * f0
    return out


def jitter_quaternions(
    rng: np.random.Generator, n: int, fs_hz: float, sd_deg: float, corner_hz: float = 2.0
) -> np.ndarray:
    """Small random head rotations: low-pass noise rotation vectors with per-axis SD ``sd_deg``.

    The aiming jitter of thesis 6.3.2: with sway compensated the Angular Distance from Center
    Direction is about 0.01 deg; for an isotropic 2-D normal ``E|θ| = σ sqrt(π/2)``, so
    ``sd_deg = 0.008`` gives 0.01 deg.
    """
    run = int(fs_hz * 5)
    w = rng.standard_normal((1, n + run, 3))
    rv = lowpass_noise(w, fs_hz, corner_hz)[0, run:] * np.radians(sd_deg)
    return rotation_to_quat(Rotation.from_rotvec(rv))


def head_rotation_quaternions(
    rng: np.random.Generator,
    n: int,
    fs_hz: float,
    pitch_sd_deg: float,
    yaw_sd_deg: float,
    corner_hz: float,
) -> np.ndarray:
    """The head's own pitch and yaw about the eye (thesis 6.2.1, Paper II).

    While the body sways the subject keeps the eye on the target and rotates the head, the
    rotation pivoting about the eye: pitch about the head's x (right) axis, yaw about its z
    (up) axis. Each angle is unit-variance low-pass noise (:func:`lowpass_noise`, 2nd-order
    Butterworth at ``corner_hz``, a 5 s run-in discarded) times its stationary SD; the two are
    drawn from ``rng`` in that order, pitch then yaw, as one (n, 2) array. Returns (n, 4)
    quaternions of the rotation vectors ``(pitch, 0, yaw)`` in the head frame, applied on the
    right of the head orientation (:func:`hud_orientation`) so they turn the head about its
    own axes; the eye stays where it is and the sensor, offset from it by the skull model
    ``e``, moves by ``(R_t - R_0) e`` (:func:`pipeline.simulate.eye.sensor_from_eye`).
    """
    run = int(fs_hz * 5)
    w = rng.standard_normal((1, n + run, 2))
    z = lowpass_noise(w, fs_hz, corner_hz)[0, run:]
    rv = np.zeros((n, 3))
    rv[:, 0] = z[:, 0] * np.radians(pitch_sd_deg)
    rv[:, 2] = z[:, 1] * np.radians(yaw_sd_deg)
    return rotation_to_quat(Rotation.from_rotvec(rv))


def hud_orientation(
    eye_m: np.ndarray,
    target_m: np.ndarray,
    pendulum_m: float,
    compensation: float,
    jitter_q: np.ndarray | None = None,
    ap_axis: np.ndarray | None = None,
    head_q: np.ndarray | None = None,
) -> np.ndarray:
    """Head orientation while boresighting a far HUD crosshair (Papers I-II).

    The head looks at ``target_m`` from the eye, then pitches by the uncompensated part of
    the body's inverted-pendulum tilt ``(1 - compensation) * d_AP / pendulum_m`` (forward
    sway pitches the head down), then turns by its own pitch and yaw about the eye
    (``head_q``, :func:`head_rotation_quaternions`), then the aiming jitter is applied.

    Parameters
    ----------
    eye_m : (N, 3) eye positions (world); their AP deviation from the mean drives the tilt.
    target_m : (3,) far crosshair.
    head_q : (N, 4) the head's own rotation in its frame, or None.
    """
    eye = np.asarray(eye_m, float)
    fwd = np.asarray(target_m, float)[None, :] - eye
    base = look_rotation(fwd)
    ap = FORWARD if ap_axis is None else np.asarray(ap_axis, float)
    d_ap = (eye - eye.mean(axis=0)) @ ap
    tilt = -(1.0 - compensation) * d_ap / pendulum_m  # rad, positive = pitch up
    # pitch about the head's own x axis
    qb = matrix_to_quat(base, orthonormal=True)  # look_rotation: orthonormal columns
    qt = rotation_to_quat(Rotation.from_rotvec(np.outer(tilt, [1.0, 0.0, 0.0])))
    q = quat_multiply(qb, qt)
    if head_q is not None:
        q = quat_multiply(q, head_q)
    if jitter_q is not None:
        q = quat_multiply(jitter_q, q)
    return q


def hmd_orientation(
    eye_m: np.ndarray,
    marker_m: np.ndarray,
    eye_in_hmd_m: np.ndarray,
    pixel_in_hmd_m: np.ndarray,
    jitter_q: np.ndarray | None = None,
) -> np.ndarray:
    """HMD orientation holding a head-slaved pixel on a background marker (Papers III-IV).

    Solves ``R d_h = u`` with ``d_h = (p - e) / |p - e|`` the eye-to-pixel ray in the HMD frame
    and ``u`` the eye-to-marker direction in the world, keeping the HMD's up axis as upright as
    the ray allows: ``R = L(u) L(d_h)^T`` with :func:`look_rotation`. Jitter is applied last.
    """
    eye = np.asarray(eye_m, float)
    u = np.asarray(marker_m, float)[None, :] - eye
    d_h = np.asarray(pixel_in_hmd_m, float) - np.asarray(eye_in_hmd_m, float)
    lu = look_rotation(u)
    lh = look_rotation(d_h[None, :])[0]
    # lu @ lh.T as one (3N, 3) @ (3, 3) product (the same dot products as the stacked
    # matmul, in one BLAS call); a product of two rotations, orthonormal to rounding
    m = (lu.reshape(-1, 3) @ lh.T).reshape(lu.shape)
    q = matrix_to_quat(m, orthonormal=True)
    if jitter_q is not None:
        q = quat_multiply(jitter_q, q)
    return q


def torso_heading_deg(azimuth_deg: float, torso_angle_deg: float) -> float:
    """Direction the torso (and its anterior-posterior sway axis) faces, degrees.

    For the extreme azimuths subjects counter-rotated the torso over a point on the floor
    (thesis 6.3.2): the torso faces ``azimuth - sign(azimuth) * torso_angle``, so the AP sway
    axis makes the angle ``torso_angle`` with the line of sight and AP sway moves the eye
    across it by ``sin(torso_angle)``.
    """
    return float(azimuth_deg - np.sign(azimuth_deg) * torso_angle_deg)
