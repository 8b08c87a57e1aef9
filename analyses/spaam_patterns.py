"""SPAAM point acquisition patterns Static, Sequential and Magic (Paper VI, thesis 6.6).

Two parts.

*Sessions* (when the study has alignment logs, e.g. the simulated ``spaam-patterns``): every
session is calibrated (:mod:`analyses._spaam_sessions`) and the eyepoint estimates are
compared across patterns (figs. 6.14-6.15). The thesis reports "a non-parametric ANOVA
confirmed a significant difference in parameter variance between acquisition patterns"; the
test used here is the Fligner-Killeen test of homogeneity of variances (a rank test, robust to
the heavy tails of Static calibrations; Conover, Johnson & Johnson 1981), per parameter, by
:func:`pipeline.stats.variance.fligner_killeen` (scipy's ``fligner`` with the median centre,
from ``scipy.special`` alone). N is the number of sessions.

*Monte Carlo* (always): the same patterns on a ``k x k`` crosshair grid over the study's
workspace, for several numbers of points and noise levels
(:mod:`pipeline.calibration.montecarlo`): condition number by pattern and noise (thesis: it
decreases with depth spread, and noise can lower it), parameter variance in parallel
coordinates for 9 vs 64 points (fig. 6.16), relative improvement against the number of points
(fig. 6.17), and the point count where the estimates converge per pattern, defined here as the
smallest number of points whose eyepoint-z variance is within a factor
``convergence_factor`` (default 2) of the variance with the most points.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd

from pipeline.calibration.montecarlo import run_montecarlo
from pipeline.contract import Param
from pipeline.report.figures_montecarlo import (
    fig_condition_number,
    fig_parallel_coordinates,
    fig_pattern_boxes,
    fig_pattern_eyepoints,
    fig_relative_improvement,
)
from pipeline.results import AnalysisResult, TestResult
from pipeline.stats.apa import apa_chi2
from pipeline.stats.variance import fligner_killeen

from . import _montecarlo as M
from ._montecarlo import grid_from_study, iterations_written

NAME = "spaam_patterns"
INPUTS = ["raw"]

DEFAULTS = {
    "points": [9, 16, 25, 36, 49, 64, 81],
    "noise_px": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
    "patterns": ["Static", "Sequential", "Magic"],
    "iterations": 300,
    "condition_numbers": True,
}
PARAMETERS = M.parameters(
    DEFAULTS,
    {
        "near_m": ("simulate.spaam.near_m",),
        "depths_m": ("simulate.spaam.range_m",),
        "depth_jitter_m": ("simulate.spaam.depth_jitter_m",),
    },
) + (
    Param(
        "convergence_factor",
        float,
        2.0,
        "the estimates have converged once the eyepoint-z "
        "variance is within this factor of the variance with the most points",
        min=1.0,
    ),
)


#: the session eyepoints' axes (head-sensor frame, RAS letters) and the thesis's names of them
HEAD_FRAME_AXES = {
    "eyepoint_x_mm": "Eyepoint x (right)",
    "eyepoint_y_mm": "Eyepoint y (forward, line of sight)",
    "eyepoint_z_mm": "Eyepoint z (up)",
}

#: thesis fig. 6.14's caption, "a plausible eyepoint is in the vicinity of (0.25-0.35, -0.07,
#: -0.20)" (its x, y vertical, z line of sight; metres), seen from above in the head frame's
#: x (right) and y (forward) with the signs of spaam-patterns' [simulate.eye] mean_m: the
#: x range and the line-of-sight coordinate (mm)
CAPTION_EYEPOINT_MM = ((250.0, 350.0), -200.0)


def _apa_fligner(stat, p, k, n):
    return f"Fligner-Killeen {apa_chi2(stat, k - 1, n, p)}"


def session_part(study, figures: list, est: dict, tests: list, inputs) -> pd.DataFrame | None:
    from analyses._spaam_sessions import calibrate_study_sessions
    from pipeline.errors import StudyError

    try:
        ses = calibrate_study_sessions(inputs)
    except StudyError:
        return None  # no alignment logs (yet)
    if "pattern" not in ses:
        return None
    rq = ses[ses.decomposition == "rq"].copy()
    for a in "xyz":
        rq[f"eyepoint_{a}_mm"] = 1000.0 * rq[f"eyepoint_{a}_m"]
    pats = [p for p in ("Static", "Sequential", "Magic") if p in set(rq.pattern)]
    # the alignment noise the sessions were acquired with: the DLT's RMS reprojection error
    # (px), as seated_spaam reports it (thesis 6.7.2: 4.3 px for standing subjects)
    est["aiming_precision_px_mean"] = float(rq.reprojection_rms_px.mean())
    for par in (
        "eyepoint_x_mm",
        "eyepoint_y_mm",
        "eyepoint_z_mm",
        "fx_px",
        "fy_px",
        "cx_px",
        "cy_px",
        "rx_deg",
        "ry_deg",
        "rz_deg",
    ):
        groups = [rq.loc[rq.pattern == p, par].dropna().to_numpy() for p in pats]
        if len(groups) < 2 or min(len(g) for g in groups) < 2:
            continue
        stat, p = fligner_killeen(*groups)
        n = int(sum(len(g) for g in groups))
        tests.append(
            TestResult(
                name=f"variance of {par} across patterns ({', '.join(pats)})",
                test="Fligner-Killeen",
                statistic=float(stat),
                p=float(p),
                n=n,
                statistic_name="chi2",
                df=len(pats) - 1,
                apa=_apa_fligner(stat, p, len(pats), n),
                unit=f"calibration sessions ({n} in {len(pats)} pattern groups)",
                note="sessions' RQ decompositions; non-parametric test of "
                "equal variances (thesis 6.6.2)",
            )
        )
    for p in pats:
        q = rq[rq.pattern == p]
        for a in "xyz":
            sd = float(q[f"eyepoint_{a}_mm"].std(ddof=1))
            est[f"session_eyepoint_{a}_sd_mm_{p.lower()}"] = sd
        if "t_diff_m" in q:
            est[f"session_t_diff_median_mm_{p.lower()}"] = float(1000 * q["t_diff_m"].median())
    # fig. 6.14: eyepoints seen from above (head frame, RAS letters: x right, y forward along
    # the line of sight, z up; the thesis's HMD frame names them x, z and y)
    from pipeline.report import style as st

    fig, ax = st.new_figure()
    colors = st.level_colors(pats)
    for p in pats:
        q = rq[rq.pattern == p]
        ax.scatter(q.eyepoint_x_mm, q.eyepoint_y_mm, s=8, color=colors[p], label=p)
    if "measured_eyepoint_x_m" in rq:
        ax.scatter(
            1000 * rq.measured_eyepoint_x_m,
            1000 * rq.measured_eyepoint_y_m,
            s=8,
            marker="x",
            color=st.PALETTE[-1],
            label="device",
        )
    (x0, x1), y_cap = CAPTION_EYEPOINT_MM
    ax.plot([x0, x1], [y_cap, y_cap], color="grey", linewidth=2.5, label="fig. 6.14 caption")
    med = rq[rq.pattern == pats[-1]][["eyepoint_x_mm", "eyepoint_y_mm"]].median()
    ax.set_xlim(med.iloc[0] - 150, med.iloc[0] + 150)
    ax.set_ylim(med.iloc[1] - 150, med.iloc[1] + 150)
    ax.set_xlabel(st.axis_label("Eyepoint x (right; thesis x)", "mm"))
    ax.set_ylabel(st.axis_label("Eyepoint y (forward; thesis z)", "mm"))
    ax.legend()
    figures += st.save_figure(
        fig,
        study.name,
        "fig6_14_session_eyepoints",
        caption=(
            "Fig. 6.14 equivalent: eyepoints estimated per SPAAM session (RQ decomposition) in the "
            "head-sensor frame seen from above (x right, y forward along the line of sight: the "
            "thesis's x and z), per acquisition pattern; the grey bar is where the thesis's "
            "caption puts a plausible eyepoint (x 0.25-0.35 m, z -0.20 m; its vertical -0.07 m "
            "is not drawn); estimates outside the 300 mm window are not shown."
        ),
    )
    figures += fig_pattern_boxes(
        study.name,
        rq,
        "fig6_15_session_eyepoint_boxes",
        caption=(
            "Fig. 6.15 equivalent: eyepoint estimates per acquisition pattern (head-sensor frame, "
            "RAS letters: x right, y forward along the line of sight, z up; RQ decomposition), "
            "one value per session; whiskers 1.5 IQR, outliers not drawn."
        ),
        titles=HEAD_FRAME_AXES,
    )
    return ses


def run(study, params: dict, inputs) -> AnalysisResult:
    figures: list = []
    est: dict = {}
    tests: list = []
    grid = grid_from_study(study, M.grid_params(params), DEFAULTS)
    # the Monte Carlo part (numpy, which leaves the interpreter lock) runs in a thread while
    # the sessions are calibrated and drawn; its numbers do not depend on where it runs
    with ThreadPoolExecutor(1) as ex:
        mc_run = ex.submit(
            run_montecarlo,
            grid,
            scheduler=params["scheduler"],
            workers=params["workers"],
        )
        try:
            ses = session_part(study, figures, est, tests, inputs)
        finally:
            res = mc_run.result()
    # the iterations table is written beside the summary and the figures (and waited for)
    with iterations_written(study.name, NAME, res, grid, keep=params["store_iterations"]):
        s = res.summary()
        pts = sorted(grid.points)
        nmid = 25 if 25 in pts else pts[len(pts) // 2]
        noises = sorted(grid.noise_px)
        nz = 3.0 if 3.0 in noises else noises[len(noises) // 2]
        cond = s[s.parameter == "condition_number"]
        ez = s[(s.parameter == "eyepoint_z_mm") & (s.decomposition == "rq")]
        factor = float(params["convergence_factor"])
        for p in grid.patterns:
            c = cond[(cond.pattern == p) & (cond.n_points == nmid)].sort_values("noise_range_px")
            if len(c):
                est[f"condition_number_median_{p.lower()}_n{nmid}_noise0px"] = float(
                    c["median"].iloc[0]
                )
                est[f"condition_number_median_{p.lower()}_n{nmid}_noise{noises[-1]:g}px"] = float(
                    c["median"].iloc[-1]
                )
            e = ez[(ez.pattern == p) & np.isclose(ez.noise_range_px, nz)].set_index("n_points")
            if len(e):
                est[f"eyepoint_z_variance_mm2_{p.lower()}_n{nmid}_noise{nz:g}px"] = (
                    float(e.loc[nmid, "variance"]) if nmid in e.index else float("nan")
                )
                v = e["variance"].sort_index()
                conv = [n for n in v.index if v[n] <= factor * v.iloc[-1]]
                est[f"convergence_points_{p.lower()}_noise{nz:g}px"] = (
                    float(conv[0]) if conv else float("nan")
                )
                if 16 in v.index and 25 in v.index:
                    est[f"eyepoint_z_variance_ratio_16_vs_25_{p.lower()}_noise{nz:g}px"] = float(
                        v[16] / v[25]
                    )
        # does noise lower the condition number? share of (pattern, points) series whose median
        # at the largest noise is below the noise-free one
        low = []
        for _, c in cond.groupby(["pattern", "n_points"]):
            c = c.sort_values("noise_range_px")
            low.append(float(c["median"].iloc[-1] < c["median"].iloc[0]))
        est["condition_number_lowered_by_noise_share"] = (
            float(np.mean(low)) if low else float("nan")
        )
        # the Monte Carlo summary and the sessions are the two parts of the tidy table (column
        # ``part``), which the report writes as tables/spaam_patterns.csv: no second copy of either
        figures += fig_pattern_eyepoints(
            study.name, res, nmid, nz, grid.depths_m[0], "fig6_14_montecarlo_eyepoints"
        )
        cf = res.cell_frame()
        sel = cf[(cf.n_points == nmid) & np.isclose(cf.noise_range_px, nz)]
        from pipeline.calibration.montecarlo import PARAMETERS

        rows = []
        for i, c in sel.iterrows():
            v = res.values[i, 0]
            rows.append(
                pd.DataFrame(
                    {
                        "pattern": c.pattern,
                        **{
                            p: v[:, j] for j, p in enumerate(PARAMETERS) if p.startswith("eyepoint")
                        },
                    }
                )
            )
        figures += fig_pattern_boxes(
            study.name,
            pd.concat(rows),
            "fig6_15_montecarlo_boxes",
            caption=(
                f"Fig. 6.15 equivalent (simulation): eyepoint error per "
                f"pattern, {nmid} points, {nz:g} px noise range, "
                f"{grid.iterations} calibrations each."
            ),
        )
        if {9, 64} <= set(pts):
            figures += fig_parallel_coordinates(study.name, s, "fig6_16_parallel_coordinates")
        figures += fig_relative_improvement(
            study.name,
            s,
            "fig6_17_relative_improvement",
            noise_levels=tuple(x for x in (3.0, 5.0) if x in noises) or (noises[-1],),
        )
        figures += fig_condition_number(study.name, s, "condition_number_by_pattern", n_points=nmid)
    table = (
        s
        if ses is None
        else pd.concat(
            [s.assign(part="montecarlo"), ses.assign(part="sessions")], ignore_index=True
        )
    )
    inputs = inputs.provenance()
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tests,
        estimates=est,
        parameters=grid.parameters(),
        inputs=inputs,
        seed=grid.seed,
        figures=figures,
    )
