"""Many points over a small depth against few over a large one (Paper V, thesis 6.5.2).

The thesis: "it takes 81 points distributed over 0.1 m to achieve the same precision as 9
points produce over 1 m". The statement depends on the geometry of the simulation, which the
thesis does not give in full, so it is measured here over a range of geometries: the ratio of
the eyepoint-z interquartile ranges

    R = IQR_z(81 points over 0.1 m) / IQR_z(9 points over 1 m)

(``R = 1``: equivalent; ``R < 1``: the 81 points are the more precise) from the Monte Carlo
engine of :mod:`analyses.dlt_sensitivity` (:func:`pipeline.calibration.montecarlo.run_montecarlo`;
normalised DLT, RQ decomposition, eyepoint in the true eye frame, z the line of sight). The
distance of the nearest point plane from the eye (``distances_m``) is crossed with each of
the other factors in turn, the rest held at the base geometry:

* the display's horizontal field of view (``hfov_deg``),
* the alignment-noise range (``noise_px``, noise model as in Paper V unless varied),
* the point layout (``patterns``: ``Random``, the design of Paper V; ``Sequential`` and
  ``Magic``, the k x k crosshair grids of Paper VI, :mod:`pipeline.calibration.patterns`),
* the noise model (``noise_models``: normal, rectangular, fixed magnitude, thesis 6.5.2).

The base geometry is the study's: ``[montecarlo].near_m`` and ``display``, the base noise
range ``base_noise_px`` (the thesis's example, 10 px), the ``Random`` layout and the normal
model. Random draws depend only on the seed and the cell (points, depth range, noise, layout
and model), not on the distance or the field of view, so each line shares its draws across
distances and the curves are smooth; at the base geometry the IQRs are those of
:mod:`analyses.dlt_sensitivity` with the same seed and iterations.

Per line (one factor level across the distances) the distance at which ``R = 1`` and the
distances between which ``R`` lies within 1 +- 20 % (the tolerance the study's fidelity table
applies) are found by linear interpolation of ``log R`` between neighbouring distances.
``R`` gets a 95 % percentile-bootstrap CI (the iterations of both cells resampled).

The thesis's other example (6.5.2: 20 points over 1 m with noise of 10 px range, an
eyepoint-z IQR of 14 mm) is placed on the same axis: the IQR of that constellation at the
base geometry against the distance, and the distance at which it equals ``iqr_target_mm``;
``iqr_ratio_at_target_distance`` is R there, i.e. whether one geometry gives both of the
thesis's statements.

Named estimates: ``iqr_ratio_base`` (R at the base geometry), ``equivalence_distance_m`` (R = 1
on the base line), ``equivalence_distance_m_<level>`` per line (e.g. ``_hfov20deg``,
``_noise1px``, ``_magic``, ``_rectangular``; missing when R does not cross 1 within the
distances), ``equivalence_band_low_m`` / ``_high_m`` (R within 1 +- 20 %, base line),
``iqr_z_mm_target_distance_m``, ``iqr_ratio_at_target_distance``, ``iqr_ratio_min`` /
``_max`` over every geometry and ``hfov_ratio_spread`` (the largest relative difference of R
between fields of view at one distance).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pandas as pd

from pipeline.alongside import stage_threads
from pipeline.calibration import montecarlo as mc
from pipeline.calibration.montecarlo import (
    NOISE_MODELS,
    MonteCarloGrid,
    noise_sd_px,
)
from pipeline.contract import Param
from pipeline.results import AnalysisResult

from ._montecarlo import write_table

NAME = "depth_equivalence"
INPUTS: list[str] = []

#: layouts whose depth follows the depth range (Static ignores it, thesis 6.6)
LAYOUTS = ("Random", "Sequential", "Magic")
#: tolerance band of the ratio (the fidelity table's +-20 %)
BAND = (0.8, 1.2)

PARAMETERS = (
    Param("many_points", int, 81, "points of the small-depth constellation", min=6),
    Param("many_depth_m", float, 0.1, "depth range of the many points, m", min=0.0),
    Param("few_points", int, 9, "points of the large-depth constellation", min=6),
    Param("few_depth_m", float, 1.0, "depth range of the few points, m", min=0.0),
    Param(
        "distances_m",
        list[float],
        [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0],
        "distances of the nearest point plane from the eye, m (the base distance is added)",
        min=0.01,
    ),
    Param("hfov_deg", list[float], [20.0, 40.0, 60.0], "horizontal fields of view, deg", min=1),
    Param("noise_px", list[float], [1.0, 3.0, 5.0, 10.0], "alignment-noise ranges, px", min=0.0),
    Param("patterns", list[str], list(LAYOUTS), "point layouts", choices=LAYOUTS),
    Param("noise_models", list[str], list(NOISE_MODELS), "noise models", choices=NOISE_MODELS),
    Param(
        "base_noise_px",
        float,
        10.0,
        "noise range of the base geometry, px (thesis 6.5.2's example)",
        min=0.0,
    ),
    Param("base_pattern", str, "Random", "layout of the base geometry", choices=LAYOUTS),
    Param("base_noise_model", str, "normal", "noise model of the base", choices=NOISE_MODELS),
    Param(
        "near_m",
        float,
        0.5,
        "distance of the nearest points in the base geometry, m",
        min=0.01,
        default_from="montecarlo.near_m",
    ),
    Param("iqr_points", int, 20, "points of the IQR example (thesis 6.5.2)", min=6),
    Param("iqr_depth_m", float, 1.0, "depth range of the IQR example, m", min=0.0),
    Param(
        "iqr_target_mm",
        float,
        14.0,
        "eyepoint-z IQR whose distance is sought (thesis 6.5.2: 14 mm)",
        min=0.0,
    ),
    Param(
        "iterations",
        int,
        1000,
        "calibrations per cell (thesis: 1000)",
        min=2,
        default_from="montecarlo.iterations",
    ),
    Param("seed", int, 20090601, "root of the random draws", default_from="montecarlo.seed"),
    Param("n_boot", int, 500, "bootstrap resamples of the ratio's CI", min=0),
)

_Z = mc.PARAMETERS.index("eyepoint_z_mm")
_FACTORS = ("hfov_deg", "noise_px", "pattern", "noise_model")


def base_grid(study, params: dict) -> MonteCarloGrid:
    """The study's Monte Carlo settings (margin, depth jitter, normalisation, display) with
    this analysis's seed and iterations; the cells are set per geometry."""
    cfg = dict((study.config.get("montecarlo") or {}) if study is not None else {})
    keep = {"margin", "depth_jitter_m", "normalize", "display"}
    grid = MonteCarloGrid.from_params({k: v for k, v in cfg.items() if k in keep})
    return replace(
        grid,
        seed=int(params["seed"]),
        iterations=int(params["iterations"]),
        near_m=float(params["near_m"]),
        condition_numbers=False,
        remedy=False,
    )


def geometries(params: dict, base_hfov: float) -> tuple[dict, list[dict]]:
    """The base geometry and every line: ``{"factor", "level", "hfov_deg", "noise_px",
    "pattern", "noise_model"}`` (the distance is swept along a line); the base line once."""
    base = {
        "hfov_deg": float(base_hfov),
        "noise_px": float(params["base_noise_px"]),
        "pattern": str(params["base_pattern"]),
        "noise_model": str(params["base_noise_model"]),
    }
    lines = [{"factor": "base", "level": "base", **base}]
    levels = {
        "hfov_deg": [float(x) for x in params["hfov_deg"]],
        "noise_px": [float(x) for x in params["noise_px"]],
        "pattern": list(params["patterns"]),
        "noise_model": list(params["noise_models"]),
    }
    for f in _FACTORS:
        for lv in levels[f]:
            if lv != base[f]:
                lines.append({"factor": f, "level": _level_name(f, lv), **(base | {f: lv})})
    return base, lines


def _level_name(factor: str, level) -> str:
    if factor == "hfov_deg":
        return f"hfov{level:g}deg"
    if factor == "noise_px":
        return f"noise{level:g}px"
    return str(level).lower()


def _z(
    grid: MonteCarloGrid, n: int, depth: float, g: dict, near: float, variates: dict | None = None
) -> np.ndarray:
    """Eyepoint-z errors (mm) of ``grid.iterations`` calibrations of one cell (RQ
    decomposition): the values of ``run_montecarlo`` on the one-cell grid; ``variates`` a memo
    of draws shared between distances and fields of view (their draws are the same)."""
    cell_grid = replace(
        grid,
        points=(int(n),),
        depths_m=(float(depth),),
        noise_px=(float(g["noise_px"]),),
        patterns=(g["pattern"],),
        noise_models=(g["noise_model"],),
        near_m=float(near),
        display=replace(grid.display, hfov_deg=float(g["hfov_deg"])),
    )
    (cell,) = cell_grid.cells()
    return mc.cell_values(cell_grid, cell, ("rq",), variates)[0, :, _Z]


def _iqr(a: np.ndarray, axis=-1) -> np.ndarray:
    """Interquartile range along ``axis``, NaNs left out (``np.nanpercentile``, linear).

    Rows without a NaN go through :func:`pipeline.calibration.montecarlo.percentiles` in one
    call (the numbers of ``np.percentile``, which ``nanpercentile`` gives rows without NaN);
    only rows with NaNs take ``nanpercentile``'s loop.
    """
    a = np.moveaxis(np.asarray(a, float), axis, -1)
    nan = np.isnan(a).any(axis=-1)
    if a.ndim == 1 or not nan.any():
        if nan.any():
            q = np.nanpercentile(a, [25, 75], axis=-1)
        elif np.isfinite(a).all():
            q = mc.percentiles(a, (25.0, 75.0))
        else:
            q = np.percentile(a, [25, 75], axis=-1)
        return q[1] - q[0]
    out = np.empty(a.shape[:-1])
    q = np.percentile(a[~nan], [25, 75], axis=-1)
    out[~nan] = q[1] - q[0]
    q = np.nanpercentile(a[nan], [25, 75], axis=-1)
    out[nan] = q[1] - q[0]
    return out


def resample_iqrs(sample: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``_iqr(sample[idx])``: the interquartile range of each resample (row of ``idx``, indices
    into the 1-D ``sample``), the same numbers.

    A resample's order statistics are values of the sample: with the sample sorted once, each
    resample is taken as the ranks of its values (16-bit integers for up to 32767 values,
    which numpy sorts by radix) and the k-th smallest value of a resample is the sorted value
    at its k-th smallest rank. The quartiles are interpolated between those order statistics
    as ``np.percentile`` does (:func:`pipeline.calibration.montecarlo.percentile_lerp`).
    Samples with a non-finite value or a zero (whose sign a sort may place either way) go
    through :func:`_iqr`.
    """
    sample = np.asarray(sample, float)
    nb, m = idx.shape
    if sample.ndim != 1 or m < 2 or not np.isfinite(sample).all() or (sample == 0).any():
        return _iqr(sample[idx])
    n = sample.size
    order = np.argsort(sample, kind="stable")
    rank = np.empty(n, dtype=np.int16 if n <= np.iinfo(np.int16).max else np.intp)
    rank[order] = np.arange(n)
    ranks = np.take(rank, idx)
    ranks.sort(axis=1, kind="stable")
    srt = sample[order]

    def quartile(q: float) -> np.ndarray:
        i, j, g = mc.percentile_positions(m, q)
        return mc.percentile_lerp(srt[ranks[:, i]], srt[ranks[:, j]], g)

    return quartile(75.0) - quartile(25.0)


def ratio_ci(
    many: np.ndarray, few: np.ndarray, n_boot: int, seed, level: float = 0.95
) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``IQR(many) / IQR(few)``, each sample resampled apart."""
    if n_boot < 1:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    # int32 indices: the same draws as the default int64 (both take numpy's 32-bit bounded
    # route for a range below 2**32), in half the memory
    im = resample_iqrs(many, rng.integers(0, many.size, (n_boot, many.size), dtype=np.int32))
    if_ = resample_iqrs(few, rng.integers(0, few.size, (n_boot, few.size), dtype=np.int32))
    r = im / if_
    a = (1 - level) / 2
    lo, hi = np.nanpercentile(r, [100 * a, 100 * (1 - a)])
    return float(lo), float(hi)


def crossing(x: np.ndarray, r: np.ndarray, level: float = 1.0) -> float:
    """The first ``x`` at which ``r`` reaches ``level``: linear interpolation of ``log r``
    between the two neighbouring ``x`` around the first sign change of ``log(r / level)``
    (NaN when ``r`` stays on one side)."""
    x, r = np.asarray(x, float), np.asarray(r, float)
    ok = np.isfinite(r) & (r > 0)
    x, y = x[ok], np.log(r[ok] / level)
    for i in range(len(x)):
        if y[i] == 0:
            return float(x[i])
        if i + 1 < len(x) and y[i] * y[i + 1] < 0:
            return float(x[i] + (x[i + 1] - x[i]) * (-y[i]) / (y[i + 1] - y[i]))
    return math.nan


def _log_interp(x0: float, x: np.ndarray, r: np.ndarray) -> float:
    if not math.isfinite(x0) or not (x.min() <= x0 <= x.max()):
        return math.nan
    return float(np.exp(np.interp(x0, x, np.log(r))))


def run(study, params: dict, inputs) -> AnalysisResult:
    grid = base_grid(study, params)
    base, lines = geometries(params, grid.display.hfov_deg)
    dists = sorted({float(d) for d in params["distances_m"]} | {float(params["near_m"])})
    many = (int(params["many_points"]), float(params["many_depth_m"]))
    few = (int(params["few_points"]), float(params["few_depth_m"]))
    jobs = [(li, d) for li in range(len(lines)) for d in dists]
    # the draws of a cell do not depend on the distance or the field of view: each is drawn
    # once and shared by every geometry that has it (a line's distances, the fov lines)
    variates: dict = {}

    def one(job):
        li, d = job
        g = lines[li]
        return _z(grid, *many, g, d, variates), _z(grid, *few, g, d, variates)

    def one_iqr(d):
        z = _z(grid, int(params["iqr_points"]), params["iqr_depth_m"], base, d, variates)
        return float(_iqr(z))

    threads = min(2, stage_threads())  # numpy's loops release the GIL
    with ThreadPoolExecutor(threads) as ex:
        zs = list(ex.map(one, jobs))
        iqr_line = list(ex.map(one_iqr, dists))
    boot = np.random.SeedSequence([int(params["seed"]), 65])

    def iqrs_and_ci(args):  # each job has its own child seed: the same numbers on any thread
        (zm, zf), child = args
        lo, hi = ratio_ci(zm, zf, int(params["n_boot"]), child)
        return float(_iqr(zm)), float(_iqr(zf)), lo, hi

    with ThreadPoolExecutor(threads) as ex:  # the draws and sorts release the GIL
        cis = list(ex.map(iqrs_and_ci, zip(zs, boot.spawn(len(jobs)))))
    rows = []
    for (li, d), (im, if_, lo, hi) in zip(jobs, cis):
        g = lines[li]
        r = im / if_ if if_ > 0 else math.nan
        rows.append(
            {
                "factor": g["factor"],
                "level": g["level"],
                "near_m": d,
                "hfov_deg": g["hfov_deg"],
                "noise_range_px": g["noise_px"],
                "noise_sd_px": noise_sd_px(g["noise_px"], g["noise_model"]),
                "pattern": g["pattern"],
                "noise_model": g["noise_model"],
                f"iqr_z_mm_n{many[0]}_d{many[1]:g}m": im,
                f"iqr_z_mm_n{few[0]}_d{few[1]:g}m": if_,
                "iqr_ratio": r,
                "iqr_ratio_ci_low": lo,
                "iqr_ratio_ci_high": hi,
                "within_band": bool(BAND[0] <= r <= BAND[1]),
            }
        )
    table = pd.DataFrame(rows)
    est: dict[str, float] = {}
    cross_rows = []
    for g in lines:
        t = table[table.level == g["level"]].sort_values("near_m")
        x, r = t.near_m.to_numpy(float), t.iqr_ratio.to_numpy(float)
        c = {lv: crossing(x, r, lv) for lv in (BAND[0], 1.0, BAND[1])}
        cross_rows.append(
            {
                "factor": g["factor"],
                "level": g["level"],
                "hfov_deg": g["hfov_deg"],
                "noise_range_px": g["noise_px"],
                "pattern": g["pattern"],
                "noise_model": g["noise_model"],
                "distance_m_ratio_0.8": c[BAND[0]],
                "distance_m_ratio_1": c[1.0],
                "distance_m_ratio_1.2": c[BAND[1]],
                "ratio_at_base_distance": float(r[np.isclose(x, params["near_m"])][0]),
            }
        )
        suffix = "" if g["factor"] == "base" else f"_{g['level']}"
        est[f"equivalence_distance_m{suffix}"] = c[1.0]
        if g["factor"] == "base":
            est["equivalence_band_low_m"] = c[BAND[0]]
            est["equivalence_band_high_m"] = c[BAND[1]]
            est["iqr_ratio_base"] = float(r[np.isclose(x, params["near_m"])][0])
            base_x, base_r = x, r
    crossings = pd.DataFrame(cross_rows)
    iq = np.asarray(iqr_line)
    target = float(params["iqr_target_mm"])
    d_target = crossing(np.asarray(dists), iq, target)
    est["iqr_z_mm_target_distance_m"] = d_target
    est["iqr_ratio_at_target_distance"] = _log_interp(d_target, base_x, base_r)
    est[f"iqr_z_mm_n{params['iqr_points']}_d{params['iqr_depth_m']:g}m_base"] = float(
        iq[np.isclose(dists, params["near_m"])][0]
    )
    est["iqr_ratio_min"] = float(table.iqr_ratio.min())
    est["iqr_ratio_max"] = float(table.iqr_ratio.max())
    est["geometries_within_band_share"] = float(table.within_band.mean())
    hf = table[(table.factor == "hfov_deg") | (table.factor == "base")]
    spread = hf.groupby("near_m").iqr_ratio.agg(lambda s: (s.max() - s.min()) / s.mean())
    est["hfov_ratio_spread"] = float(spread.max())
    iqr_table = pd.DataFrame(
        {
            "near_m": dists,
            f"iqr_z_mm_n{params['iqr_points']}_d{params['iqr_depth_m']:g}m": iq,
            "hfov_deg": base["hfov_deg"],
            "noise_range_px": base["noise_px"],
            "pattern": base["pattern"],
            "noise_model": base["noise_model"],
        }
    )
    write_table(study.name, "depth_equivalence_distances", crossings)
    write_table(study.name, "depth_equivalence_iqr_example", iqr_table)
    from pipeline.report.figures_montecarlo import fig_depth_equivalence, fig_iqr_vs_distance

    figures = fig_depth_equivalence(
        study.name, table, crossings, base, many, few, params, grid.iterations
    )
    figures += fig_iqr_vs_distance(study.name, iqr_table, base, params, d_target, est)
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=[],
        estimates=est,
        parameters={**dict(params), "grid": grid.parameters()},
        inputs=[],
        seed=int(params["seed"]),
        figures=figures,
    )
