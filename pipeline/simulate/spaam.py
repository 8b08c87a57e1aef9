"""SPAAM calibration sessions (Papers VI-VII): per alignment the head pose, the crosshair
pixel and the world marker.

A session: a ``k x k`` grid of foreground crosshairs on the display, each aligned once with a
single background marker from a depth given by the acquisition pattern (Static, Sequential,
Magic; :mod:`pipeline.calibration.patterns`, thesis 6.6 and fig. 7.2). For alignment ``i``
with crosshair pixel ``x_i`` and depth ``Z_i`` the head pose is the one that puts the marker
on the crosshair's ray at depth ``Z_i``:

* the ray of ``x_i`` in the eye (camera) frame is ``r = K^{-1} H^{-1} x_i`` (``H`` the display
  homography, identity for an ideal pinhole; a canted or rotated image plane otherwise,
  thesis 4.3, 5.7; :class:`pipeline.calibration.montecarlo.Display`), the marker at
  ``X_c = Z_i r / r_z``;
* the head faces the marker from where the subject stands (the marker's direction plus the
  subject's sway), rotated so the ray passes through it
  (:func:`pipeline.simulate.aiming.hmd_orientation`); the eye is then at
  ``E = M - R_wh R_hc X_c`` and the head sensor at ``E - R_wh e``.

The alignment is imperfect. With ``alignment_model = "scaled"`` (default) the true head pose
at the click is the ideal pose rotated about the eye by a small angle whose per-axis SD is
``alignment_sd_px / (sqrt(2) f)`` (f the focal length in pixels), so the world marker's true
projection misses the crosshair by an error whose root-mean-square Euclidean length on the
image plane (the registration error, thesis 5.1) is ``alignment_sd_px``: 4.3 px standing,
1.7 px seated (thesis 6.7.2, Papers VI-VII), stated, not explained. With
``alignment_model = "pointing"`` the error is built from the subject: the head is rotated by
the aiming jitter left after sway compensation (``jitter_deg`` per axis, thesis 6.3.2), and
the eye is displaced by the postural sway (``[simulate.sway]``) over the press latency
``press_latency_s`` until the tracker's latest sample when the press arrives
(:func:`_press_sway`), which misses the crosshair by ``f d_perp / Z``. Both default SPAAM
studies use it: spaam-patterns with the standing sway of hmd-aiming, seated-spaam with that
sway scaled by the seated over standing head-aiming precision (0.09 / 0.21 deg, thesis 7.1.2).
The depth of each alignment varies by the subject's translational head-aiming precision
(``depth_jitter_m``, 16 mm standing, thesis 7.1.1). The tracker then adds its own noise to
the recorded head pose.

The camera SPAAM estimates maps head-frame points to pixels:
``x ~ P X_h``, ``P = H K [R_ch | -R_ch e]`` with ``R_ch`` the head-to-camera rotation
(camera x right, y down, z forward = head x, -z, y) and ``e`` the eye in the head frame.
An "eyepoint measurement device" (thesis 6.7.1) reads ``e`` with its own error
(``device_sd_m`` per axis).

Eye and display terms beyond the pinhole (all off by default; :data:`MODEL_TERMS`)
----------------------------------------------------------------------------------
Every term below keeps each alignment ray a line through one point of the head frame, so
the DLT still fits the alignments to their noise (the aiming precision, thesis 6.7.2, is
not spoiled), but that point is not the eye the device reads:

``[simulate.eye] rotation_centre_m``, ``gaze_pitch_deg``
    The subject foveates every crosshair: the eye turns until the crosshair lies on its line
    of sight, which passes through the entrance pupil ``c0 + rho g`` along the gaze ``g``,
    hence through the eye's centre of rotation ``c0`` whatever ``g`` is. The alignments'
    projection centre is therefore ``c0``, ``rotation_centre_m`` (13.5 mm, Fry & Hill 1962)
    behind the corneal apex ``e`` that the device cups, along the line of sight the eye has
    while it is measured: ``c0 = e - rotation_centre_m (0, cos a, sin a)``, ``a`` =
    ``gaze_pitch_deg`` (head frame, RAS letters; negative: the eye looks below the display
    axis, so the cornea lies below ``c0``).
``[simulate.display] virtual_image_m``
    The display's virtual image is a plane at this distance from the design eyepoint ``l``
    (the skull model's mean eye, through the same rotation-centre term), tilted by
    ``cant_deg`` and with the pixel grid rotated by ``image_rotation_deg``, such that from
    ``l`` the pixels fall exactly where :class:`~pipeline.calibration.montecarlo.Display`
    puts them. Seen from the subject's own projection centre ``c != l`` pixel ``x`` lies
    along ``w = [(l - c) n^T + D (n . a) I] r(x)`` (``r(x) = R_hc K^-1 H^-1 x`` the design
    ray, ``n`` the image plane's normal, ``a`` the display axis, both in the head frame,
    ``D = virtual_image_m``): still a pinhole, but with skew and unequal focal lengths,
    about ``f (c - l)_perp tan(cant) / D`` px of skew, which the closed-form decomposition
    assumes away (thesis 4.2.3). ``0`` (default): the virtual image at infinity, the rays
    independent of the eye's position (the ideal pinhole of the design).
``[simulate.display] panel_tilt_deg``, ``magnifier_focal_m``
    The virtual image is made by a thin magnifier lens of focal length ``F``
    (``magnifier_focal_m``, default 0.04 m) from a microdisplay panel behind it, and the panel
    is tilted by ``beta`` (``panel_tilt_deg``) about the optical module's vertical axis (the
    module is the design's frustum: axis ``n``, the canted image plane's normal). The design
    eyepoint ``l`` sits at the lens's front focal point, so every ray from ``l`` leaves the
    lens parallel to the axis and meets the panel at the transverse position ``T(x)`` of the
    design ray: from ``l`` the display is exactly the design's camera whatever ``beta`` is
    (the maker's calibration). Lens-centred, a panel point ``Y`` at axial distance ``n . Y <
    F`` has the virtual image ``V = F Y / (F - n . Y)`` (the lens formula ``1/u - 1/v = 1/F``
    with the transverse magnification ``v/u``), a collineation of space: the virtual image of
    the tilted panel is a plane tilted by ``atan(m tan(beta))`` (Scheimpflug, ``m = v/u``)
    whose pixel grid is keystoned, no longer a grid of squares. Seen from a projection centre
    ``c`` decentred from the lens axis by ``dz`` (head z, up) pixel ``x`` lies along ``F Y(x)
    - (F - n . Y(x)) E``, ``E = c - (l + F n)``: still a pinhole centred on ``c`` (a
    homography of the image, so the eyepoint and the residual do not change), but with skew
    ``s ~ f tan(beta) dz / F`` (first order in ``tan(beta)`` and ``dz / F``; independent of
    the eye relief and of the virtual image distance, ``virtual_image_m``, which sets the
    panel's axial distance ``u0 = F v / (F + v)``, ``v = D cos(cant) - F``; ``u0 = F`` for the
    image at infinity). ``0`` (default): the panel perpendicular to the axis, which is the
    ``virtual_image_m`` term above exactly. The closed-form decomposition (thesis 4.2.3)
    assumes the skew away, so its eyepoint moves by about ``(s / f)`` times the head origin's
    distance from the principal axis (:mod:`pipeline.calibration.decompose`).
``[simulate.display] viewpoint_offset_m``
    The world seen through the see-through optics from a centre of perspective displaced
    from the display view's by this vector (head frame, m): the marker is aligned along
    ``M = c + s + Z d(x)``, so the calibrated eyepoint is ``c + s``. A glass path of length
    ``t`` and index ``n`` displaces it by ``t (1 - 1/n)`` along the path; the study states
    the value it assumes and why.

The true camera matrix of a session is then ``P = A^-1 [I | -(c + s)]`` (``A`` the 3 x 3 of
``w`` above, or of the tilted panel's rays) and is recorded in the truth beside ``c`` and ``c + s``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..calibration.montecarlo import Display
from ..calibration.patterns import crosshair_grid, magic_square, pattern_depth_levels
from ..geometry.quaternion import (
    matrix_to_quat,
    quat_multiply,
    quat_rotate,
    quat_to_matrix,
    rotation_to_quat,
)
from ..store import atomic_write_text
from .aiming import look_rotation
from .tracker import TrackerModel, measure

__all__ = [
    "simulate_session",
    "write_alignments",
    "R_CAM_HEAD",
    "camera_matrix",
    "acquisition_order",
    "ALIGNMENT_COLUMNS",
    "MODEL_TERMS",
    "model_terms",
    "with_terms",
]

#: rows: camera axes (x right, y down, z forward) in head coordinates (RAS facing forward)
R_CAM_HEAD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: the columns of :mod:`pipeline.ingest.alignments` (its default names: t in s, positions in
#: m, world frame RAS, pixels from the top-left corner, v down), after an alignment number
ALIGNMENT_COLUMNS = [
    "alignment",
    "t",
    "x",
    "y",
    "z",
    "qw",
    "qx",
    "qy",
    "qz",
    "u",
    "v",
    "marker_x",
    "marker_y",
    "marker_z",
]


def camera_matrix(display: Display, eye_m: np.ndarray) -> np.ndarray:
    """``P = H K [R_ch | -R_ch e]`` (3 x 4), head-frame points to display pixels; ``P[2,3]``
    scaled to make the last row's norm over the rotation part 1."""
    e = np.asarray(eye_m, float)
    P = display.homography() @ display.K() @ np.hstack([R_CAM_HEAD, (-R_CAM_HEAD @ e)[:, None]])
    return P / np.linalg.norm(P[2, :3])


def acquisition_order(pattern: str, k: int) -> np.ndarray:
    """Order in which the ``k x k`` crosshairs (row-major indices) are aligned.

    Static: row by row. Sequential: column by column (the depth grows with every alignment,
    :func:`pattern_depth_levels`). Magic: by the magic-square number, so the subject steps
    back steadily while the depths of every crosshair row and column average out (fig. 7.2).
    """
    n = k * k
    if pattern == "Static":
        return np.arange(n)
    if pattern == "Sequential":
        r, c = np.divmod(np.arange(n), k)
        return np.lexsort((r, c))
    if pattern == "Magic":
        return np.argsort(magic_square(k).ravel(), kind="stable")
    from ..errors import InputError

    raise InputError(f"expected Static, Sequential or Magic, got {pattern!r}", key="pattern")


def _display(cfg: dict) -> Display:
    d = cfg.get("display", {})
    return Display(
        width_px=int(d.get("width_px", 1280)),
        height_px=int(d.get("height_px", 1024)),
        hfov_deg=float(d.get("hfov_deg", 40.0)),
        cant_deg=float(d.get("cant_deg", 0.0)),
        image_rotation_deg=float(d.get("image_rotation_deg", 0.0)),
    )


#: the eye and display terms beyond the pinhole: name -> the (table, key) that switch it on
MODEL_TERMS = {
    "eye rotation centre": (("eye", "rotation_centre_m"), ("eye", "gaze_pitch_deg")),
    "finite virtual image": (("display", "virtual_image_m"),),
    "tilted panel behind the magnifier": (("display", "panel_tilt_deg"),),
    "see-through viewpoint offset": (("display", "viewpoint_offset_m"),),
}

#: the magnifier's focal length when ``[simulate.display] magnifier_focal_m`` is not given (m)
MAGNIFIER_FOCAL_M = 0.04


def model_terms(cfg: dict) -> dict:
    """The values of the eye and display terms of a ``[simulate]`` table (0 when absent)."""
    e, d = cfg.get("eye", {}), cfg.get("display", {})
    off = np.asarray(d.get("viewpoint_offset_m", [0.0, 0.0, 0.0]), float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        from ..errors import InputError

        raise InputError(
            f"expected 3 finite numbers (m, head frame), got {d.get('viewpoint_offset_m')!r}",
            key="simulate.display.viewpoint_offset_m",
        )
    out = {
        "rotation_centre_m": float(e.get("rotation_centre_m", 0.0)),
        "gaze_pitch_deg": float(e.get("gaze_pitch_deg", 0.0)),
        "virtual_image_m": float(d.get("virtual_image_m", 0.0)),
        "panel_tilt_deg": float(d.get("panel_tilt_deg", 0.0)),
        "magnifier_focal_m": float(d.get("magnifier_focal_m", MAGNIFIER_FOCAL_M)),
        "viewpoint_offset_m": off,
    }
    from ..errors import InputError

    for k in ("rotation_centre_m", "virtual_image_m"):
        if not (math.isfinite(out[k]) and out[k] >= 0.0):
            tab = "eye" if k.startswith("rotation") else "display"
            raise InputError(
                f"expected a distance >= 0 (m), got {out[k]!r}", key=f"simulate.{tab}.{k}"
            )
    if not (math.isfinite(out["panel_tilt_deg"]) and abs(out["panel_tilt_deg"]) < 45.0):
        raise InputError(
            f"expected a tilt between -45 and 45 deg, got {out['panel_tilt_deg']!r}",
            key="simulate.display.panel_tilt_deg",
        )
    F = out["magnifier_focal_m"]
    if not (math.isfinite(F) and F > 0.0):
        raise InputError(
            f"expected a focal length > 0 (m), got {F!r}", key="simulate.display.magnifier_focal_m"
        )
    D = out["virtual_image_m"]
    if out["panel_tilt_deg"] != 0.0 and 0.0 < D <= F:
        raise InputError(
            f"the virtual image ({D} m from the eye) must lie beyond the magnifier, which is "
            f"one focal length ({F} m) in front of the eye",
            key="simulate.display.virtual_image_m",
        )
    return out


def with_terms(cfg: dict, on) -> dict:
    """A copy of a ``[simulate]`` table with only the :data:`MODEL_TERMS` named in ``on``
    kept (the others removed, i.e. off); everything else, seeds included, unchanged."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.items()}
    for name, keys in MODEL_TERMS.items():
        if name in on:
            continue
        for tab, key in keys:
            out.get(tab, {}).pop(key, None)
    return out


def _terms_on(t: dict) -> bool:
    return bool(
        t["rotation_centre_m"] > 0
        or t["virtual_image_m"] > 0
        or t["panel_tilt_deg"] != 0
        or np.any(t["viewpoint_offset_m"])
    )


def _projection_centre(e: np.ndarray, t: dict) -> np.ndarray:
    """The eye's centre of rotation behind the corneal apex ``e`` (head frame)."""
    a = math.radians(t["gaze_pitch_deg"])
    return np.asarray(e, float) - t["rotation_centre_m"] * np.array([0.0, math.cos(a), math.sin(a)])


def _ray_matrix(disp: Display, t: dict, c: np.ndarray, design: np.ndarray) -> np.ndarray:
    """``A`` (3 x 3): display pixel (homogeneous) -> ray direction in the head frame seen from
    ``c`` (the module docstring's ``w``)."""
    r = R_CAM_HEAD.T @ np.linalg.inv(disp.K()) @ np.linalg.inv(disp.homography())
    D = t["virtual_image_m"]
    beta = t.get("panel_tilt_deg", 0.0)
    if D <= 0.0 and beta == 0.0:
        return r
    th = math.radians(disp.cant_deg)
    n = R_CAM_HEAD.T @ np.array([math.sin(th), 0.0, math.cos(th)])
    a = R_CAM_HEAD.T @ np.array([0.0, 0.0, 1.0])
    if beta == 0.0:
        return (np.outer(design - c, n) + D * (n @ a) * np.eye(3)) @ r
    return _magnifier_ray_matrix(r, n, th, D, math.radians(beta), t["magnifier_focal_m"], c, design)


def _magnifier_ray_matrix(
    r: np.ndarray,
    n: np.ndarray,
    cant_rad: float,
    D: float,
    beta_rad: float,
    F: float,
    c: np.ndarray,
    design: np.ndarray,
) -> np.ndarray:
    """``A`` (3 x 3) of a microdisplay panel tilted by ``beta`` about the module's vertical
    axis behind a thin magnifier of focal length ``F`` (the module docstring's
    ``panel_tilt_deg``), seen from ``c``; ``r`` the design rays, ``n`` the module axis.

    Lens-centred, head frame: the panel point of pixel ``x`` is ``Y = T x + (u0 + tan(beta)
    b1 . T x) n`` with ``T = F (I - n n^T) r / (n . r)_3`` (the transverse position a design
    ray from the focal point ``l`` reaches after the lens), ``u0 = F v / (F + v)`` (the lens
    formula, ``v = D (n . a) - F`` the virtual image's distance from the lens; ``u0 = F`` for
    ``D = 0``, the image at infinity); its virtual image is ``V = F Y / (F - n . Y)`` and the
    ray from ``E = c - (l + F n)`` is ``F Y - (F - n . Y) E``, linear in the homogeneous
    pixel."""
    # n . (r x) is the same for every pixel of the design's flat, square-pixel image (its
    # plane is perpendicular to n): the first two entries of n^T r vanish
    nr = n @ r
    T = F * (np.eye(3) - np.outer(n, n)) @ r / nr[2]
    b1 = R_CAM_HEAD.T @ np.array([math.cos(cant_rad), 0.0, -math.sin(cant_rad)])
    v = D * math.cos(cant_rad) - F if D > 0.0 else math.inf
    u0 = F if not math.isfinite(v) else F * v / (F + v)
    e3 = np.array([0.0, 0.0, 1.0])
    Y = T + np.outer(n, u0 * e3 + math.tan(beta_rad) * (b1 @ T))
    E = np.asarray(c, float) - (np.asarray(design, float) + F * n)
    return F * Y - F * np.outer(E, e3) + np.outer(E, n @ Y)


def _camera_from_rays(A: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``P = A^-1 [I | -centre]`` scaled to ``||P[2, :3]|| = 1``, points ahead at positive depth."""
    P = np.linalg.inv(A) @ np.hstack([np.eye(3), -centre[:, None]])
    P = P / np.linalg.norm(P[2, :3])
    ahead = np.append(centre + R_CAM_HEAD[2], 1.0)
    return -P if (P @ ahead)[2] < 0 else P


#: how an alignment misses its crosshair: ``"scaled"``, a rotation about the eye drawn with
#: the stated registration error ``alignment_sd_px``; ``"pointing"``, built from the sway, the
#: aiming jitter and the press latency (:func:`_press_sway`)
ALIGNMENT_MODELS = ("scaled", "pointing")


def _press_sway(
    rng: np.random.Generator, cfg: dict, t_s: np.ndarray, latency_s: float
) -> np.ndarray:
    """Eye displacement (n, 3), world RAS, during the press latency of each alignment.

    The subject holds the crosshair on the marker, compensating the postural sway by turning
    the head (the aiming precision left is the jitter, thesis 6.3.2), judges the alignment
    good at ``t_i`` and presses; the press arrives ``latency_s`` later, when the eye has moved
    on with the sway and the head has not yet turned to follow, and the pose recorded is the
    tracker's latest sample then, at ``floor((t_i + latency_s) fs) / fs``. The sway is one
    trajectory ``p`` of :func:`pipeline.simulate.sway.sway_trajectories` over the session
    (``[simulate.sway]``, sampled at the tracker rate ``fs``, amplitude factor of the session
    lognormal with ``subject_sd_log``, breathing rate normal), and the displacement of
    alignment ``i`` is ``p[floor((t_i + latency) fs)] - p(t_i)``, ``p(t_i)`` linearly
    interpolated between the samples around ``t_i``; the part across the line of sight misses
    the crosshair by ``f |d_perp| / Z`` px at depth ``Z``. Draw order: amplitude factor,
    breathing rate, the trajectory's noise.
    """
    from .sway import SwayModel, sway_trajectories

    model = SwayModel.from_config(cfg.get("sway", {}))
    fs = float(cfg.get("tracker", {}).get("rate_hz", 120.0))
    amp = math.exp(model.subject_sd_log * rng.standard_normal() - 0.5 * model.subject_sd_log**2)
    rate = max(0.05, model.breathing_hz + model.breathing_sd_hz * rng.standard_normal())
    t = np.asarray(t_s, float)
    x = t * fs  # the aligned moments in samples
    j = np.floor((t + latency_s) * fs).astype(int)  # the latest sample when the press arrives
    n = int(j.max()) + 2
    p = sway_trajectories([rng], n, fs, model, np.array([amp]), np.array([amp]), np.array([rate]))[
        0
    ]
    i = np.floor(x).astype(int)
    w = (x - i)[:, None]
    return p[j] - ((1.0 - w) * p[i] + w * p[i + 1])


def _hmd_orientations(eye: np.ndarray, marker: np.ndarray, X_h: np.ndarray) -> np.ndarray:
    """(n, 4) head orientations, alignment ``i`` holding the ray ``X_h[i]`` (head frame, from
    the projection centre) on ``marker`` seen from ``eye[i]``: ``hmd_orientation(eye[i : i + 1],
    marker, 0, X_h[i])`` for every ``i`` in one batch. The same operations row by row
    (:func:`~pipeline.simulate.aiming.look_rotation` on each row, one 3 x 3 BLAS product per
    alignment, SciPy's matrix-to-quaternion per matrix), so the same bits."""
    lu = look_rotation(np.asarray(marker, float)[None, :] - eye)
    lh = look_rotation(X_h)
    return matrix_to_quat(np.matmul(lu, lh.swapaxes(-1, -2)), orthonormal=True)


def _press_sway_shared(
    rng: np.random.Generator, cfg: dict, t_s: np.ndarray, latency_s: float, memo: dict | None
) -> np.ndarray:
    """:func:`_press_sway`, or the displacement a session with the same generator state,
    alignment times, latency, sway and tracker rate got before (``memo``), the generator then
    set to the state those draws left it in: the same numbers and the same draws after."""
    if memo is None:
        return _press_sway(rng, cfg, t_s, latency_s)
    bg = rng.bit_generator
    key = (
        repr(bg.state),
        np.asarray(t_s, float).tobytes(),
        float(latency_s),
        repr(cfg.get("sway", {})),
        repr(cfg.get("tracker", {}).get("rate_hz", 120.0)),
    )
    hit = memo.get(key)
    if hit is None:
        press = _press_sway(rng, cfg, t_s, latency_s)
        memo[key] = hit = (press.copy(), bg.state)
    else:
        bg.state = hit[1]
    return hit[0].copy()


def simulate_session(
    rng: np.random.Generator,
    cfg: dict,
    pattern: str,
    eye_m: np.ndarray,
    memo: dict | None = None,
) -> dict:
    """One SPAAM session. Returns ``{"rows": (n, 14) array, "device": dict, "truth": dict}``.

    Draw order: depth jitter, standing offsets, alignment rotation errors, alignment times,
    (``"pointing"``: the press sway), tracker noise, device error.

    ``memo``: a dict kept between sessions that differ only in the eye and display terms
    (:data:`MODEL_TERMS`); their press sway, which does not depend on the terms, is then
    simulated once (:func:`_press_sway_shared`).
    """
    sp = cfg.get("spaam", {})
    k = int(sp.get("grid_k", 5))
    n = k * k
    disp = _display(cfg)
    K, H = disp.K(), disp.homography()
    f = disp.f_px
    near, rng_m = float(sp.get("near_m", 1.0)), float(sp.get("range_m", 2.0))
    uv = crosshair_grid(k, disp.width_px, disp.height_px, float(sp.get("margin", 0.1)))
    depth = pattern_depth_levels(pattern, k, near, rng_m)
    order = acquisition_order(pattern, k)
    uv, depth = uv[order], depth[order]
    depth = depth + float(sp.get("depth_jitter_m", 0.016)) * rng.standard_normal(n)
    marker = np.asarray(sp.get("marker_m", [0.0, 3.0, 1.5]), float)
    stand = np.asarray(sp.get("standing_sd_m", [0.05, 0.05, 0.02]), float) * rng.standard_normal(
        (n, 3)
    )
    e = np.asarray(eye_m, float)
    terms = model_terms(cfg)
    beyond = _terms_on(terms)
    if not beyond:
        # ray of each crosshair in the camera frame, then in the head frame
        x_ideal = np.column_stack([uv, np.ones(n)]) @ np.linalg.inv(H).T
        r_c = x_ideal @ np.linalg.inv(K).T
        r_c /= r_c[:, 2:3]
        X_c = r_c * depth[:, None]  # marker in the camera frame
        X_h = X_c @ R_CAM_HEAD  # R_hc X_c  (R_hc = R_CAM_HEAD^T)
        centre = e
    else:
        # the eye's projection centre c, the design eyepoint l, the rays seen from c
        ecfg = cfg.get("eye", {})
        from .eye import skull_model

        mean_e = skull_model(ecfg.get("model", "hmd"), ecfg.get("mean_m"), ecfg.get("sd_m"))[0]
        c = _projection_centre(e, terms)
        A = _ray_matrix(disp, terms, c, _projection_centre(mean_e, terms))
        w = np.column_stack([uv, np.ones(n)]) @ A.T
        X_h = w / w[:, 1:2] * depth[:, None]  # depth along the display axis (head y)
        centre = c + terms["viewpoint_offset_m"]  # the alignments' centre: marker = centre + X_h
    # where the subject stands: behind the marker at the alignment's distance, plus sway
    dist = np.linalg.norm(X_h, axis=1)
    E0 = marker - np.outer(dist, [0.0, 1.0, 0.0]) + stand
    # the head rotation that puts the marker on the crosshair ray seen from E0
    q = _hmd_orientations(E0, marker, X_h)
    E = marker - quat_rotate(q, X_h)  # the projection centre exactly on the ray
    pointing = str(sp.get("alignment_model", "scaled"))
    if pointing not in ALIGNMENT_MODELS:
        from ..errors import InputError

        raise InputError(
            f"expected one of {', '.join(ALIGNMENT_MODELS)}, got {pointing!r}",
            key="simulate.spaam.alignment_model",
        )
    # alignment error: rotation about the eye, per-axis SD alignment_sd_px / f ("scaled"), or
    # the head-aiming jitter that is left once sway is compensated ("pointing")
    if pointing == "scaled":
        sd_rad = float(sp.get("alignment_sd_px", 4.3)) / (math.sqrt(2.0) * f)
    else:
        sd_rad = math.radians(float(sp.get("jitter_deg", 0.008)))
    rv_cam = rng.standard_normal((n, 3)) * np.array([sd_rad, sd_rad, 0.0])
    rv_head = rv_cam @ R_CAM_HEAD  # camera-frame axis -> head frame
    q_err = rotation_to_quat(Rotation.from_rotvec(rv_head))
    q_true = quat_multiply(q, q_err)  # perturbation in the head frame
    dt = float(sp.get("seconds_per_alignment", 8.0))
    t = np.cumsum(dt * (0.75 + 0.5 * rng.random(n)))
    t -= t[0]
    press = np.zeros((n, 3))
    if pointing == "pointing":
        # the eye moves on with the sway during the press latency after the subject judged
        # the alignment good, while the head keeps its orientation
        press = _press_sway_shared(rng, cfg, t, float(sp.get("press_latency_s", 0.25)), memo)
        E = E + press
    S_true = E - quat_rotate(q_true, np.broadcast_to(centre, E.shape))
    tm = TrackerModel.from_config(cfg.get("tracker", {"kind": "optical"}))
    meas = measure(
        rng, S_true, q_true, TrackerModel(**{**tm.__dict__, "spike_rate": 0.0, "dropout_rate": 0.0})
    )
    dev_sd = float(sp.get("device_sd_m", 0.002))
    e_dev = e + dev_sd * rng.standard_normal(3)
    rows = np.column_stack(
        [np.arange(1, n + 1), t, meas.position_m, meas.quat, uv, np.broadcast_to(marker, (n, 3))]
    )
    P = camera_matrix(disp, e) if not beyond else _camera_from_rays(A, centre)
    # the true pixel of the marker from the true pose (what the subject actually saw)
    Rw = quat_to_matrix(q_true)
    Xh_true = np.einsum("nji,nj->ni", Rw, marker - S_true)
    xh = np.column_stack([Xh_true, np.ones(n)]) @ P.T
    px = xh[:, :2] / xh[:, 2:3]
    err = px - uv
    truth = {
        "pattern": pattern,
        "grid_k": k,
        "n_alignments": n,
        "alignment_model": pointing,
        "alignment_sd_px": float(sp.get("alignment_sd_px", 4.3))
        if pointing == "scaled"
        else np.nan,
        "realised_error_rms_px": float(np.sqrt((err**2).sum(axis=1).mean())),
        "depth_min_m": float(depth.min()),
        "depth_max_m": float(depth.max()),
        "cant_deg": disp.cant_deg,
        "image_rotation_deg": disp.image_rotation_deg,
        "f_px": f,
        "cx_px": disp.width_px / 2.0,
        "cy_px": disp.height_px / 2.0,
        "pinhole": bool(disp.is_pinhole()),
        "device_sd_m": dev_sd,
        **(
            {}
            if not beyond
            else {
                "rotation_centre_m": terms["rotation_centre_m"],
                "gaze_pitch_deg": terms["gaze_pitch_deg"],
                "virtual_image_m": terms["virtual_image_m"],
                "panel_tilt_deg": terms["panel_tilt_deg"],
                "magnifier_focal_m": terms["magnifier_focal_m"],
                **{
                    f"viewpoint_offset_{a}_m": float(v)
                    for a, v in zip("xyz", terms["viewpoint_offset_m"])
                },
                **{f"projection_centre_{a}_m": float(v) for a, v in zip("xyz", c)},
                **{f"calibration_centre_{a}_m": float(v) for a, v in zip("xyz", centre)},
            }
        ),
        **{f"P{r}{c}": float(P[r, c]) for r in range(3) for c in range(4)},
    }
    device = {
        "eye_x_m": float(e_dev[0]),
        "eye_y_m": float(e_dev[1]),
        "eye_z_m": float(e_dev[2]),
        "frame": "head sensor (RAS letters)",
    }
    return {
        "rows": rows,
        "device": device,
        "truth": truth,
        "pixel_error_px": err,
        "press_displacement_m": press,
    }


def write_alignments(path, session: dict) -> None:
    """Alignment log: CSV with :data:`ALIGNMENT_COLUMNS` (the documented columns of
    :func:`pipeline.ingest.alignments.read_alignments`; world frame RAS, metres, seconds,
    pixels with the origin at the top-left, v down), 6 decimals for poses, 3 for pixels."""
    rows = session["rows"]
    fmts = ["%d", "%.3f"] + ["%.6f"] * 7 + ["%.3f", "%.3f"] + ["%.6f"] * 3
    body = "\n".join(",".join(f % v for f, v in zip(fmts, r)) for r in rows.tolist())
    atomic_write_text(path, ",".join(ALIGNMENT_COLUMNS) + "\n" + body + "\n")
