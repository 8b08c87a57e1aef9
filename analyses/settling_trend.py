"""Settling of translational precision over the trial (Paper I, thesis 6.1.2, Figure 6.1).

The 30 s of each Boresight trial split into 10 bins of 3 s; Distance from Center Point of the
eye position per bin (mm), averaged per subject over the backgrounds. Bins compared within
subjects (Friedman), the linear and quadratic bin terms as a mixed model with random slopes per
subject (or, when it does not converge, each subject's own coefficients tested by t with a
sign-flip p);
Kruskal-Wallis over bins as independent groups is kept as the thesis's analysis (replication).
The bin of best precision with a bootstrap interval over subjects; the improvement over the
first bin (0-3 s) in mm, cross-fitted so that the bin is not chosen by the data it is read
from (``settling_improvement_same_data_mm`` is the biased same-data value). Bins are numbered
1-10, so 12-15 s is bin 5. One subject's repeated
trials are the units of a labelled single-subject analysis; a single trial gets its per-bin
values and best bin without tests. Without an aiming level (``boresight``) every trial is
used, and the results say so.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.results import AnalysisResult
from pipeline.stats import settling_trend
from pipeline.stats.design import design_of

from . import _posture as P
from ._design import check_roles, label_trend_units, measured

NAME = "settling_trend"
INPUTS = ["preprocessed"]
PARAMETERS = P.PARAMETERS + P.BINS


def compute(study, o, eye, trials, trend: bool = True):
    """Binned DCP of the aiming level and its settling-trend statistics.

    Returns ``(binned table, SettlingTrend or None, design, not_applicable)``; with
    ``trend=False`` the statistics are not computed (None) and the rest is the same. The units are
    subjects; one subject's repeated trials are the units of a single-subject analysis
    (labelled); a single trial gets the per-bin values only.
    """
    roles = check_roles(study, {}, o, trials)
    view, level = roles["viewing"], roles["boresight"]
    factors = [f for f in (view, o["background"]) if f and f in trials.columns]
    b = P.binned_dcp(eye, trials, int(o["bins"]), float(o["bin_s"]), factors)
    na = {}
    if view is not None and level is not None:
        b = b[b[view] == level]
    else:
        na["aiming level"] = (
            "no aiming-task level (boresight) in the design: every trial's bins are used"
        )
    design = design_of(b.drop_duplicates("trial"), o["subject"], factors)
    unit = o["subject"] if design.unit == "subject" else "trial"
    if design.kind == "single trial":
        na["settling tests"] = "one trial: the per-bin values only, no test or trend"
        return b, None, design, na
    if not trend:
        return b, None, design, na
    tr = settling_trend(
        b,
        "distance_from_center_point_mm",
        "bin",
        unit,
        unit="mm",
        n_boot=int(o["n_boot"]),
        seed=np.random.SeedSequence([int(o["seed"]), 2]),
    )
    label_trend_units(tr.tests, tr.n_subjects, one_subject=unit == "trial")
    return b, tr, design, na


def _descriptive(b: pd.DataFrame, bin_s: float) -> pd.DataFrame:
    per = (
        b.groupby("bin")["distance_from_center_point_mm"]
        .agg(["mean", "median", "size"])
        .reset_index()
        .rename(columns={"size": "n"})
    )
    per["bin_start_s"] = (per["bin"] - 1) * bin_s
    return per


def run(study, params: dict, inputs) -> AnalysisResult:
    o = params
    eye, trials, inputs = P.load(inputs)
    b, tr, design, na = compute(study, o, eye, trials)
    bin_s = float(o["bin_s"])
    table = b.copy()
    table["bin_start_s"] = (table["bin"] - 1) * bin_s
    if tr is None:
        per = _descriptive(b, bin_s)
        best = int(per.loc[per["mean"].idxmin(), "bin"])
        est = {
            "settling_best_bin": best,
            "settling_best_bin_start_s": (best - 1) * bin_s,
            "precision_best_bin_mm": float(per["mean"].min()),
            "precision_first_bin_mm": float(per["mean"].iloc[0]),
            "settling_improvement_mm": float(per["mean"].iloc[0] - per["mean"].min()),
            "n_subjects": design.n_subjects,
        }
        return AnalysisResult(
            analysis=NAME,
            study=study.name,
            table=table,
            tests=[],
            estimates=est,
            parameters=dict(o),
            inputs=inputs,
            seed=int(o["seed"]),
            design=design.as_dict(),
            not_applicable=na,
        )
    est = {
        "settling_best_bin": tr.best_bin,
        "settling_best_bin_ci_low": tr.best_bin_ci[0],
        "settling_best_bin_ci_high": tr.best_bin_ci[1],
        "settling_best_bin_share": tr.best_bin_share,
        "settling_best_bin_start_s": (tr.best_bin - 1) * bin_s,
        "precision_best_bin_mm": tr.best_value,
        "precision_first_bin_mm": tr.first_value,
        "settling_improvement_mm": tr.improvement,
        "settling_improvement_ci_low_mm": tr.improvement_ci[0],
        "settling_improvement_ci_high_mm": tr.improvement_ci[1],
        "settling_improvement_same_data_mm": tr.improvement_naive,
        "settling_lmm_linear_mm": tr.lmm["linear"],
        "settling_lmm_quadratic_mm": tr.lmm["quadratic"],
        "settling_lmm_vertex_bin": tr.lmm["vertex_bin"],
        "settling_random_slopes_converged": float(tr.lmm["converged"]),
        "n_subjects": design.n_subjects,
    }
    per = tr.per_bin.copy()
    from pipeline.report import figures_posture as F

    apa = (
        f"Friedman over {'subjects' if design.unit == 'subject' else 'trials'}: {tr.tests[0].apa}."
    )
    figs = F.settling_figure(
        study.name,
        per,
        tr.lmm,
        tr.best_bin,
        tr.best_bin_ci,
        bin_s,
        apa,
        o.get("boresight") or "all trials",
        what=measured(eye),
    )
    params = dict(o)
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tr.tests,
        estimates=est,
        parameters=params,
        inputs=inputs,
        seed=int(o["seed"]),
        figures=figs,
        design=design.as_dict(),
        not_applicable=na,
    )
