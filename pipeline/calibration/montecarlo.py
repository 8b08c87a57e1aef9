"""Monte Carlo sensitivity of camera-parameter estimation to alignment noise (Papers V-VI).

A *grid* of conditions is crossed: acquisition pattern (:mod:`.patterns`), number of
correspondence points, depth range over which the points are distributed, alignment noise and
its model, and the display model (ideal pinhole, or a canted / rotated image plane, thesis 4.3,
5.7). Each *cell* is simulated ``iterations`` times (1000 in the thesis): the correspondence
points are drawn (screen position and depth, thesis 7.1.3), projected by the true display,
perturbed by alignment noise, and the camera matrix is estimated by the normalised DLT and
decomposed by both decompositions (RQ and closed form). Per iteration the intrinsic
parameters, rotation angles, the eyepoint, the condition numbers of the design matrix and the
reprojection error are kept; per cell the SD, IQR and variance of each; per cell series the
linear fit of parameter variance against noise.

Alignment noise (thesis 6.5.2) displaces every image point by ``m (cos a, sin a)`` with the
direction ``a ~ U(0, 2 pi)`` and the magnitude ``m`` drawn from one of three models, all
parametrised by a *range* ``r`` (px):

``normal``       ``m ~ N(0, r / 3)`` (the model of Paper V: "3 px range ~ 1 px SD");
``rectangular``  ``m ~ U(0, r)``;
``fixed``        ``m = r``.

The eyepoint is reported relative to the true eye in the true eye frame (x image right, y
image down, z the line of sight), in mm: ``e = R_true (C_est - C_true)``.

Random numbers: a cell's generator is ``default_rng(SeedSequence(seed, spawn_key=key))`` with
``key`` made of the cell's pattern, number of points, depth range, noise range and noise model
(not the display model, so misfit comparisons use common random numbers). A cell's draws
therefore depend only on the root seed and the cell itself, never on the grid it sits in or
on how cells are split among workers. Cells with the same number of points are run together
in *chunks* (one batched DLT per chunk); chunks are formed the same way in-process and on
Dask, so both give identical bytes.

Scale-out: in-process by default; with ``scheduler=ADDRESS`` (or ``$DASK_SCHEDULER_ADDRESS``)
chunks go to a ``dask.distributed`` cluster, with ``workers=N`` a ``LocalCluster`` of N
single-threaded worker processes is started for the run.

References
----------
Thesis ch. 4.2.6, 5.1.2, 6.5 (Paper V), 6.6 (Paper VI), 7.1.3. R. Hartley and A. Zisserman,
*Multiple View Geometry*, 2nd ed., sec. 5.3 (Monte Carlo estimation of covariance, p. 149).
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import os
import threading
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from ..alongside import stage_threads
from ..errors import InputError
from ..log import progress
from .patterns import (
    PATTERNS,
    TRANSLATIONAL_AIMING_SD_M,
    constellation_depths,
    draw_constellation_coordinates,
    draw_constellation_variates,
    eye_points_into,
    normal_variates,
)

log = logging.getLogger("boresight.montecarlo")

__all__ = [
    "Display",
    "MonteCarloGrid",
    "Cell",
    "MonteCarloResult",
    "run_montecarlo",
    "dask_client_for",
    "summarize_iterations",
    "variance_noise_fits",
    "noise_offsets",
    "noise_offset_coordinates",
    "homography_2d",
    "cell_values",
    "percentiles",
    "percentile_positions",
    "percentile_lerp",
]

NOISE_MODELS = ("normal", "rectangular", "fixed")
#: decompositions of the estimated camera matrix; ``+homography`` variants first cancel a
#: separately estimated display homography (the remedy of thesis 7.3.1)
DECOMPOSITIONS = ("rq", "closed-form")
REMEDY_SUFFIX = "+homography"
#: per-decomposition parameters, in the order of the thesis's parallel coordinates (fig. 6.16)
PARAMETERS = (
    "fx_px",
    "fy_px",
    "skew_px",
    "cx_px",
    "cy_px",
    "rx_deg",
    "ry_deg",
    "rz_deg",
    "eyepoint_x_mm",
    "eyepoint_y_mm",
    "eyepoint_z_mm",
)
#: per-iteration quantities of the DLT itself (not of a decomposition)
DLT_QUANTITIES = ("condition_number", "condition_number_unnormalized", "reprojection_rms_px")
#: the Paper V grid (thesis 6.5): 7 point counts x 6 depth ranges x 11 noise ranges
PAPER_V_POINTS = (9, 16, 25, 36, 49, 64, 81)
PAPER_V_DEPTHS_M = (0.1, 0.25, 0.5, 0.75, 1.0, 1.5)
PAPER_V_NOISE_PX = tuple(float(x) for x in range(11))

CELL_FACTORS = (
    "pattern",
    "n_points",
    "depth_range_m",
    "noise_model",
    "noise_range_px",
    "cant_deg",
    "image_rotation_deg",
)


def _batch():
    """The calibration core's batched DLT and decompositions."""
    from . import batch

    return batch


# ----------------------------------------------------------------------------- display model
@dataclass(frozen=True)
class Display:
    """The true eye-display geometry of the simulation.

    Defaults: a 1280 x 1024 px display with a 40 deg horizontal field of view (the Kaiser
    ProView 50ST class of OST HMD used in the thesis), square pixels, zero skew, principal
    point at the centre, the eye at the origin looking along +z.

    ``cant_deg`` tilts the display surface about the vertical image axis through the
    principal point and ``image_rotation_deg`` rotates the pixel grid in that surface about the
    principal point (thesis 4.3, 5.7, fig. 5.2): the pixel a world point lands on is
    ``H K [R | -R C] X`` with :meth:`homography` ``H``; ``H = I`` for the ideal pinhole.
    """

    width_px: int = 1280
    height_px: int = 1024
    hfov_deg: float = 40.0
    eye_m: tuple = (0.0, 0.0, 0.0)
    rotation_deg: tuple = (0.0, 0.0, 0.0)  #: eye orientation, extrinsic xyz Euler angles
    cant_deg: float = 0.0
    image_rotation_deg: float = 0.0

    @property
    def f_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    def K(self) -> np.ndarray:
        f = self.f_px
        return np.array(
            [[f, 0.0, self.width_px / 2.0], [0.0, f, self.height_px / 2.0], [0.0, 0.0, 1.0]]
        )

    def R(self) -> np.ndarray:
        return _rotation(tuple(float(a) for a in self.rotation_deg)).copy()

    def C(self) -> np.ndarray:
        return np.asarray(self.eye_m, dtype=float)

    def P(self) -> np.ndarray:
        """The nominal (ideal pinhole) camera matrix ``K [R | -R C]``."""
        R = self.R()
        return self.K() @ np.hstack([R, (-R @ self.C())[:, None]])

    def is_pinhole(self) -> bool:
        return self.cant_deg == 0.0 and self.image_rotation_deg == 0.0

    def homography(self) -> np.ndarray:
        """Homography from the ideal image plane (px) to the display's pixels.

        The display plane passes through the principal point ``o = (0, 0, f)`` (eye frame,
        units of px) with normal ``n = R_y(cant) e_z`` and pixel axes ``a1 = R_z R_y e_x``,
        ``a2 = R_z R_y e_y`` (``R_z`` the in-plane rotation). The ray ``d = K^{-1} x`` meets it
        at ``lambda d`` with ``lambda = (n . o) / (n . d)``; its pixel coordinates are
        ``a_i . (lambda d - o) + c_i``, i.e. ``H = T(c) [f n_z a_1 - (a_1 . o) n ;
        f n_z a_2 - (a_2 . o) n ; n] K^{-1}`` up to scale. ``H = I`` exactly for the pinhole.
        """
        if self.is_pinhole():
            return np.eye(3)
        th, ph = math.radians(self.cant_deg), math.radians(self.image_rotation_deg)
        Ry = np.array(
            [[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]]
        )
        Rz = np.array(
            [[math.cos(ph), -math.sin(ph), 0], [math.sin(ph), math.cos(ph), 0], [0, 0, 1]]
        )
        f = self.f_px
        o = np.array([0.0, 0.0, f])
        n = Ry @ np.array([0.0, 0.0, 1.0])
        a1 = Rz @ Ry @ np.array([1.0, 0.0, 0.0])
        a2 = Rz @ Ry @ np.array([0.0, 1.0, 0.0])
        # homogeneous: x_i = (n.o) a_i.d / (n.d) - a_i.o  ->  rows (n.o) a_i - (a_i.o) n ; n
        no = n @ o
        Hp = np.vstack([no * a1 - (a1 @ o) * n, no * a2 - (a2 @ o) * n, n])
        T = np.array([[1.0, 0, self.width_px / 2.0], [0, 1.0, self.height_px / 2.0], [0, 0, 1.0]])
        H = T @ Hp @ np.linalg.inv(self.K())
        return H / H[2, 2]


@functools.lru_cache(maxsize=64)
def _rotation(rotation_deg: tuple) -> np.ndarray:
    if all(a == 0 and math.copysign(1.0, a) > 0 for a in rotation_deg):
        return np.eye(3)  # scipy's matrix of the zero rotation is the identity, to the bit
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", rotation_deg, degrees=True).as_matrix()


def _apply_h(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    h = x @ H[:2, :2].T + H[:2, 2]
    w = x @ H[2, :2] + H[2, 2]
    return h / w[..., None]


def homography_2d(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Normalised DLT of a 2-D homography ``dst ~ H src`` from >= 4 point pairs (batched).

    Hartley & Zisserman, *Multiple View Geometry*, alg. 4.2: both point sets are conditioned
    (centroid to origin, mean distance sqrt(2)), ``A h = 0`` with two rows per pair is solved
    by the right singular vector of the smallest singular value, and the conditioning undone.
    Used for the remedy of thesis 7.3.1 (estimating the display homography separately).
    """
    from .normalize import apply_homography, normalization_transform

    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    Ts, Td = normalization_transform(src), normalization_transform(dst)
    s, d = apply_homography(Ts, src), apply_homography(Td, dst)
    x, y = s[..., 0], s[..., 1]
    u, v = d[..., 0], d[..., 1]
    z, o = np.zeros_like(x), np.ones_like(x)
    r1 = np.stack([-x, -y, -o, z, z, z, u * x, u * y, u], axis=-1)
    r2 = np.stack([z, z, z, -x, -y, -o, v * x, v * y, v], axis=-1)
    A = np.concatenate([r1, r2], axis=-2)
    # the reduced SVD: its right singular vectors are those of the full one, to the bit
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    Hn = vt[..., -1, :].reshape(A.shape[:-2] + (3, 3))
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[..., 2:3, 2:3]


# ----------------------------------------------------------------------------- noise
def noise_offsets(
    rng: np.random.Generator, shape: tuple, range_px: float, model: str = "normal"
) -> np.ndarray:
    """Alignment-noise offsets ``(*shape, 2)`` px: uniform direction, magnitude by ``model``
    (thesis 6.5.2): ``normal`` ``N(0, range/3)``, ``rectangular`` ``U(0, range)``, ``fixed``
    ``range``. The direction is drawn first, then the magnitude, for every model."""
    du, dv = noise_offset_coordinates(rng, shape, range_px, model)
    return np.stack([du, dv], axis=-1)


def noise_offset_coordinates(
    rng: np.random.Generator, shape: tuple, range_px: float, model: str = "normal"
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`noise_offsets` as two arrays ``shape``: the offsets along u and along v (the
    same draws and numbers, ``cos(a) m`` and ``sin(a) m``)."""
    a = rng.uniform(0.0, 2.0 * np.pi, shape)
    if model == "normal":
        m = normal_variates(rng, 0.0, range_px / 3.0, shape)
    elif model == "rectangular":
        m = rng.uniform(0.0, range_px, shape)
    elif model == "fixed":
        m = np.full(shape, float(range_px))
    else:
        raise InputError(
            f"expected one of {', '.join(NOISE_MODELS)}, got {model!r}", key="noise_model"
        )
    du = np.cos(a)
    du *= m
    dv = np.sin(a, out=a)
    dv *= m
    return du, dv


def noise_sd_px(range_px: float, model: str) -> float:
    """The noise level in px as the thesis states it (6.5.2): for ``normal`` the SD of the
    offset magnitude, ``range / 3``; for ``rectangular`` the RMS of ``U(0, range)``,
    ``range / sqrt(3)``; for ``fixed`` the magnitude itself."""
    return {
        "normal": range_px / 3.0,
        "rectangular": range_px / math.sqrt(3.0),
        "fixed": float(range_px),
    }[model]


# ----------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class Cell:
    """One condition of the grid."""

    pattern: str
    n_points: int
    depth_range_m: float
    noise_model: str
    noise_range_px: float
    cant_deg: float = 0.0
    image_rotation_deg: float = 0.0

    def spawn_key(self) -> tuple:
        """Integers identifying the cell's random draws (display model excluded)."""
        return (
            PATTERNS.index(self.pattern),
            int(self.n_points),
            int(round(self.depth_range_m * 1e6)),
            NOISE_MODELS.index(self.noise_model),
            int(round(self.noise_range_px * 1e6)),
        )


@dataclass(frozen=True)
class MonteCarloGrid:
    """The crossed conditions of a Monte Carlo study and its fixed settings.

    Parameters
    ----------
    points, depths_m, noise_px : sequences
        Number of correspondence points, depth range (m) and noise range (px) levels.
    patterns, noise_models : sequences
        From :data:`pipeline.calibration.patterns.PATTERNS` and :data:`NOISE_MODELS`.
    cant_deg, image_rotation_deg : sequences
        Display-model levels (0 = ideal pinhole).
    iterations : int
        Calibrations per cell (thesis: 1000).
    seed : int
        Root of every cell's ``SeedSequence``.
    near_m : float
        Distance of the nearest point plane from the eye; points lie in
        ``[near_m, near_m + depth_range_m]``.
    condition_numbers : bool
        Compute the condition numbers of the design matrix (an SVD per calibration, the
        costliest step; NaN when off).
    remedy : bool
        Also decompose ``H_est^{-1} P``, with ``H_est`` a display homography estimated from a
        3 x 3 grid of display points aligned with the same noise (thesis 7.3.1).
    """

    points: tuple = PAPER_V_POINTS
    depths_m: tuple = PAPER_V_DEPTHS_M
    noise_px: tuple = PAPER_V_NOISE_PX
    patterns: tuple = ("Random",)
    noise_models: tuple = ("normal",)
    cant_deg: tuple = (0.0,)
    image_rotation_deg: tuple = (0.0,)
    iterations: int = 1000
    seed: int = 20090601
    near_m: float = 0.5
    margin: float = 0.1
    depth_jitter_m: float = TRANSLATIONAL_AIMING_SD_M
    display: Display = field(default_factory=Display)
    remedy: bool = False
    normalize: str = "isotropic"
    condition_numbers: bool = True

    def __post_init__(self):
        for name in (
            "points",
            "depths_m",
            "noise_px",
            "patterns",
            "noise_models",
            "cant_deg",
            "image_rotation_deg",
        ):
            v = getattr(self, name)
            if isinstance(v, (str, int, float)):
                v = (v,)
            object.__setattr__(self, name, tuple(v))
        for p in self.patterns:
            if p not in PATTERNS:
                raise InputError(
                    f"expected one of {', '.join(PATTERNS)}, got {p!r}", key="montecarlo.patterns"
                )
        for m in self.noise_models:
            if m not in NOISE_MODELS:
                raise InputError(
                    f"expected one of {', '.join(NOISE_MODELS)}, got {m!r}",
                    key="montecarlo.noise_models",
                )
        for n in self.points:
            if int(n) < 6:
                raise InputError(
                    f"the DLT needs at least 6 points, got {n}", key="montecarlo.points"
                )
        if int(self.iterations) < 2:
            raise InputError(
                f"expected iterations >= 2, got {self.iterations}", key="montecarlo.iterations"
            )
        if any(d < 0 for d in self.depths_m) or any(s < 0 for s in self.noise_px):
            raise InputError(
                "depth ranges and noise ranges must be >= 0", key="montecarlo.depths_m"
            )

    def cells(self) -> list[Cell]:
        """Every cell, in a fixed order (pattern, points, depth, model, noise, cant, rot)."""
        return [
            Cell(p, int(n), float(d), m, float(s), float(c), float(r))
            for p, n, d, m, s, c, r in itertools.product(
                self.patterns,
                self.points,
                self.depths_m,
                self.noise_models,
                self.noise_px,
                self.cant_deg,
                self.image_rotation_deg,
            )
        ]

    def parameters(self) -> dict:
        d = asdict(self)
        d["display"] = asdict(self.display)
        return d

    @classmethod
    def from_params(cls, params: dict) -> MonteCarloGrid:
        """From a ``[montecarlo]`` table or an ``[[analysis]]`` table (unknown keys ignored)."""
        known = {f for f in cls.__dataclass_fields__}
        kw = {k: v for k, v in params.items() if k in known and k != "display"}
        if "display" in params:
            disp: dict[str, Any] = {
                k: (tuple(v) if isinstance(v, list) else v) for k, v in params["display"].items()
            }
            kw["display"] = Display(**disp)
        for k in list(kw):
            if isinstance(kw[k], list):
                kw[k] = tuple(kw[k])
        return cls(**kw)


# ----------------------------------------------------------------------------- one chunk
def _cell_display(grid: MonteCarloGrid, cell: Cell) -> Display:
    return replace(grid.display, cant_deg=cell.cant_deg, image_rotation_deg=cell.image_rotation_deg)


def _cell_rng(grid: MonteCarloGrid, cell: Cell) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(grid.seed, spawn_key=cell.spawn_key()))


def _variates_key(grid: MonteCarloGrid, cell: Cell) -> tuple:
    """Everything :func:`_cell_variates` depends on (the nearest depth and the field of view
    are not among it)."""
    d = grid.display
    return (
        int(grid.seed),
        cell.spawn_key(),
        int(grid.iterations),
        cell.pattern,
        int(cell.n_points),
        float(cell.noise_range_px),
        cell.noise_model,
        float(d.width_px),
        float(d.height_px),
        float(grid.margin),
        float(grid.depth_jitter_m),
    )


def _cell_variates(grid: MonteCarloGrid, cell: Cell, rng: np.random.Generator):
    """A cell's draws that do not depend on the depths or the field of view: screen
    positions, depth variates and alignment-noise offsets, in the order drawn."""
    d = grid.display
    B = int(grid.iterations)
    uv, w = draw_constellation_variates(
        cell.pattern, cell.n_points, B, rng, d.width_px, d.height_px, grid.margin,
        grid.depth_jitter_m,
    )  # fmt: skip
    noise = noise_offsets(rng, (B, cell.n_points), cell.noise_range_px, cell.noise_model)
    return uv, w, noise


def _simulate_inputs(grid: MonteCarloGrid, cell: Cell, variates: dict | None = None):
    """Noisy correspondences of one cell: world (B, N, 3), image (B, N, 2), and for the
    remedy the estimated display homography (B, 3, 3) or None.

    ``variates``: a memo of the cells' draws (:func:`_cell_variates`) shared by grids that
    differ only in the nearest depth or the display's field of view (without the remedy, whose
    homography draws follow them); the draws depend on the seed and the cell, not on those,
    so the inputs are the same numbers as drawn afresh.
    """
    rng = _cell_rng(grid, cell)
    d = grid.display
    B = int(grid.iterations)
    if variates is not None and not grid.remedy:
        key = _variates_key(grid, cell)
        if key not in variates:
            variates[key] = _cell_variates(grid, cell, rng)
        uv, w, noise = variates[key]
    else:
        uv, w, noise = _cell_variates(grid, cell, rng)
    z = constellation_depths(cell.pattern, cell.n_points, w, grid.near_m, cell.depth_range_m)
    X = _points_world(uv, z, d)
    disp = _cell_display(grid, cell)
    H = disp.homography()
    x = uv if disp.is_pinhole() else _apply_h(H, uv)
    x = x + noise
    Hest = None
    if grid.remedy:
        # a 3x3 grid of display pixels, each seen on the ideal image plane with alignment noise
        from .patterns import crosshair_grid

        g = crosshair_grid(3, d.width_px, d.height_px, grid.margin)
        ideal = _apply_h(np.linalg.inv(H), g) if not disp.is_pinhole() else g
        ideal = np.broadcast_to(ideal, (B,) + g.shape) + noise_offsets(
            rng, (B, g.shape[0]), cell.noise_range_px, cell.noise_model
        )
        Hest = homography_2d(ideal, np.broadcast_to(g, ideal.shape))
    return X, x, Hest


def _coordinate_variates(grid: MonteCarloGrid, cell: Cell, rng: np.random.Generator):
    """:func:`_cell_variates` coordinate-first: ``u, v`` px, the depth variate and the
    noise offsets along u and v, each (B, N) (the same draws in the same order).

    A cell without noise (range 0) draws no offsets and gives None for both: every model's
    magnitude is then +0, so each offset is a signed zero and ``u + du`` is ``u`` to the bit
    (for every ``u`` but -0, which no screen position is); the offsets are the last draws of
    the cell's own stream (this path has no remedy), so no other draw moves (dlt-sensitivity's
    48 noise-free cells: 0.27 s of draws, cos and sin)."""
    d = grid.display
    B = int(grid.iterations)
    u, v, w = draw_constellation_coordinates(
        cell.pattern, cell.n_points, B, rng, d.width_px, d.height_px, grid.margin,
        grid.depth_jitter_m,
    )  # fmt: skip
    if float(cell.noise_range_px) == 0.0 and cell.noise_model in NOISE_MODELS:
        return u, v, w, None, None
    du, dv = noise_offset_coordinates(
        rng, (B, cell.n_points), cell.noise_range_px, cell.noise_model
    )
    return u, v, w, du, dv


def _eye_frame_pinhole(grid: MonteCarloGrid, cell: Cell) -> bool:
    """The cell's display is the ideal pinhole with the eye at the world origin looking
    along +z, and there is no remedy: the inputs are computed coordinate-first directly."""
    d = grid.display
    return (
        not grid.remedy
        and _cell_display(grid, cell).is_pinhole()
        and np.array_equal(d.R(), np.eye(3))
        and not np.any(d.C() != 0)
    )


def _simulate_into(
    grid: MonteCarloGrid,
    cell: Cell,
    world: np.ndarray,
    image: np.ndarray,
    variates: dict | None = None,
):
    """:func:`_simulate_inputs` written coordinate-first into ``world`` (3, B, N) and
    ``image`` (2, B, N): the same numbers. Returns the remedy's estimated display homography
    (B, 3, 3) or None.

    The ideal pinhole in the eye frame (every cell of the Paper V grids) is computed by the
    same operations on each coordinate, without interleaved (B, N, 2|3) arrays; any other
    display or the remedy goes through :func:`_simulate_inputs`."""
    if not _eye_frame_pinhole(grid, cell):
        X, x, H = _simulate_inputs(grid, cell, variates)
        world[...] = np.moveaxis(X, -1, 0)
        image[...] = np.moveaxis(x, -1, 0)
        return H
    rng = _cell_rng(grid, cell)
    if variates is not None:
        key = _variates_key(grid, cell) + ("coordinates",)
        if key not in variates:
            variates[key] = _coordinate_variates(grid, cell, rng)
        u, v, w, du, dv = variates[key]
    else:
        u, v, w, du, dv = _coordinate_variates(grid, cell, rng)
    z = constellation_depths(cell.pattern, cell.n_points, w, grid.near_m, cell.depth_range_m)
    eye_points_into(u, v, z, grid.display.K(), world)
    if du is None:  # no noise (see _coordinate_variates)
        image[0] = u
        image[1] = v
    else:
        np.add(u, du, out=image[0])
        np.add(v, dv, out=image[1])
    return None


def _points_world(uv, z, d: Display):
    from .patterns import points_from_screen

    return points_from_screen(uv, z, d.K(), d.R(), d.C())


def _decomposition_values(
    P: np.ndarray, method: str, R_true: np.ndarray, C_true: np.ndarray
) -> np.ndarray:
    """(B, len(PARAMETERS)) from the calibration core's ``decompose_batch``."""
    dec = _batch().decompose_batch(P, method=method, full=False)
    C = np.asarray(dec["C"], float)
    e_mm = 1000.0 * ((C - C_true) @ R_true.T)
    eul = np.asarray(dec["euler_deg"], float)
    return np.column_stack(
        [
            dec["fx"],
            dec["fy"],
            dec["skew"],
            dec["cx"],
            dec["cy"],
            eul[:, 0],
            eul[:, 1],
            eul[:, 2],
            e_mm[:, 0],
            e_mm[:, 1],
            e_mm[:, 2],
        ]
    )


def decompositions_for(grid: MonteCarloGrid) -> tuple:
    return DECOMPOSITIONS + (
        tuple(m + REMEDY_SUFFIX for m in DECOMPOSITIONS) if grid.remedy else ()
    )


def run_chunk(grid: MonteCarloGrid, cells: list) -> dict:
    """Simulate cells that share a number of points with one batched DLT.

    Returns ``{"values": (n_cells, n_decomp, B, n_par), "dlt": (n_cells, B, 3)}``.
    """
    b = _batch()
    n = {c.n_points for c in cells}
    if len(n) != 1:
        raise ValueError("a chunk's cells must share the number of points")
    B = int(grid.iterations)
    N = cells[0].n_points
    # the cells' correspondences one after the other, coordinate-first
    world = np.empty((3, len(cells) * B, N))
    image = np.empty((2, len(cells) * B, N))
    Hs = [
        _simulate_into(grid, c, world[:, i * B : (i + 1) * B], image[:, i * B : (i + 1) * B])
        for i, c in enumerate(cells)
    ]
    with np.errstate(all="ignore"):
        P = np.asarray(b.dlt_batch_components(world, image, normalize=grid.normalize))
        if grid.condition_numbers:
            X = np.ascontiguousarray(np.moveaxis(world, 0, -1))
            x = np.ascontiguousarray(np.moveaxis(image, 0, -1))
            cond = np.asarray(b.condition_number_batch(X, x, normalize=grid.normalize))
            cond_u = np.asarray(b.condition_number_batch(X, x, normalize="none"))
        else:
            cond = cond_u = np.full(world.shape[1], np.nan)
        rms = reprojection_rms_components(P, world, image)
        R_true, C_true = grid.display.R(), grid.display.C()
        vals = [_decomposition_values(P, m, R_true, C_true) for m in DECOMPOSITIONS]
        if grid.remedy:
            Hinv = np.linalg.inv(np.concatenate(Hs))
            Pc = Hinv @ P
            vals += [_decomposition_values(Pc, m, R_true, C_true) for m in DECOMPOSITIONS]
    values = np.stack(vals, axis=0).reshape(len(vals), len(cells), B, len(PARAMETERS))
    dlt = np.column_stack([cond, cond_u, rms]).reshape(len(cells), B, 3)
    return {"values": np.ascontiguousarray(values.transpose(1, 0, 2, 3)), "dlt": dlt}


#: cases per block of :func:`reprojection_rms`: its temporaries stay in the cache
_RMS_BLOCK = 256


def cell_values(
    grid: MonteCarloGrid,
    cell: Cell,
    decompositions: tuple = DECOMPOSITIONS,
    variates: dict | None = None,
) -> np.ndarray:
    """Per-iteration parameters ``(len(decompositions), B, len(PARAMETERS))`` of one cell
    without the remedy: the numbers :func:`run_montecarlo` gives for a grid of this one cell
    (the same draws, the same batched DLT of its ``B`` calibrations), computing only the
    decompositions asked for and neither condition numbers nor reprojection errors.

    ``variates``: a memo of draws shared between grids that differ only in the nearest depth
    or the field of view (see :func:`_simulate_inputs`).
    """
    if grid.remedy:
        raise ValueError("cell_values does not compute the remedy; use run_montecarlo")
    B = int(grid.iterations)
    world, image = np.empty((3, B, cell.n_points)), np.empty((2, B, cell.n_points))
    _simulate_into(grid, cell, world, image, variates)
    R_true, C_true = grid.display.R(), grid.display.C()
    with np.errstate(all="ignore"):
        P = np.asarray(_batch().dlt_batch_components(world, image, normalize=grid.normalize))
        return np.stack([_decomposition_values(P, m, R_true, C_true) for m in decompositions])


def reprojection_rms(P: np.ndarray, X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """RMS reprojection error (px) per case, ``sqrt(mean_i ||x_i - pi(P X_i)||^2)``; the same
    numbers as the calibration core's ``reprojection_rms_batch`` by one batched matmul.

    Computed in blocks of :data:`_RMS_BLOCK` cases (each case's numbers do not depend on the
    block it is in)."""
    if X.shape[0] <= _RMS_BLOCK:
        return _reprojection_rms(P, X, x)
    out = np.empty(X.shape[0])
    for s in range(0, X.shape[0], _RMS_BLOCK):
        sl = slice(s, s + _RMS_BLOCK)
        out[sl] = _reprojection_rms(P[sl], X[sl], x[sl])
    return out


def reprojection_rms_components(P: np.ndarray, world: np.ndarray, image: np.ndarray) -> np.ndarray:
    """:func:`reprojection_rms` of points given coordinate-first, ``world`` (3, B, N) and
    ``image`` (2, B, N): the same numbers (the same operations in the same order, into work
    arrays allocated once)."""
    B, N = world.shape[1:]
    out = np.empty(B)
    work = np.empty((4, min(B, _RMS_BLOCK), N))
    for s in range(0, B, _RMS_BLOCK):
        sl = slice(s, s + _RMS_BLOCK)
        n = len(out[sl])
        h0, h1, h2, t = work[:, :n]
        for k, h in enumerate((h0, h1, h2)):
            # X0 p_k0 + X1 p_k1 + X2 p_k2 + p_k3, left to right
            np.multiply(world[0, sl], P[sl, k, 0, None], out=h)
            h += np.multiply(world[1, sl], P[sl, k, 1, None], out=t)
            h += np.multiply(world[2, sl], P[sl, k, 2, None], out=t)
            h += P[sl, k, 3, None]
        np.divide(h0, h2, out=h0)
        h0 -= image[0, sl]
        np.divide(h1, h2, out=h1)
        h1 -= image[1, sl]
        h0 *= h0
        h1 *= h1
        h0 += h1
        np.sqrt(h0.mean(axis=-1), out=out[sl])
    return out


def _reprojection_rms(P: np.ndarray, X: np.ndarray, x: np.ndarray) -> np.ndarray:
    return _rms(P, X[..., 0], X[..., 1], X[..., 2], x[..., 0], x[..., 1])


def _rms(P, X0, X1, X2, x0, x1) -> np.ndarray:
    h = [
        X0 * P[:, k, 0, None] + X1 * P[:, k, 1, None] + X2 * P[:, k, 2, None] + P[:, k, 3, None]
        for k in range(3)
    ]
    du = h[0] / h[2] - x0
    dv = h[1] / h[2] - x1
    return np.sqrt((du * du + dv * dv).mean(axis=-1))


def make_chunks(
    grid: MonteCarloGrid, cells: list, max_points_per_chunk: int = 400_000
) -> list[list[int]]:
    """Cell indices grouped by number of points, at most ``max_points_per_chunk``
    correspondences (iterations x points) per chunk; the grouping depends on the grid only."""
    by_n: dict[int, list[int]] = {}
    for i, c in enumerate(cells):
        by_n.setdefault(c.n_points, []).append(i)
    chunks = []
    for n, idx in by_n.items():
        per = max(1, max_points_per_chunk // (int(grid.iterations) * n))
        for s in range(0, len(idx), per):
            chunks.append(idx[s : s + per])
    return chunks


# ----------------------------------------------------------------------------- result
@dataclass
class MonteCarloResult:
    """Per-iteration values, per-cell summary and the variance-noise fits of one grid."""

    grid: MonteCarloGrid
    cells: list
    values: np.ndarray  #: (n_cells, n_decomp, B, n_par)
    dlt: np.ndarray  #: (n_cells, B, 3)
    truth: dict  #: decomposition -> (n_par,) nominal parameter values
    decompositions: tuple
    _summary: pd.DataFrame | None = None
    #: per-cell statistics of ``values`` and ``dlt`` (:func:`_stats`) computed as the chunks
    #: came in, or None (computed by :func:`summarize_arrays` then)
    _cell_stats: tuple[dict, dict] | None = None

    def cell_frame(self) -> pd.DataFrame:
        rows = [asdict(c) for c in self.cells]
        df = pd.DataFrame(rows, columns=list(CELL_FACTORS))
        df.insert(0, "cell", np.arange(len(self.cells)))
        df["noise_sd_px"] = [noise_sd_px(c.noise_range_px, c.noise_model) for c in self.cells]
        return df

    def iterations(self) -> pd.DataFrame:
        """Tidy per-iteration table: one row per cell x iteration x decomposition, a column per
        parameter (:data:`PARAMETERS`) and per DLT quantity (:data:`DLT_QUANTITIES`)."""
        nc, nd, B, npar = self.values.shape
        cf = self.cell_frame()
        # the text factors as categoricals: a million rows hold codes into a few names (the
        # same values; Parquet stores them dictionary-encoded either way, now without
        # converting a million strings first)
        for col in ("pattern", "noise_model"):
            cf[col] = pd.Categorical(cf[col])
        idx_cell = np.repeat(np.arange(nc), nd * B)
        out = cf.iloc[idx_cell].reset_index(drop=True)
        # codes into the categories, not a million strings to look up
        codes = np.tile(np.repeat(np.arange(nd, dtype=np.int8), B), nc)
        out["decomposition"] = pd.Categorical.from_codes(
            codes, categories=pd.Index([str(m) for m in self.decompositions])
        )
        out["iteration"] = np.tile(np.arange(B), nc * nd)
        flat = self.values.reshape(-1, npar)
        for j, p in enumerate(PARAMETERS):
            out[p] = flat[:, j]
        dl = np.repeat(self.dlt[:, None, :, :], nd, axis=1).reshape(-1, 3)
        for j, q in enumerate(DLT_QUANTITIES):
            out[q] = dl[:, j]
        return out

    def summary(self) -> pd.DataFrame:
        """Per cell, decomposition and parameter: n, n_finite, mean, median, sd, variance,
        IQR (75th - 25th percentile, linear interpolation) and bias (mean - nominal)."""
        if self._summary is None:
            self._summary = summarize_arrays(self)
        return self._summary

    def fits(self) -> pd.DataFrame:
        return variance_noise_fits(self.summary())


#: held while :func:`_stats` silences numpy's RuntimeWarnings: ``warnings.catch_warnings``
#: swaps the interpreter's filters for every thread, so two chunks' statistics computed at
#: once on two threads could restore each other's filters and let a warning through
_WARNINGS_LOCK = threading.Lock()


def _stats(a: np.ndarray, axis: int) -> dict:
    """nan-aware statistics of ``a`` along ``axis`` (at least 2 values along it, as a grid's
    iterations are). numpy's warnings about rows without a finite value, or with one, are
    silenced (those rows have NaN statistics) under :data:`_WARNINGS_LOCK`; all-finite data,
    which raises none, take no lock."""
    import warnings

    a = np.moveaxis(a, axis, -1)
    fin = np.isfinite(a)
    if fin.all():  # fast path, same numbers
        with np.errstate(all="ignore"):
            q25, q50, q75 = percentiles(a)
            var = a.var(axis=-1, ddof=1)
            mean = a.mean(axis=-1)
    else:
        with _WARNINGS_LOCK, np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            a = np.where(fin, a, np.nan)
            # nanpercentile takes every row through a Python loop once any value is NaN; a
            # row without NaN gives np.percentile's numbers there, a row of NaNs NaN
            q25, q50, q75 = q = np.full((3,) + a.shape[:-1], np.nan)
            whole, empty = fin.all(axis=-1), ~fin.any(axis=-1)
            if whole.any():
                q[:, whole] = percentiles(a[whole])
            part = ~(whole | empty)
            if part.any():
                q[:, part] = np.nanpercentile(a[part], [25, 50, 75], axis=-1)
            var = np.nanvar(a, axis=-1, ddof=1)
            mean = np.nanmean(a, axis=-1)
    return {
        "n_finite": fin.sum(axis=-1),
        "mean": mean,
        "median": q50,
        "sd": np.sqrt(var),
        "variance": var,
        "iqr": q75 - q25,
    }


def percentile_of_sorted(srt: np.ndarray, q: float) -> np.ndarray:
    """The ``q``-th percentile along the last axis of ``srt``, already sorted along it: the
    numbers of ``np.percentile(a, q, axis=-1)`` (its default linear method, finite data).

    numpy finds the two order statistics around the virtual index ``(n - 1) q / 100`` by a
    partial sort and interpolates between them (``_lerp``: ``a + (b - a) g``, or
    ``b - (b - a)(1 - g)`` for ``g >= 0.5``); here they are read from one full sort, which is
    faster than three partial ones of the same rows, and interpolated by the same operations.
    """
    i, j, g = percentile_positions(srt.shape[-1], q)
    return percentile_lerp(srt[..., i], srt[..., j], g)


def percentile_positions(n: int, q: float) -> tuple[int, int, float]:
    """The order statistics (0-based positions ``i``, ``j`` of the sorted values, -1 the
    last) between which numpy's linear ``q``-th percentile of ``n`` values lies, and the
    fraction ``g`` of the way from the one to the other."""
    v = (n - 1) * (q / 100.0)
    if v >= n - 1:
        i = j = -1
    elif v < 0:
        i = j = 0
    else:
        i = int(math.floor(v))
        j = i + 1
    return i, j, v - i


def percentile_lerp(lo, hi, g: float):
    """numpy's ``_lerp`` of the two order statistics: ``lo + (hi - lo) g``, or
    ``hi - (hi - lo)(1 - g)`` for ``g >= 0.5``."""
    d = hi - lo
    return hi - d * (1 - g) if g >= 0.5 else lo + d * g


def percentiles(a: np.ndarray, q=(25.0, 50.0, 75.0)) -> np.ndarray:
    """``np.percentile(a, q, axis=-1)`` of finite ``a`` (``q`` a sequence), by one sort per row.

    Rows holding a zero go through ``np.percentile`` itself: ``-0.0`` and ``0.0`` compare
    equal, so which of them a sort and a partial sort put at an order statistic can differ.
    """
    srt = np.sort(a, axis=-1)
    out = np.stack([percentile_of_sorted(srt, float(p)) for p in q])
    zero = (a == 0).any(axis=-1)
    if zero.any():
        out[:, zero] = np.percentile(a[zero], list(q), axis=-1)
    return out


def summarize_arrays(res: MonteCarloResult) -> pd.DataFrame:
    nc, nd, B, npar = res.values.shape
    if res._cell_stats is not None:
        s, d = res._cell_stats
    else:
        s = _stats(res.values, axis=2)  # (nc, nd, npar)
        d = _stats(res.dlt, axis=1)  # (nc, 3)
    cf = res.cell_frame()
    frames = []
    truth = np.stack([res.truth[m] for m in res.decompositions])  # (nd, npar)
    ci, di, pi = np.meshgrid(np.arange(nc), np.arange(nd), np.arange(npar), indexing="ij")
    f = cf.iloc[ci.ravel()].reset_index(drop=True)
    f["decomposition"] = np.array(res.decompositions)[di.ravel()]
    f["parameter"] = np.array(PARAMETERS)[pi.ravel()]
    f["n"] = B
    for k, v in s.items():
        f[k] = v.ravel()
    f["nominal"] = truth[di.ravel(), pi.ravel()]
    f["bias"] = f["mean"] - f["nominal"]
    frames.append(f)
    cj, qi = np.meshgrid(np.arange(nc), np.arange(3), indexing="ij")
    g = cf.iloc[cj.ravel()].reset_index(drop=True)
    g["decomposition"] = "dlt"
    g["parameter"] = np.array(DLT_QUANTITIES)[qi.ravel()]
    g["n"] = B
    for k, v in d.items():
        g[k] = v.ravel()
    g["nominal"] = np.nan
    g["bias"] = np.nan
    frames.append(g)
    out = pd.concat(frames, ignore_index=True)
    out["n_finite"] = out["n_finite"].astype("int64")
    return out


def summarize_iterations(it: pd.DataFrame) -> pd.DataFrame:
    """Per-cell statistics computed from a tidy per-iteration table (the same numbers as
    :meth:`MonteCarloResult.summary`, by pandas group-by; used on tables read back)."""
    keys = ["cell", *CELL_FACTORS, "noise_sd_px", "decomposition"]
    it = it.assign(decomposition=it["decomposition"].astype(str))
    long = it.melt(
        id_vars=keys + ["iteration"],
        value_vars=list(PARAMETERS),
        var_name="parameter",
        value_name="value",
    )
    g = long.groupby(keys + ["parameter"], observed=True, sort=False)["value"]
    out = pd.DataFrame(
        {
            "n": g.size(),
            "n_finite": g.count(),
            "mean": g.mean(),
            "median": g.median(),
            "sd": g.std(ddof=1),
            "variance": g.var(ddof=1),
            "iqr": g.quantile(0.75) - g.quantile(0.25),
        }
    )
    return out.reset_index()


def variance_noise_fits(summary: pd.DataFrame) -> pd.DataFrame:
    """Least-squares lines of parameter variance against noise, per series.

    A series is one pattern x points x depth range x noise model x display model x
    decomposition x parameter across the noise levels. Two fits are reported:
    ``variance = a + b * noise_sd_px**2`` (first-order propagation predicts variance
    proportional to the noise *variance*, Hartley & Zisserman sec. 5.2) with ``r2``, and the
    literal ``variance = a + b * noise_sd_px`` with ``r2_vs_sd`` (thesis 6.5.2, 7.1.3:
    "variance ... increases linearly as a function of alignment noise"). ``r2`` is the squared
    Pearson correlation, as ``scipy.stats.linregress`` reports it.
    """
    keys = list(_FIT_KEYS)
    cols = keys + ["n_levels", "intercept", "slope_per_px2", "r2", "slope_per_px", "r2_vs_sd"]
    if summary.empty:
        return pd.DataFrame([], columns=cols)
    gid = summary.groupby(keys, sort=False, observed=True).ngroup().to_numpy()
    s_all = summary["noise_sd_px"].to_numpy(float)
    y_all = summary["variance"].to_numpy(float)
    # rows of each series (in order of first appearance, as the group-by iterates), sorted by
    # noise SD within the series
    order = np.lexsort((s_all, gid))
    counts = np.bincount(gid)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    first = order[starts]  # each series' row with the smallest noise SD
    key_rows = list(summary[keys].iloc[np.sort(first)].itertuples(index=False, name=None))
    key_of = dict(zip(gid[np.sort(first)], key_rows))
    fitted: dict[int, tuple] = {}
    # series whose noise levels are distinct and whose variances are all finite, grouped by
    # their number of levels: one array operation per group of series (each row reduced as
    # the single series is, so the same numbers)
    for L in np.unique(counts):
        gs = np.flatnonzero(counts == L)
        idx = order[starts[gs, None] + np.arange(L)]  # (series, L)
        S, Y = s_all[idx], y_all[idx]
        fast = np.isfinite(Y).all(axis=1) & (np.diff(S, axis=1) > 0).all(axis=1) & (L >= 3)
        if fast.any():
            Sf, Yf = np.ascontiguousarray(S[fast]), np.ascontiguousarray(Y[fast])
            ok = np.ptp(Sf, axis=1) != 0
            a, b, r2 = _lines(Sf**2, Yf)
            _, b1, r21 = _lines(Sf, Yf)
            for j, g in enumerate(gs[fast]):
                if ok[j]:
                    fitted[g] = (int(L), a[j], b[j], r2[j], b1[j], r21[j])
        for g, row in zip(gs[~fast], idx[~fast]):
            f = _fit_series(s_all[np.sort(row)], y_all[np.sort(row)])
            if f is not None:
                fitted[g] = f
    rows = [
        dict(zip(keys, key_of[g])) | dict(zip(cols[len(keys) :], fitted[g]))
        for g in range(len(counts))
        if g in fitted
    ]
    return pd.DataFrame(rows, columns=cols)


#: the factors that make one series of :func:`variance_noise_fits`
_FIT_KEYS = (
    "pattern",
    "n_points",
    "depth_range_m",
    "noise_model",
    "cant_deg",
    "image_rotation_deg",
    "decomposition",
    "parameter",
)


def _fit_series(s, y):
    """One series' two fits (rows in table order, sorted here as ``sort_values`` sorts them),
    for series with tied noise levels or non-finite variances; None with too few levels."""
    o = np.argsort(s, kind="quicksort")
    s, y = s[o], y[o]
    ok = np.isfinite(y)
    if ok.sum() < 3 or np.ptp(s[ok]) == 0:
        return None
    a, b, r2 = _line(s[ok] ** 2, y[ok])
    _, b1, r21 = _line(s[ok], y[ok])
    return int(ok.sum()), a, b, r2, b1, r21


def _lines(x, y):
    """:func:`_line` of each row of ``x`` and ``y`` (series, levels); every row reduced
    along the contiguous last axis, as a single series is."""
    xm = x.mean(axis=1)
    ym = y.mean(axis=1)
    dx = x - xm[:, None]
    dy = y - ym[:, None]
    sxx = (dx**2).sum(axis=1)
    sxy = (dx * dy).sum(axis=1)
    syy = (dy**2).sum(axis=1)
    b = sxy / sxx
    with np.errstate(all="ignore"):
        r2 = np.where(syy > 0, (sxy * sxy) / (sxx * syy), np.nan)
    return ym - b * xm, b, r2


def _line(x, y):
    xm, ym = x.mean(), y.mean()
    sxx = ((x - xm) ** 2).sum()
    sxy = ((x - xm) * (y - ym)).sum()
    syy = ((y - ym) ** 2).sum()
    b = sxy / sxx
    r2 = (sxy * sxy) / (sxx * syy) if syy > 0 else float("nan")
    return ym - b * xm, b, r2


# ----------------------------------------------------------------------------- runner
def _nominal(grid: MonteCarloGrid, decomps: tuple) -> dict:
    """Nominal parameters: both decompositions of the ideal pinhole P of the display."""
    P = grid.display.P()[None]
    R, C = grid.display.R(), grid.display.C()
    out = {}
    for m in decomps:
        base = m.replace(REMEDY_SUFFIX, "")
        out[m] = _decomposition_values(P, base, R, C)[0]
    return out


def run_montecarlo(
    grid: MonteCarloGrid,
    scheduler: str | None = None,
    workers: int | None = None,
    show_progress: bool = True,
    client=None,
    max_points_per_chunk: int = 400_000,
    threads: int | None = None,
) -> MonteCarloResult:
    """Simulate every cell of ``grid``.

    Parameters
    ----------
    grid : MonteCarloGrid
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler; default ``$DASK_SCHEDULER_ADDRESS``.
    workers : int, optional
        Start a ``LocalCluster`` with this many single-threaded worker processes.
    show_progress : bool
        Progress bar over cells (quiet off a terminal).
    client : distributed.Client, optional
        Run on an existing client (e.g. from :func:`dask_client_for`).
    max_points_per_chunk : int
        Correspondences (iterations x points) per batched DLT call.
    threads : int, optional
        In-process: chunks run on this many threads (numpy releases the GIL in its array
        loops); default :func:`pipeline.alongside.stage_threads` (1 in a worker of a run that
        keeps every CPU busy). The values do not depend on it.

    Returns
    -------
    MonteCarloResult
        Identical values whichever way the chunks were executed.
    """
    cells = grid.cells()
    chunks = make_chunks(grid, cells, max_points_per_chunk)
    decomps = decompositions_for(grid)
    B, nd, npar = int(grid.iterations), len(decomps), len(PARAMETERS)
    values = np.empty((len(cells), nd, B, npar))
    dlt = np.empty((len(cells), B, 3))
    if client is None and not workers:
        scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    bar = progress(
        total=len(cells),
        desc="Monte Carlo cells",
        unit="cell",
        **({} if show_progress else {"disable": True}),
    )

    def store(ci, out):
        for j, i in enumerate(chunks[ci]):
            values[i] = out["values"][j]
            dlt[i] = out["dlt"][j]
        bar.update(len(chunks[ci]))

    cell_stats = None
    try:
        if client is not None:
            _run_on_client(client, grid, cells, chunks, store)
        elif scheduler or workers:
            from distributed import Client

            cluster = None
            if scheduler:
                log.info(f"Monte Carlo on the dask scheduler at {scheduler}")
                cl = Client(scheduler)
            else:
                assert workers is not None  # the branch runs when scheduler or workers is set
                cl, cluster = dask_client_for(int(workers))
            try:
                _run_on_client(cl, grid, cells, chunks, store)
            finally:
                cl.close()
                if cluster is not None:
                    cluster.close()
        else:
            nt = threads if threads is not None else stage_threads()
            if nt <= 1:
                for ci, ch in enumerate(chunks):
                    store(ci, run_chunk(grid, [cells[i] for i in ch]))
            else:
                from concurrent.futures import ThreadPoolExecutor

                def chunk_and_stats(ch):
                    out = run_chunk(grid, [cells[i] for i in ch])
                    return out, _chunk_stats(out)

                with ThreadPoolExecutor(nt) as ex:
                    outs = ex.map(chunk_and_stats, chunks)
                    parts = []
                    for ci, (out, st) in enumerate(outs):
                        store(ci, out)
                        parts.append(st)
                cell_stats = _join_chunk_stats(parts, chunks, len(cells))
    finally:
        bar.close()
    return MonteCarloResult(
        grid=grid,
        cells=cells,
        values=values,
        dlt=dlt,
        truth=_nominal(grid, decomps),
        decompositions=decomps,
        _cell_stats=cell_stats,
    )


def _chunk_stats(out: dict) -> tuple | None:
    """:func:`_stats` of one chunk's values and DLT quantities with the route they took, or
    None when a value or a reprojection error is not finite.

    Each cell's statistics are computed along its own iterations, so they are the numbers
    :func:`summarize_arrays` gets from the whole grid when every chunk took the same route
    of :func:`_stats`: all values finite, and the condition numbers finite in every chunk or
    NaN (not computed) in every chunk. Otherwise (a NaN among the values of some chunk: the
    nan-aware route for every row of the grid) the grid is summarised as a whole."""
    v, d = out["values"], out["dlt"]
    if not np.isfinite(v).all() or not np.isfinite(d[..., 2]).all():
        return None
    cond = d[..., :2]
    route = "finite" if np.isfinite(cond).all() else "nan" if np.isnan(cond).all() else None
    if route is None:
        return None
    return _stats(v, axis=2), _stats(d, axis=1), route


def _join_chunk_stats(parts: list, chunks: list, n_cells: int) -> tuple[dict, dict] | None:
    """The chunks' statistics in cell order (None if any chunk has none, or the chunks took
    different routes of :func:`_stats`)."""
    if not parts or any(p is None for p in parts) or len({p[2] for p in parts}) != 1:
        return None
    order = np.concatenate([np.asarray(ch, dtype=np.intp) for ch in chunks])
    if len(order) != n_cells:
        return None
    out = []
    for k in range(2):
        joined = {}
        for key in parts[0][k]:
            arr = np.concatenate([p[k][key] for p in parts])
            res = np.empty_like(arr)
            res[order] = arr
            joined[key] = res
        out.append(joined)
    return out[0], out[1]


def _run_on_client(client, grid, cells, chunks, store):
    from distributed import as_completed

    futs = [client.submit(run_chunk, grid, [cells[i] for i in ch], pure=False) for ch in chunks]
    index = {f.key: ci for ci, f in enumerate(futs)}
    for fut in as_completed(futs):
        store(index[fut.key], fut.result())  # raises the worker's exception, if any
        fut.release()


def dask_client_for(workers: int, processes: bool = True):
    """A ``LocalCluster`` of ``workers`` single-threaded workers (processes, or threads with
    ``processes=False``) and its client; the caller closes both."""
    import dask
    from distributed import Client, LocalCluster

    # distributed's nanny sets MALLOC_TRIM_THRESHOLD_=64 KiB in its workers, which switches
    # off glibc's adaptive mmap threshold: every large numpy temporary is then mmap'ed and
    # page-faulted afresh. Thresholds of 1 GiB keep the workers' allocator like the parent's.
    env = {"MALLOC_TRIM_THRESHOLD_": str(1 << 30), "MALLOC_MMAP_THRESHOLD_": str(1 << 30)}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
        cluster = LocalCluster(
            n_workers=int(workers),
            threads_per_worker=1,
            processes=processes,
            dashboard_address=":0",
        )
    return Client(cluster), cluster
