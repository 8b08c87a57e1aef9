"""Calibration design: the point constellation that minimises the predicted eyepoint variance
(thesis 7.3.3).

The thesis closes Paper VI's finding (Magic beats Sequential) with an open question: "it is
possible that there is an optimal correspondence point constellation with which a minimal
amount of points can be acquired while still achieving optimal calibration quality" (7.3.3).
This planner answers it for a given display, workspace, number of points and alignment noise,
before any subject is recruited.

A constellation is the ``k x k`` crosshair grid of SPAAM (:mod:`.patterns`) with one depth per
crosshair in ``[near_m, near_m + range_m]``. Its eyepoint covariance is predicted to first
order (thesis 5.1.2; Hartley & Zisserman sec. 5.2): with ``x`` the 2N image coordinates and
``C(x) = -M^{-1} p_4`` the eyepoint of the normalised DLT of ``(X, x)``,

    Sigma_C = sigma^2 J J^T,    J = dC/dx (3 x 2N, central differences),

for independent image noise of SD ``sigma`` px per axis. The depths are optimised (L-BFGS-B
within the workspace bounds, from the Magic, Sequential and random starts) for the smallest
``trace(Sigma_C)``. Every depth actually reached varies by the user's translational
head-aiming precision (16 mm, thesis 7.1.1), so each constellation is evaluated as the mean
prediction over seeded depth-jitter draws, and checked by Monte Carlo with the noise model of
Paper V (uniform direction, normal magnitude: per-axis SD ``sigma`` when the magnitude SD is
``sigma sqrt(2)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..lazy import module

if TYPE_CHECKING:
    from scipy import optimize
else:
    optimize = module("scipy.optimize", __name__, "optimize")  # imported on first use

from ..errors import InputError
from .montecarlo import Display, noise_offsets
from .patterns import (
    TRANSLATIONAL_AIMING_SD_M,
    crosshair_grid,
    normal_variates,
    pattern_depth_levels,
    points_from_screen,
)

__all__ = ["predicted_eyepoint_covariance", "design_calibration", "DesignResult"]


def _eyepoints(P: np.ndarray) -> np.ndarray:
    M = P[..., :3]
    return -np.linalg.solve(M, P[..., 3:4])[..., 0]


def predicted_eyepoint_covariance(
    points_3d: np.ndarray, points_2d: np.ndarray, sigma_px: float, step_px: float = 1e-3
) -> np.ndarray:
    """First-order eyepoint covariance (m^2) of the normalised DLT, batched.

    Parameters
    ----------
    points_3d : (B, N, 3) world points (m); points_2d : (B, N, 2) their exact pixels.
    sigma_px : image noise SD per axis (px), independent across points and axes.

    Returns
    -------
    (B, 3, 3) ``sigma^2 J J^T`` with ``J = dC/dx`` by central differences of step
    ``step_px`` (the eyepoint is smooth in x; the DLT is solved by ``dlt_batch``).
    """
    from .batch import dlt_batch

    X = np.asarray(points_3d, float)
    x = np.asarray(points_2d, float)
    B, N, _ = X.shape
    m = 2 * N
    E = np.eye(m).reshape(m, N, 2) * step_px  # perturbation per coordinate
    xp = np.concatenate([x[:, None] + E[None], x[:, None] - E[None]], axis=1)  # (B, 2m, N, 2)
    Xp = np.broadcast_to(X[:, None], (B, 2 * m, N, 3))
    P = dlt_batch(Xp.reshape(-1, N, 3), xp.reshape(-1, N, 2)).reshape(B, 2 * m, 3, 4)
    C = _eyepoints(P)  # (B, 2m, 3)
    J = (C[:, :m] - C[:, m:]) / (2 * step_px)  # (B, 2N, 3)
    return sigma_px**2 * np.einsum("bki,bkj->bij", J, J)


@dataclass
class DesignResult:
    """The optimised constellation and the comparison with the named patterns."""

    depths_m: np.ndarray  #: (k, k) optimised depth per crosshair (row-major grid)
    comparison: pd.DataFrame  #: one row per constellation
    parameters: dict

    def table(self) -> pd.DataFrame:
        k = self.depths_m.shape[0]
        r, c = np.divmod(np.arange(k * k), k)
        return pd.DataFrame(
            {"crosshair_row": r, "crosshair_column": c, "depth_m": self.depths_m.ravel()}
        )


def design_calibration(
    n_points: int = 25,
    noise_px: float = 1.5,
    near_m: float = 0.5,
    range_m: float = 1.0,
    display: Display | None = None,
    margin: float = 0.1,
    depth_jitter_m: float = TRANSLATIONAL_AIMING_SD_M,
    jitter_draws: int = 8,
    iterations: int = 2000,
    seed: int = 20090601,
    starts: int = 3,
    maxiter: int = 60,
) -> DesignResult:
    """Search the depths of a ``k x k`` crosshair grid (``k**2 = n_points``) for the smallest
    predicted eyepoint variance; compare with Static, Sequential, Magic by prediction and by
    Monte Carlo (``iterations`` calibrations each, seeded).

    Returns a :class:`DesignResult`; its ``comparison`` has, per constellation, the predicted
    and simulated eyepoint SD per axis (mm, eye frame, z the line of sight) and
    ``predicted_trace_mm2`` / ``simulated_trace_mm2``.
    """
    k = math.isqrt(int(n_points))
    if k * k != int(n_points) or k < 3:
        raise InputError(
            f"expected a square number of points >= 9 (a k x k crosshair grid), got {n_points}",
            key="--points",
        )
    if noise_px <= 0 or range_m <= 0 or near_m <= 0:
        raise InputError("noise, near distance and depth range must be > 0", key="--noise-px")
    d = display or Display()
    K = d.K()
    uv = crosshair_grid(k, d.width_px, d.height_px, margin)
    root = np.random.SeedSequence(seed)
    jit_ss, mc_ss, start_ss = root.spawn(3)
    jitter = np.random.default_rng(jit_ss).normal(0.0, depth_jitter_m, (jitter_draws, k * k))
    lo, hi = near_m, near_m + range_m

    def predicted(depths: np.ndarray) -> np.ndarray:
        """Mean predicted covariance over the jitter draws, for (S, N) depth vectors."""
        S = depths.shape[0]
        z = depths[:, None, :] + jitter[None]  # (S, J, N)
        X = points_from_screen(np.broadcast_to(uv, z.shape + (2,)), z, K)
        cov = predicted_eyepoint_covariance(
            X.reshape(-1, k * k, 3), np.broadcast_to(uv, (S * jitter_draws, k * k, 2)), noise_px
        )
        return cov.reshape(S, jitter_draws, 3, 3).mean(axis=1)

    def objective(dv: np.ndarray) -> float:
        return float(1e6 * np.trace(predicted(dv[None])[0]))

    def gradient(dv: np.ndarray) -> np.ndarray:
        h = 1e-4 * range_m
        D = np.vstack([dv[None], dv[None] + h * np.eye(dv.size)])
        D = np.clip(D, lo, hi + h)
        f = 1e6 * np.trace(predicted(D), axis1=1, axis2=2)
        return (f[1:] - f[0]) / h

    named = {
        p: pattern_depth_levels(p, k, near_m, range_m) for p in ("Static", "Sequential", "Magic")
    }
    rng = np.random.default_rng(start_ss)
    inits = [named["Magic"], named["Sequential"]] + [
        rng.uniform(lo, hi, k * k) for _ in range(max(0, starts - 2))
    ]
    best = None
    for x0 in inits:
        r = optimize.minimize(
            objective,
            x0,
            jac=gradient,
            method="L-BFGS-B",
            bounds=[(lo, hi)] * (k * k),
            options={"maxiter": maxiter},
        )
        if best is None or r.fun < best.fun:
            best = r
    assert best is not None  # the Magic and Sequential starts always run
    consts = dict(named, Optimised=best.x)
    rows = []
    mc_rngs = {n: np.random.default_rng(s) for n, s in zip(consts, mc_ss.spawn(len(consts)))}
    for name, dep in consts.items():
        cov = predicted(dep[None])[0] * 1e6  # mm^2
        sim = _simulate(dep, uv, K, noise_px, depth_jitter_m, iterations, mc_rngs[name])
        row = {
            "constellation": name,
            "n_points": k * k,
            "noise_px": noise_px,
            "depth_mean_m": float(dep.mean()),
            "depth_sd_m": float(dep.std()),
            "predicted_trace_mm2": float(np.trace(cov)),
        }
        for j, a in enumerate("xyz"):
            row[f"predicted_eyepoint_{a}_sd_mm"] = float(math.sqrt(cov[j, j]))
            row[f"simulated_eyepoint_{a}_sd_mm"] = float(sim[j])
        row["simulated_trace_mm2"] = float((sim**2).sum())
        rows.append(row)
    comp = pd.DataFrame(rows)
    params = dict(
        n_points=k * k,
        noise_px=noise_px,
        near_m=near_m,
        range_m=range_m,
        margin=margin,
        depth_jitter_m=depth_jitter_m,
        jitter_draws=jitter_draws,
        iterations=iterations,
        seed=seed,
        starts=starts,
        maxiter=maxiter,
        display=dict(width_px=d.width_px, height_px=d.height_px, hfov_deg=d.hfov_deg),
    )
    return DesignResult(depths_m=best.x.reshape(k, k), comparison=comp, parameters=params)


def _simulate(depths, uv, K, noise_px, jitter_m, iterations, rng) -> np.ndarray:
    """Monte Carlo eyepoint SD (mm, per axis) of a constellation: depth jitter, then image
    noise with uniform direction and normal magnitude of SD ``noise_px sqrt(2)`` (per-axis SD
    ``noise_px``), then the DLT."""
    from .batch import dlt_batch

    N = depths.size
    z = depths[None] + normal_variates(rng, 0.0, jitter_m, (iterations, N))
    X = points_from_screen(np.broadcast_to(uv, (iterations, N, 2)), z, K)
    x = uv[None] + noise_offsets(rng, (iterations, N), 3.0 * math.sqrt(2.0) * noise_px, "normal")
    C = _eyepoints(dlt_batch(X, x)) * 1000.0
    return np.nanstd(C, axis=0, ddof=1)
