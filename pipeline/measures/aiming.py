"""Head-aiming measures: forward vectors, Angular Distance from Center Direction, sway compensation.

Pure numpy functions on arrays, no I/O. Everything is in the study's world frame **RAS**
(x right, y anterior, z up; metres) and every orientation is a unit quaternion, scalar first,
rotating sensor to world. Nothing here depends on the quaternion sign: orientations are only
used to rotate the sensor's forward axis (``q`` and ``-q`` rotate it identically).

Angle conventions (stated once, used everywhere)
-------------------------------------------------
- **Azimuth / yaw** is a rotation about the world's up axis ``z``: positive turns the line of
  sight from anterior (+y) towards the subject's **right** (+x), clockwise seen from above
  (the convention of the markers' azimuth in the studies and of pipeline/simulate/aiming.py).
  For a direction ``d``: ``azimuth = atan2(d_x, d_y)``.
- **Elevation / pitch** is a rotation about the horizontal axis pointing to the subject's
  right (``d × z``): positive raises the line of sight. ``elevation =
  atan2(d_z, hypot(d_x, d_y))``.
- Together they are Fick angles (a horizontal axis carried by a vertical one, the gimbal of
  the head in thesis section 3.3.2): the direction with azimuth ``a`` and elevation ``e`` is
  ``Rz(-a) Rx(e) ŷ = (sin a cos e, cos a cos e, sin e)``, i.e.
  ``quat_from_euler("ZX", [[-a, e]])`` applied to the forward axis ``y``.
- The **tangent frame** around a mean direction ``m`` (not vertical) has the axes
  ``e_right = normalize(m × ẑ)`` (horizontal, the pitch axis), ``m`` and
  ``e_up = e_right × m`` (the yaw axis: the world vertical tilted by the elevation of ``m``),
  a right-handed frame that is the world frame carried to ``m``. A sample's yaw and pitch
  components are its Fick angles in that frame:
  ``yaw = atan2(d·e_right, d·m)``, ``pitch = atan2(d·e_up, hypot(d·m, d·e_right))``.

References
----------
Axholt, M. (2011). Pinhole camera calibration in the presence of human noise. Linköping Studies
in Science and Technology, Dissertation No. 1402; sections 3.3.2, 6.3 (Paper III) and 6.4
(Paper IV).
Mardia, K. V. and Jupp, P. E. (2000). Directional Statistics. Wiley; sections 9.3 (mean
direction, mean resultant length) and 10.3.1 (von Mises-Fisher maximum likelihood).
Banerjee, A., Dhillon, I. S., Ghosh, J. and Sra, S. (2005). Clustering on the unit hypersphere
using von Mises-Fisher distributions. Journal of Machine Learning Research 6, 1345-1382.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = [
    "forward_axis",
    "forward_vectors",
    "as_directions",
    "mean_direction",
    "mean_resultant_length",
    "angles_from_center_direction",
    "angular_distance_from_center_direction",
    "vmf_concentration",
    "vmf_mean_angle_deg",
    "direction_angles",
    "direction_from_angles",
    "tangent_frame",
    "tangent_angles",
    "burn_pattern",
    "sway_compensation",
    "time_bins",
    "segment_measures",
]

_AXIS = {"x": 0, "y": 1, "z": 2}


def forward_axis(forward="y") -> np.ndarray:
    """The sensor-frame forward axis as a unit 3-vector.

    Parameters
    ----------
    forward : str or array_like
        An axis letter of the sensor frame with an optional sign (``"y"``, ``"+x"``,
        ``"-z"``), or a 3-vector (normalised here). The default ``"y"`` is the RAS anterior
        axis: a sensor aligned with the world at rest looks along +y.
    """
    if isinstance(forward, str):
        s = forward.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        s = s.lstrip("+-")
        if s not in _AXIS:
            raise InputError(
                f"forward axis {forward!r}: expected x, y or z with an optional "
                f"sign (e.g. '-z'), or a 3-vector",
                key="forward",
            )
        v = np.zeros(3)
        v[_AXIS[s]] = sign
        return v
    v = np.asarray(forward, dtype=float).reshape(-1)
    n = np.linalg.norm(v) if v.shape == (3,) else 0.0
    if v.shape != (3,) or not np.isfinite(n) or n == 0:
        raise InputError(
            f"forward axis: expected a non-zero 3-vector, got {forward!r}", key="forward"
        )
    return v / n


def forward_vectors(orientations, forward="y") -> np.ndarray:
    """Head forward vectors in the world frame, ``f_i = q_i ⊗ (0, f) ⊗ q_i*``.

    Parameters
    ----------
    orientations : array_like, (..., 4)
        Unit quaternions ``(w, x, y, z)``, sensor to world (normalised here; sign irrelevant).
    forward : str or array_like
        Forward axis in the sensor frame, see :func:`forward_axis`.

    Returns
    -------
    ndarray, (..., 3)
        Unit vectors; NaN rows stay NaN.
    """
    q = np.asarray(orientations, dtype=float)
    if q.shape[-1] != 4:
        raise InputError(
            f"orientations: expected quaternions (..., 4), got shape {q.shape}", key="orientations"
        )
    f = forward_axis(forward)
    # R(q) f = Σ_j f_j R[:, j], with the columns of the rotation matrix of
    # pipeline.geometry.quat_to_matrix written for s = 2/|q|² (so q need not be unit), and only
    # the columns f needs: several times cheaper than a general rotation for one fixed axis
    w, x, y, z = (q[..., i] for i in range(4))
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2.0 / (w * w + x * x + y * y + z * z)
    cols = (
        lambda: (1 - s * (y * y + z * z), s * (x * y + w * z), s * (x * z - w * y)),
        lambda: (s * (x * y - w * z), 1 - s * (x * x + z * z), s * (y * z + w * x)),
        lambda: (s * (x * z + w * y), s * (y * z - w * x), 1 - s * (x * x + y * y)),
    )
    out = np.zeros(q.shape[:-1] + (3,))
    for j in range(3):
        if f[j] != 0:
            c = cols[j]()
            for i in range(3):
                out[..., i] += f[j] * c[i]
    return out


def finite_rows(a) -> np.ndarray:
    """``np.isfinite(a).all(axis=-1)`` of an ``(N, k)`` array, a column at a time (the same
    booleans; a reduction over 3 values per row is several times slower)."""
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] == 0:
        return np.isfinite(a).all(axis=-1)
    ok = np.isfinite(a[:, 0])
    for j in range(1, a.shape[1]):
        ok &= np.isfinite(a[:, j])
    return ok


def take_rows(a, mask) -> np.ndarray:
    """``a[mask]`` for a boolean row mask (the same rows, copied by ``compress``: several
    times faster than boolean indexing of a 2-D array)."""
    return np.asarray(a).compress(mask, axis=0)


def _norm3(a: np.ndarray) -> np.ndarray:
    return np.sqrt(a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1] + a[..., 2] * a[..., 2])


def as_directions(x, forward="y") -> np.ndarray:
    """Unit direction vectors from quaternions ``(..., 4)`` or vectors ``(..., 3)``."""
    a = np.asarray(x, dtype=float)
    if a.shape[-1] == 4:
        return forward_vectors(a, forward)
    if a.shape[-1] == 3:
        with np.errstate(invalid="ignore", divide="ignore"):
            return a / _norm3(a)[..., None]
    raise InputError(
        f"expected quaternions (..., 4) or direction vectors (..., 3), got shape {a.shape}",
        key="orientations",
    )


def _sum_finite(d: np.ndarray):
    s = d.sum(axis=-2)
    if np.isfinite(s).all():  # no NaN row anywhere: the common case
        return s, np.full(d.shape[:-2], d.shape[-2])
    ok = np.isfinite(d).all(axis=-1)
    s = np.where(ok[..., None], d, 0.0).sum(axis=-2)
    return s, ok.sum(axis=-1)


def _mean_unit(d: np.ndarray) -> np.ndarray:
    s, _ = _sum_finite(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / _norm3(s)[..., None]


def _angles(d: np.ndarray, m: np.ndarray, rows: bool = False) -> np.ndarray:
    """``atan2(|d × m|, d · m)`` for unit ``d (..., N, 3)`` and ``m (..., 3)`` (with ``rows``,
    ``m`` is ``(..., N, 3)``: one centre per row)."""
    m = m if rows else m[..., None, :]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    cx = dy * mz - dz * my
    cy = dz * mx - dx * mz
    cz = dx * my - dy * mx
    return np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), dx * mx + dy * my + dz * mz)


def mean_direction(x, forward="y") -> np.ndarray:
    """Mean direction ``m = Σ d_i / |Σ d_i|`` (Mardia and Jupp 2000, eq. 9.2.6).

    The maximum-likelihood mean of a von Mises-Fisher sample. ``x`` is ``(..., N, 4)``
    quaternions or ``(..., N, 3)`` directions; rows with NaN are left out. Returns
    ``(..., 3)``.
    """
    return _mean_unit(as_directions(x, forward))


def mean_resultant_length(x, forward="y") -> np.ndarray:
    """``R̄ = |Σ d_i| / n`` over the finite rows of ``(..., N, 3|4)`` (1 = all identical)."""
    s, n = _sum_finite(as_directions(x, forward))
    with np.errstate(invalid="ignore", divide="ignore"):
        return _norm3(s) / n


def angles_from_center_direction(x, forward="y", center=None) -> np.ndarray:
    """Angle (radians) of each sample's direction from the mean (or a given) direction.

    ``θ_i = atan2(|d_i × m|, d_i · m)``, accurate at small angles. ``x``: ``(..., N, 3|4)``;
    ``center``: ``(..., 3)`` or ``None`` for :func:`mean_direction`. Returns ``(..., N)``.
    """
    d = as_directions(x, forward)
    m = _mean_unit(d) if center is None else as_directions(center, forward)
    return _angles(d, m)


def angular_distance_from_center_direction(x, forward="y") -> np.ndarray:
    """(Average) Angular Distance from Center Direction, degrees (thesis 6.3.2, Paper III).

    The mean deflection of the head's forward vector from its mean direction, "calculated like
    an angular standard deviation"::

        m = Σ d_i / |Σ d_i|,   ADCD = (1/n) Σ atan2(|d_i × m|, d_i · m)

    Parameters
    ----------
    x : array_like, (..., N, 4) or (..., N, 3)
        Quaternions (scalar first, sign irrelevant) or direction vectors; leading axes are
        separate data sets (e.g. windows). Rows with NaN are left out.
    forward : str or array_like
        Sensor-frame forward axis when ``x`` holds quaternions.

    Returns
    -------
    float or ndarray, (...)
        Degrees.

    Notes
    -----
    For a von Mises-Fisher distribution on the sphere with large concentration κ the angle
    from the mean direction is Rayleigh distributed with σ² = 1/κ, so ADCD → sqrt(π/2)/sqrt(κ)
    radians (Mardia and Jupp 2000, section 9.3.2).
    """
    th = angles_from_center_direction(x, forward)
    ok = np.isfinite(th)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.degrees(np.where(ok, th, 0.0).sum(axis=-1) / ok.sum(axis=-1))
    return out[()] if np.ndim(out) == 0 else out


def _one_minus_rbar(x, forward):
    """``1 - R̄`` computed as ``mean(2 sin²(θ_i/2))`` (no cancellation for tight samples)."""
    th = angles_from_center_direction(x, forward)
    ok = np.isfinite(th)
    v = np.where(ok, 2.0 * np.sin(th / 2.0) ** 2, 0.0)
    return v.sum(axis=-1) / ok.sum(axis=-1), ok.sum(axis=-1)


def _a3(k):
    """A_3(κ) = coth κ - 1/κ, the mean resultant length of a vMF on the 2-sphere."""
    if k < 1e-3:
        return k / 3.0 - k**3 / 45.0
    return 1.0 / np.tanh(k) - 1.0 / k


def vmf_concentration(x, forward="y", method: str = "mle") -> float:
    """Concentration κ of a von Mises-Fisher distribution fitted to directions on S².

    Parameters
    ----------
    x : array_like, (N, 4) or (N, 3)
        Quaternions or directions (NaN rows left out).
    method : {"mle", "banerjee"}
        ``"mle"`` solves ``A_3(κ) = coth κ - 1/κ = R̄`` (Mardia and Jupp 2000, eq. 10.3.7);
        for ``1 - R̄ < 1/25`` the root is ``κ = 1/(1 - R̄)`` to double precision, since
        ``coth κ = 1`` beyond ``e^{-50}``. ``"banerjee"`` is the approximation of Banerjee et
        al. (2005, eq. 4.4), ``κ ≈ R̄ (p - R̄²) / (1 - R̄²)`` with ``p = 3``.

    Returns
    -------
    float
        κ (1/rad²-like: for large κ the angular SD per axis is ``1/sqrt(κ)`` rad).
    """
    d = as_directions(x, forward)
    if d.ndim != 2:
        raise InputError(
            f"vmf_concentration expects (N, 3|4), got shape {np.shape(x)}", key="orientations"
        )
    delta, n = _one_minus_rbar(d, "y")
    delta = float(delta)
    if n < 2 or not np.isfinite(delta):
        return float("nan")
    rbar = 1.0 - delta
    if method == "banerjee":
        return float(rbar * (3.0 - rbar**2) / (delta * (1.0 + rbar))) if delta > 0 else np.inf
    if method != "mle":
        raise InputError(f"method {method!r}: expected 'mle' or 'banerjee'", key="method")
    if delta <= 0:
        return float("inf")
    if delta < 1.0 / 25.0:
        return 1.0 / delta
    if rbar <= 1e-12:
        return 0.0
    from scipy.optimize import brentq

    return float(brentq(lambda k: _a3(k) - rbar, 1e-12, 30.0, xtol=1e-14, rtol=1e-13))


def vmf_mean_angle_deg(kappa: float) -> float:
    """Expected angle (degrees) of a vMF sample on S² from its mean direction.

    ``E[θ] = ∫_0^π θ κ sin θ e^{κ(cos θ - 1)} dθ / (1 - e^{-2κ})`` (the density of θ for
    p = 3, Mardia and Jupp 2000, eq. 9.3.13); → ``sqrt(π/2)/sqrt(κ)`` as κ grows.
    """
    from scipy.integrate import quad

    k = float(kappa)
    if k <= 0:
        return 90.0
    if k > 1e7:
        return float(np.degrees(np.sqrt(np.pi / 2.0 / k)))
    top = min(np.pi, 40.0 / np.sqrt(k))
    val, _ = quad(
        lambda t: t * k * np.sin(t) * np.exp(k * (np.cos(t) - 1.0)),
        0.0,
        top,
        limit=200,
        epsabs=0,
        epsrel=1e-11,
    )
    return float(np.degrees(val / -np.expm1(-2.0 * k)))


def direction_angles(x, forward="y"):
    """World Fick angles of directions: ``(azimuth_deg, elevation_deg)``.

    ``azimuth = atan2(d_x, d_y)`` (positive to the right, about z up),
    ``elevation = atan2(d_z, hypot(d_x, d_y))`` (positive up); inverse of
    :func:`direction_from_angles`.
    """
    d = as_directions(x, forward)
    az = np.degrees(np.arctan2(d[..., 0], d[..., 1]))
    el = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    return az, el


def direction_from_angles(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit direction at azimuth ``a`` (right) and elevation ``e`` (up):
    ``Rz(-a) Rx(e) ŷ = (sin a cos e, cos a cos e, sin e)``."""
    a = np.radians(np.asarray(azimuth_deg, dtype=float))
    e = np.radians(np.asarray(elevation_deg, dtype=float))
    return np.stack([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)], axis=-1)


def tangent_frame(center) -> np.ndarray:
    """Rows ``(e_right, m, e_up)`` of the tangent frame around direction(s) ``center``.

    ``e_right = normalize(m × ẑ)`` lies in the horizontal plane (the pitch axis, pointing
    right), ``e_up = e_right × m`` (the yaw axis, the world vertical tilted by the elevation of
    ``m``). For ``m = ŷ`` the frame is the world frame itself.
    A vertical ``m`` has no horizontal axis: raises :class:`InputError`. Returns
    ``(..., 3, 3)``.
    """
    m = as_directions(center)
    z = np.array([0.0, 0.0, 1.0])
    er = np.cross(m, np.broadcast_to(z, m.shape))
    n = np.linalg.norm(er, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise InputError(
            "the mean direction is vertical: yaw and pitch are undefined", key="center"
        )
    er = er / n
    up = np.cross(er, m)
    return np.stack([er, m, up], axis=-2)


def tangent_angles(x, forward="y", center=None):
    """Yaw and pitch components (degrees) of each sample around the mean direction.

    In the tangent frame ``(e_right, m, e_up)`` of :func:`tangent_frame`::

        yaw_i   = atan2(d_i·e_right, d_i·m)                      (positive right)
        pitch_i = atan2(d_i·e_up, hypot(d_i·m, d_i·e_right))     (positive up)

    ``x``: ``(..., N, 3|4)``; ``center``: ``(..., 3)`` or ``None`` for the mean direction.
    Returns ``(yaw_deg, pitch_deg)``, each ``(..., N)``.
    """
    d = as_directions(x, forward)
    m = mean_direction(d) if center is None else as_directions(center, forward)
    f = tangent_frame(m)
    c = np.einsum("...nk,...jk->...nj", d, f)
    yaw = np.degrees(np.arctan2(c[..., 0], c[..., 1]))
    pitch = np.degrees(np.arctan2(c[..., 2], np.hypot(c[..., 0], c[..., 1])))
    return yaw, pitch


def burn_pattern(eye_m, x, forward="y", distance_m=None, target_m=None, normal=None):
    """Intersections of each sample's line of sight with the target plane (the burn pattern).

    The line of sight of sample ``i`` is ``e_i + s d_i`` (eye position, forward vector). The
    target plane passes through the target point ``T`` with unit normal ``n``::

        s_i = ((T - e_i) · n) / (d_i · n),    P_i = e_i + s_i d_i

    (thesis 6.3.2: "a laser beam emanating from the eye, leaving a burn pattern around the
    background marker").

    Parameters
    ----------
    eye_m : array_like, (N, 3)
        Eye positions, metres, world frame.
    x : array_like, (N, 4) or (N, 3)
        Orientations or line-of-sight directions.
    distance_m : float, optional
        Distance of the target from the mean eye position ``ē`` along the mean direction ``m``:
        ``T = ē + distance_m · m`` (used when ``target_m`` is not given).
    target_m : array_like, (3,), optional
        The target (background marker) position, metres.
    normal : array_like, (3,), optional
        Plane normal; default ``normalize(T - ē)`` (a screen facing the mean eye position).

    Returns
    -------
    points_m : ndarray, (N, 3)
        Intersection points; NaN where the line of sight is parallel to or points away from the
        plane (``d_i·n <= 0`` or ``s_i <= 0``) or input is NaN.
    target_m, normal : ndarray, (3,)
        The plane used.
    """
    e = np.asarray(eye_m, dtype=float)
    d = as_directions(x, forward)
    if e.ndim != 2 or e.shape[-1] != 3 or d.ndim != 2 or len(e) != len(d):
        raise InputError(
            f"eye_m (N, 3) and orientations (N, 3|4) must have the same N, got "
            f"{e.shape} and {np.shape(x)}",
            key="eye_m",
        )
    e0 = np.nanmean(e, axis=0)
    if target_m is None:
        if distance_m is None or not np.isfinite(distance_m) or distance_m <= 0:
            raise InputError(
                f"give target_m or a positive distance_m, got {distance_m!r}", key="distance_m"
            )
        t = e0 + float(distance_m) * mean_direction(d)
    else:
        t = np.asarray(target_m, dtype=float).reshape(3)
    n = forward_axis(t - e0 if normal is None else normal)
    dn = d @ n
    with np.errstate(invalid="ignore", divide="ignore"):
        s = ((t - e) @ n) / dn
    bad = ~(dn > 0) | ~(s > 0)
    p = e + s[:, None] * d
    p[bad] = np.nan
    return p, t, n


def sway_compensation(
    eye_m, x, forward="y", distance_m=None, target_m=None, normal=None, components: bool = False
):
    """Aiming precision after compensating head rotation for postural sway, degrees.

    The burn pattern ``P_i`` (:func:`burn_pattern`) is seen from the mean eye position ``ē``:
    ``u_i = normalize(P_i - ē)``, and the result is the Angular Distance from Center Direction
    of the ``u_i`` (thesis 6.3.2, Paper III, fig. 6.6: about 0.01° against 0.21-0.27° without
    compensation)::

        compensated ADCD = (1/n) Σ ∠(u_i, ū)

    A head that only translates while its line of sight stays on the marker gives
    ``P_i = T`` for every sample and a compensated spread of zero.

    Parameters
    ----------
    eye_m, x, forward, distance_m, target_m, normal
        As in :func:`burn_pattern`.
    components : bool
        Also return the yaw and pitch components of ``u_i`` around their mean direction.

    Returns
    -------
    float
        Compensated ADCD in degrees; with ``components=True`` a dict with ``adcd_deg``,
        ``yaw_deg``, ``pitch_deg``, ``points_m``, ``n_used``.
    """
    p, _, _ = burn_pattern(eye_m, x, forward, distance_m, target_m, normal)
    e0 = np.nanmean(np.asarray(eye_m, dtype=float), axis=0)
    u = p - e0
    adcd = float(angular_distance_from_center_direction(u))
    if not components:
        return adcd
    ok = np.isfinite(u).all(axis=1)
    yaw, pitch = tangent_angles(u[ok])
    return {
        "adcd_deg": adcd,
        "yaw_deg": yaw,
        "pitch_deg": pitch,
        "points_m": p,
        "n_used": int(ok.sum()),
    }


def time_bins(
    t_s, n_bins: int | None = None, width_s: float | None = None, start_s: float | None = None
) -> np.ndarray:
    """Index of the time bin of each sample: ``floor((t - t0) / width)``.

    Give ``width_s`` (e.g. 10 s windows) and/or ``n_bins`` (e.g. 10 bins of 3 s, thesis
    6.3.2, fig. 6.7). With only ``n_bins`` the span ``[t0, max t]`` is split evenly; with both,
    samples at or beyond ``n_bins · width_s`` get -1. ``t0`` is ``start_s`` or the first time.
    """
    t = np.asarray(t_s, dtype=float)
    t0 = float(np.nanmin(t)) if start_s is None else float(start_s)
    if width_s is None:
        if not n_bins:
            raise InputError("give width_s or n_bins", key="bins")
        span = float(np.nanmax(t)) - t0
        width_s = span / n_bins if span > 0 else 1.0
        b = np.floor((t - t0) / width_s)
        b = np.minimum(b, n_bins - 1)
    else:
        if width_s <= 0:
            raise InputError(f"width_s must be positive, got {width_s}", key="width_s")
        b = np.floor((t - t0) / width_s)
        if n_bins:
            b[b >= n_bins] = -1
    b[~np.isfinite(b) | (b < 0)] = -1
    return b.astype(np.int64)


# ------------------------------------------------------------------ whole columns, by segment
def _seg_sum(seg: np.ndarray, n_seg: int, v: np.ndarray) -> np.ndarray:
    """Sum of ``v`` (N,) or (N, k) over each segment id (in row order)."""
    if v.ndim == 1:
        return np.bincount(seg, weights=v, minlength=n_seg)
    return np.stack(
        [np.bincount(seg, weights=v[:, j], minlength=n_seg) for j in range(v.shape[1])], axis=-1
    )


#: rows handled at once by the per-row steps of :func:`segment_measures` (temporaries of a
#: block stay in cache instead of being sample-sized arrays)
BLOCK_ROWS = 1 << 15


def _blocks(n: int):
    for a in range(0, n, BLOCK_ROWS):
        yield slice(a, min(a + BLOCK_ROWS, n))


def columns(a) -> tuple:
    """The three columns of an ``(N, 3)`` array, each contiguous (views of a column-major
    array, copies otherwise): element-wise arithmetic on them gives the bits it gives on the
    strided columns of a row-major array, several times faster."""
    a = np.asarray(a, dtype=float)
    return tuple(np.ascontiguousarray(a[:, j]) for j in range(3))


def take_columns(a, mask) -> np.ndarray:
    """``a[mask]`` of an ``(N, 3)`` array as a column-major array (each column compressed on
    its own): the same values as :func:`take_rows`, the layout :func:`columns` reads
    without copying."""
    a = np.asarray(a, dtype=float)
    idx = np.flatnonzero(mask)  # once for every column (compress finds them per call)
    out = np.empty((a.shape[1], len(idx)))
    for j in range(a.shape[1]):
        a[:, j].take(idx, out=out[j])
    return out.T


def _spreader(g: np.ndarray):
    """A function giving ``v.take(g)`` of per-segment arrays ``v`` for a block of **ascending**
    segment ids ``g`` (rows grouped by segment): the ids counted once, then each ``v`` spread
    by ``np.repeat``, which reads no index per value (the same values)."""
    if not len(g):
        return lambda v: np.asarray(v)[:0].copy()
    first = int(g[0])
    counts = np.bincount(g - first)
    stop = first + len(counts)
    return lambda v: np.repeat(v[first:stop], counts)


def unit_columns(x, y, z):
    """``a / |a|`` of the rows given as columns (:func:`as_directions` of 3-vectors, the
    same bits)."""
    n = np.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


def _dot3(a, b):
    """Row dot products of two column triples, summed as ``np.einsum`` sums three products
    (``(a0 b0 + a2 b2) + a1 b1``): the bits of ``einsum("ij,ij->i")`` and of each output of
    ``einsum("ik,ijk->ij")`` on the same rows (tests/test_grouped_measures.py)."""
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1]


def _seg_mean_cols(seg, n_seg, u):
    """Mean direction per segment of unit rows ``u`` (columns): the sums in row order over
    their norm, ``(S, 3)``."""
    s = np.stack([np.bincount(seg, weights=c, minlength=n_seg) for c in u], axis=-1)
    return s / _norm3(s)[:, None]


def _seg_adcd_cols(seg, n_seg, u, counts):
    """Mean direction per segment of unit rows ``u`` (columns), the mean angle from it
    (degrees), and each row's angle (radians), as :func:`_angles` gives them."""
    with np.errstate(invalid="ignore", divide="ignore"):
        m = _seg_mean_cols(seg, n_seg, u)
        th = np.empty(len(seg))
        mc = tuple(np.ascontiguousarray(m[:, j]) for j in range(3))
        for sl in _blocks(len(seg)):
            g = seg[sl]
            at = _spreader(g)
            th[sl] = _angles_cols(tuple(c[sl] for c in u), tuple(at(c) for c in mc))
        return m, np.degrees(np.bincount(seg, weights=th, minlength=n_seg) / counts), th


def _angles_cols(d, m):
    """:func:`_angles` of rows given as columns (one centre per row)."""
    dx, dy, dz = d
    mx, my, mz = m
    cx = dy * mz - dz * my
    cy = dz * mx - dx * mz
    cz = dx * my - dy * mx
    return np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), dx * mx + dy * my + dz * mz)


def _kappa_from_delta(delta: np.ndarray, n: np.ndarray) -> np.ndarray:
    """:func:`vmf_concentration` (MLE) from ``1 - R̄`` and the count, element-wise."""
    out = np.full(delta.shape, np.nan)
    for i, (dl, k) in enumerate(zip(delta, n)):
        if k < 2 or not np.isfinite(dl):
            continue
        rbar = 1.0 - dl
        if dl <= 0:
            out[i] = np.inf
        elif dl < 1.0 / 25.0:
            out[i] = 1.0 / dl
        elif rbar <= 1e-12:
            out[i] = 0.0
        else:
            from scipy.optimize import brentq

            out[i] = brentq(lambda kk, r=rbar: _a3(kk) - r, 1e-12, 30.0, xtol=1e-14, rtol=1e-13)
    return out


def tangent_columns(d, f, g):
    """Yaw and pitch (degrees) of unit rows ``d`` (columns) in the tangent frames ``f[g]``
    (:func:`tangent_angles`: the contraction with each frame row as ``einsum`` sums it);
    ``g`` the rows' frame indices in ascending order."""
    at = _spreader(g)
    fr = [tuple(at(np.ascontiguousarray(f[:, j, k])) for k in range(3)) for j in range(3)]
    c0, c1, c2 = (_dot3(d, fr[j]) for j in range(3))
    yaw = np.degrees(np.arctan2(c0, c1))
    pitch = np.degrees(np.arctan2(c2, np.hypot(c0, c1)))
    return yaw, pitch


def _seg_tangent(d, m, seg):
    """Yaw and pitch (degrees) of unit rows ``d`` (columns) in the tangent frame of their
    segment's mean direction ``m[seg]`` (:func:`tangent_angles`)."""
    f = tangent_frame(m)  # (S, 3, 3): rows e_right, m, e_up
    yaw, pitch = np.empty(len(seg)), np.empty(len(seg))
    for sl in _blocks(len(seg)):
        yaw[sl], pitch[sl] = tangent_columns(tuple(c[sl] for c in d), f, seg[sl])
    return yaw, pitch


def segment_measures(
    eye_m,
    x,
    offsets,
    t_s=None,
    forward="y",
    distance_m=None,
    measures: str = "all",
    samples: bool = False,
    burn: bool = False,
) -> dict:
    """The aiming measures of many trials at once, over whole columns split by offsets.

    Parameters
    ----------
    eye_m : array_like, (N, 3)
        Eye positions, metres, rows grouped by trial (each trial's rows consecutive and in
        time order).
    x : array_like, (N, 4) or (N, 3)
        Orientations or forward vectors of the same rows. Column-major ``(N, 3)`` arrays
        (:func:`take_columns`) are read without a copy.
    offsets : array_like of int, (S + 1,)
        Row boundaries: trial ``s`` is rows ``offsets[s]:offsets[s + 1]``.
    t_s : array_like, (N,), optional
        Time stamps (for ``duration_s``).
    distance_m : float, optional
        Marker distance: adds ``adcd_compensated_deg`` (:func:`sway_compensation`).
    measures : {"all", "adcd"}
        ``"adcd"`` computes only ``n``, ``n_dropped``, ``adcd_deg`` and (with
        ``distance_m``) the compensated ADCD.
    samples : bool
        Also return the per-sample ``yaw_deg``, ``pitch_deg`` (around the trial's mean
        direction) of the kept rows, their ``segment`` ids and input ``rows``, and with
        ``distance_m`` the compensated ``yaw_compensated_deg``, ``pitch_compensated_deg``,
        ``segment_compensated`` and ``rows_compensated`` (rows whose line of sight meets the
        marker plane).
    burn : bool
        With ``distance_m``, also return the unit vectors from each trial's mean eye to its
        burn pattern (``directions_compensated``, three columns), their mean directions
        (``mean_compensated``, (S, 3)), ``segment_compensated`` and ``rows_compensated``.

    Returns
    -------
    dict of arrays (S,)
        ``n`` (rows kept: eye and direction finite), ``n_dropped``, ``adcd_deg``, ``kappa``,
        ``sd_yaw_deg``, ``sd_pitch_deg`` (ddof = 1), ``mean_azimuth_deg``,
        ``mean_elevation_deg``, ``sway_path_m`` (3-D; a dropped row breaks the path: only
        steps between two kept rows count), ``duration_s`` (first to last kept row), and
        ``adcd_compensated_deg``. Each equals the per-trial function on the kept rows
        (:func:`angular_distance_from_center_direction`, :func:`vmf_concentration`,
        :func:`tangent_angles`, :func:`direction_angles`, :func:`sway_compensation`); sums run
        per segment in row order.

    Notes
    -----
    The rows are handled as three separate columns, each step element by element with the
    operations (and the order of each sum of three terms) of the per-trial functions, so the
    values are theirs to the bit.
    """
    xa = np.asarray(x, dtype=float)
    if xa.shape[-1] == 4:
        d = columns(forward_vectors(xa, forward))
    elif xa.ndim == 2 and xa.shape[-1] == 3:
        with np.errstate(invalid="ignore", divide="ignore"):
            d = unit_columns(*columns(xa))
    else:
        as_directions(xa)  # raises the shape error
        raise AssertionError("unreachable")
    e = columns(eye_m)
    off = np.asarray(offsets, dtype=np.int64)
    n_seg = len(off) - 1
    seg_all = np.repeat(np.arange(n_seg), np.diff(off))
    ok = np.isfinite(d[0])
    for c in (*d[1:], *e):
        ok &= np.isfinite(c)
    out: dict = {"n_dropped": np.bincount(seg_all[~ok], minlength=n_seg)}
    if measures == "all":
        # a dropped row breaks the path: steps between two kept rows of one trial
        st = ok[1:] & ok[:-1] & (seg_all[1:] == seg_all[:-1])
        dx, dy, dz = (np.diff(c).compress(st) for c in e)
        path = np.sqrt(dx * dx + dy * dy + dz * dz)
        out["sway_path_m"] = np.bincount(seg_all[1:][st], weights=path, minlength=n_seg)
        del dx, dy, dz, path, st
    all_ok = bool(ok.all())
    rows = np.arange(len(ok)) if all_ok else np.flatnonzero(ok)
    if not all_ok:
        seg = seg_all[ok]
        e = tuple(c.compress(ok) for c in e)
        d = tuple(c.compress(ok) for c in d)
    else:
        seg = seg_all
    n = np.bincount(seg, minlength=n_seg)
    out["n"] = n
    m, out["adcd_deg"], th = _seg_adcd_cols(seg, n_seg, d, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        if measures == "all":
            delta = np.bincount(seg, weights=2.0 * np.sin(th / 2.0) ** 2, minlength=n_seg) / n
            out["kappa"] = _kappa_from_delta(delta, n)
            yaw, pitch = _seg_tangent(d, m, seg)
            for key, a in (("sd_yaw_deg", yaw), ("sd_pitch_deg", pitch)):
                mu_a = np.bincount(seg, weights=a, minlength=n_seg) / n
                r2 = np.empty(len(a))
                for sl in _blocks(len(a)):
                    r2[sl] = (a[sl] - _spreader(seg[sl])(mu_a)) ** 2
                out[key] = np.sqrt(np.bincount(seg, weights=r2, minlength=n_seg) / (n - 1))
            out["mean_azimuth_deg"], out["mean_elevation_deg"] = direction_angles(m)
            if t_s is not None:
                t = np.asarray(t_s, dtype=float)[rows]
                ends = np.cumsum(n)
                first, last = np.maximum(ends - n, 0), np.maximum(ends - 1, 0)
                out["duration_s"] = (
                    np.where(
                        n > 0,
                        t[np.minimum(last, len(t) - 1)] - t[np.minimum(first, len(t) - 1)],
                        np.nan,
                    )
                    if len(t)
                    else np.full(n_seg, np.nan)
                )
            if samples:
                out.update(yaw_deg=yaw, pitch_deg=pitch, segment=seg, rows=rows)
        if distance_m is not None:
            # burn pattern (:func:`burn_pattern`) seen from the mean eye, per trial
            e0 = (
                np.stack([np.bincount(seg, weights=c, minlength=n_seg) for c in e], -1) / n[:, None]
            )
            target = e0 + float(distance_m) * m
            w = target - e0
            nrm = w / np.linalg.norm(w, axis=1, keepdims=True)
            per_seg = [
                tuple(np.ascontiguousarray(a[:, j]) for j in range(3)) for a in (nrm, target, e0)
            ]
            u = tuple(np.empty(len(seg)) for _ in range(3))
            for sl in _blocks(len(seg)):
                g = seg[sl]
                at = _spreader(g)
                nr, tg, e0b = ([at(c) for c in a] for a in per_seg)
                eb, db = [c[sl] for c in e], [c[sl] for c in d]
                dn = _dot3(db, nr)
                s = _dot3([tg[j] - eb[j] for j in range(3)], nr) / dn
                bad = ~(dn > 0) | ~(s > 0)
                ub = [eb[j] + s * db[j] for j in range(3)]
                for j in range(3):
                    ub[j][bad] = np.nan
                    ub[j] -= e0b[j]
                for j, c in enumerate(unit_columns(*ub)):
                    u[j][sl] = c
            okp = np.isfinite(u[0]) & np.isfinite(u[1]) & np.isfinite(u[2])
            if not okp.all():
                segp = seg[okp]
                u = tuple(c.compress(okp) for c in u)
            else:
                segp = seg
            npk = np.bincount(segp, minlength=n_seg)
            mu, out["adcd_compensated_deg"], _ = _seg_adcd_cols(segp, n_seg, u, npk)
            if burn:
                out.update(
                    directions_compensated=u,
                    mean_compensated=mu,
                    segment_compensated=segp,
                    rows_compensated=rows[okp],
                )
            if samples and measures == "all":
                yc, pc = _seg_tangent(u, mu, segp)
                out.update(
                    yaw_compensated_deg=yc,
                    pitch_compensated_deg=pc,
                    segment_compensated=segp,
                    rows_compensated=rows[okp],
                )
    return out
