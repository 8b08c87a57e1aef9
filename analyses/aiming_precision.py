"""Head-aiming precision by viewing condition and aiming direction (Paper III, figs. 6.3-6.5).

Per trial the Angular Distance from Center Direction (ADCD, thesis 6.3.2) of the head's
forward vector, and the (3-D) Sway Path of the eye. Compared:

- across the viewing conditions (Eyes Open, Eyes Closed, Boresight): Friedman tests on the
  subject means of ADCD and of Sway Path, Holm-adjusted Wilcoxon pairwise tests (fig. 6.3
  Sway Path, fig. 6.4 ADCD);
- across aiming directions within the Boresight condition: |azimuth| 0, 30, 60 deg and
  |elevation| 0, 10 deg, on subject means: Friedman with Holm-adjusted Wilcoxon pairwise tests
  (0-30, 0-60, 30-60 azimuth; thesis: 0-30 and 0-60 differ, 30-60 do not), and for the two
  elevation levels one Wilcoxon signed-rank test (fig. 6.5).

Tests follow the design (:func:`pipeline.stats.design.compare`): subject means within or
between subjects, one subject's trials as single-subject inference, none for a single trial.
Orientation-only samples (a 360-degree video viewer's log, an IMU) give every direction
measure; the Sway Path needs positions and is then reported as not applicable.

Estimates: ``precision_straight_deg`` (mean ADCD at azimuth 0; thesis 0.21 deg),
``precision_side_deg`` (|azimuth| >= 30; thesis 0.26-0.27 deg), ``precision_deg`` when the
design has no aiming directions, ``sample_elevation_mean_deg`` (mean over trials of the
samples' mean elevation), ``precision_<level>_deg`` per viewing condition, ``sway_path_<level>_m`` (3-D Sway Path of the eye, as in Paper I), and
``hmd_to_hud_sway_path_ratio`` (this study's mean Sway Path over the HUD study's, per common
viewing level, averaged; thesis 6.3.2: "about twice as long for all viewing conditions") when
the HUD study's ``sway_conditions`` results exist (parameters ``hud_study``, ``hud_analysis``).
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.results import AnalysisResult
from pipeline.stats.design import compare, design_of
from pipeline.stats.groups import bootstrap_ci

from . import _aiming as A
from ._design import design_factors

NAME = "aiming_precision"
INPUTS = ["ingested", "preprocessed", "{hud_study}/{hud_analysis}"]
PARAMETERS = A.PARAMETERS + (
    Param("n_boot", int, 2000, "bootstrap resamples of every interval", min=1),
    Param("hud_study", str, "hud-boresight", "the HUD study whose Sway Path the ratio divides by"),
    Param("hud_analysis", str, "sway_conditions", "its posture analysis"),
)
log = logging.getLogger("boresight.analyses.aiming_precision")


def _compare(data, dv, factor, subject, seed, n_boot, na: dict, between=()) -> list:
    """The design's test of ``dv`` over the levels of ``factor``
    (:func:`pipeline.stats.design.compare`); what could not be tested goes into ``na``."""
    if factor not in data.columns or data[factor].nunique() < 2:
        return []
    c = compare(data, dv, factor, subject=subject, between=between, n_boot=n_boot, seed=seed)
    if c.reason:
        na[f"{dv} across {factor}"] = c.reason
    return c.tests


def _mean_ci(table, value, subject, seed, n_boot):
    """Mean over units of the unit means, with a percentile bootstrap CI over the units
    (subjects; the trials of a single subject)."""
    unit = subject if table[subject].nunique() > 1 else "trial"
    m = table.groupby(unit)[value].mean().to_numpy(float)
    lo, hi, _ = bootstrap_ci(
        lambda i: np.mean(m[i], axis=-1), len(m), n_boot, seed, vectorized=True
    )
    return float(np.mean(m)), lo, hi


def hud_sway_path_ratio(
    table: pd.DataFrame, viewing: str, hud_study: str, hud_analysis: str, inputs
) -> tuple[float | None, dict | None]:
    """``mean SP(this study) / mean SP(HUD study)`` per common viewing level, averaged.

    Reads the HUD study's results envelope ``data/<hud_study>/results/<hud_analysis>.json``,
    estimates ``sway_path_mean_mm_<level>`` (analyses/sway_conditions.py: the 3-D Sway Path of
    the eye, as here). ``(None, None)`` when the HUD study has not run.
    """
    ref = f"{hud_study}/{hud_analysis}"
    env = inputs.result(ref)
    if env is None or viewing not in table.columns:
        return None, None
    est = env.get("estimates", {})
    m = table.groupby(table[viewing].astype(str))["sway_path_m"].mean() * 1e3
    ratios = [
        m[lv] / est[f"sway_path_mean_mm_{lv}"]
        for lv in m.index
        if (est.get(f"sway_path_mean_mm_{lv}") or 0) > 0
    ]
    if not ratios:
        log.info(f"{ref}: no sway_path_mean_mm_<level> for {', '.join(m.index)}; ratio omitted")
        return None, None
    return float(np.mean(ratios)), inputs.result_record(ref)


def run(study, params: dict, inputs) -> AnalysisResult:
    opts = params
    seed = int(params["seed"])
    n_boot = int(params["n_boot"])
    source = inputs
    samples, trials, inputs = A.load(source, opts)
    table = A.trial_measures(samples, trials, opts, compensate=False)
    opts.update(A.roles(study, {}, opts, table))
    subj, view = opts["subject"], opts["viewing"] or "viewing"
    az, el = "azimuth_nominal_deg", "elevation_nominal_deg"
    within, between = design_factors(study, trials)
    design = design_of(table, subj, [f for f in within + between if f in table.columns])
    ss = np.random.SeedSequence(seed)
    s_view, s_sp, s_az, s_el, s_est = ss.spawn(5)
    tests, est, figs, na = [], {}, [], {}
    positions = A.has_positions(samples)
    if not positions:
        na["sway_path_m"] = "orientation-only samples: no head positions, no Sway Path"

    # ---- viewing conditions (figs. 6.3 and 6.4)
    if view in table.columns and table[view].nunique() >= 2:
        vt = table
        if table[az].notna().any():
            ahead = table[(table[az] == 0) & (table[el].fillna(0) == 0)]
            if ahead[view].nunique() == table[view].nunique():
                vt = ahead
        tests += _compare(vt, "adcd_deg", view, subj, s_view, n_boot, na, between)
        if positions:
            tests += _compare(vt, "sway_path_m", view, subj, s_sp, n_boot, na, between)
        for lv, g in vt.groupby(view):
            est[f"precision_{lv}_deg"] = float(g.groupby(subj)["adcd_deg"].mean().mean())
            if positions:
                est[f"sway_path_{lv}_m"] = float(g.groupby(subj)["sway_path_m"].mean().mean())
        if positions:
            figs += A.figure(
                opts,
                A.box_figure,
                study.name,
                "fig6_3_sway_path_viewing",
                vt,
                view,
                "sway_path_m",
                "Sway Path",
                "mm",
                scale=1e3,
                caption="Fig. 6.3: Sway Path of the eye (3-D) for the viewing "
                "conditions (one value per trial).",
            )
        figs += A.figure(
            opts,
            A.box_figure,
            study.name,
            "fig6_4_adcd_viewing",
            vt,
            view,
            "adcd_deg",
            "Angular Distance from Center Direction",
            "deg",
            caption="Fig. 6.4: Angular Distance from Center Direction for the "
            "viewing conditions (one value per trial).",
        )
        ratio, rin = hud_sway_path_ratio(
            vt, view, params["hud_study"], params["hud_analysis"], source
        )
        if ratio is not None:
            est["hmd_to_hud_sway_path_ratio"] = ratio
            inputs.append(rin)

    # ---- aiming directions (fig. 6.5)
    dt = A.aiming_trials(table, opts)
    if dt[az].notna().any():
        dt["abs_azimuth_deg"] = dt[az].abs()
        dt["abs_elevation_deg"] = dt[el].abs()
        tests += _compare(dt, "adcd_deg", "abs_azimuth_deg", subj, s_az, n_boot, na)
        tests += _compare(dt, "adcd_deg", "abs_elevation_deg", subj, s_el, n_boot, na)
        e1, e2 = s_est.spawn(2)
        straight = dt[dt["abs_azimuth_deg"] == 0]
        side = dt[dt["abs_azimuth_deg"] >= 30]
        for key, part, s in (("straight", straight, e1), ("side", side, e2)):
            if len(part):
                m, lo, hi = _mean_ci(part, "adcd_deg", subj, s, n_boot)
                est[f"precision_{key}_deg"] = m
                est[f"precision_{key}_ci_low_deg"] = lo
                est[f"precision_{key}_ci_high_deg"] = hi
        pts = A.figure_points(samples, dt["trial"]) if opts["figures"] else None
        figs += A.figure(
            opts,
            A.direction_grid_figure,
            study.name,
            "fig6_5_adcd_directions",
            pts,
            dt,
            "adcd_deg",
            caption="Fig. 6.5: Head yaw and pitch around the mean direction per aiming "
            "direction (azimuth, elevation), with the mean Angular Distance from Center "
            "Direction; positive yaw is to the right, positive pitch up.",
        )
    else:
        # no aiming directions (free viewing, one target): the precision of all these trials
        m, lo, hi = _mean_ci(dt, "adcd_deg", subj, s_est, n_boot)
        est.update({"precision_deg": m, "precision_ci_low_deg": lo, "precision_ci_high_deg": hi})
        na["precision by aiming direction"] = (
            f"no numeric direction factors ({opts['azimuth']!r}, {opts['elevation']!r}): "
            f"precision_deg is over all {'aiming-task' if len(dt) < len(table) else ''} trials"
        )
    if design.kind == "single trial":
        na["tests"] = "one trial: descriptive measures only"
    est["sample_elevation_mean_deg"] = float(table["sample_elevation_mean_deg"].mean())
    est["n_trials"] = float(len(table))
    est["n_dropped_samples"] = float(table["n_dropped"].sum())
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tests,
        estimates=est,
        parameters={k: v for k, v in opts.items()},
        inputs=inputs,
        seed=seed,
        figures=figs,
        design=design.as_dict(),
        not_applicable=na,
        per_trial=A.per_trial(table, opts),
    )
