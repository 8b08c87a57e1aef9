"""Aiming precision after compensating head rotation for postural sway (Paper III, figs. 6.6-6.7).

Per trial of the Boresight condition, each sample's line of sight (eye position along the head
forward vector) is intersected with the plane of the background marker at its known distance
(``target_distance_m``); the spread of these intersections (the "burn pattern"), seen from
the mean eye position, is the compensated Angular Distance from Center Direction
(:func:`pipeline.measures.aiming.sway_compensation`; thesis 6.3.2: about 0.01 deg against
0.21-0.27 deg without compensation).

- fig. 6.6: compensated yaw-pitch scatter per aiming direction;
- fig. 6.7: compensated ADCD over 10 bins of 3 s, with the best bin marked (red X); bins are
  compared within subjects (Friedman) with the linear and quadratic trend of the subjects
  (:func:`pipeline.stats.trends.settling_trend`; the thesis finds no quadratic trend after
  compensation), and with Kruskal-Wallis over bins as a labelled replication of the thesis.

Orientation-only samples have no lines of sight to intersect: the analysis then says so in one
line (``not_applicable``) and computes nothing. One subject's trials are the units of a
labelled single-subject analysis.

Estimates: ``precision_compensated_deg`` (mean over subjects of the subject means, with a
bootstrap CI over subjects), ``precision_uncompensated_deg`` (same trials),
``compensation_factor`` (uncompensated / compensated), ``best_bin_compensated``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.measures import aiming as am
from pipeline.results import AnalysisResult, TestResult

from . import _aiming as A
from ._design import label_trend_units

NAME = "sway_compensation"
INPUTS = ["ingested", "preprocessed"]
PARAMETERS = A.PARAMETERS + (
    Param("n_boot", int, 2000, "bootstrap resamples of every interval", min=1),
    Param("bins", int, 10, "number of time bins of the compensated precision", min=1),
    Param("bin_width_s", float, 3.0, "width of a time bin, s", min=0.0),
)


def binned(
    samples: pd.DataFrame,
    trials,
    distance_m: float,
    n_bins: int,
    width_s: float,
    start_s: float | None = None,
) -> pd.DataFrame:
    """Compensated and raw ADCD per trial and time bin (bin numbers 1-based).

    Bin ``k`` of a trial holds its samples with ``floor((t - t0) / width_s) = k``
    (:func:`pipeline.measures.aiming.time_bins`; ``t0`` is ``start_s`` or the trial's first
    time); a bin with fewer than 3 finite samples is left out. Every (trial, bin) is measured
    at once over the whole columns (:func:`pipeline.measures.aiming.segment_measures`).
    """
    g = A.grouped(samples)
    keep = set(str(t) for t in trials)
    sizes = np.diff(g.offsets)
    seg = np.repeat(np.arange(len(g.names)), sizes)
    t0 = (
        np.full(len(g.names), float(start_s))
        if start_s is not None
        else np.array(
            [
                np.nanmin(g.t[a:b]) if b > a else np.nan
                for a, b in zip(g.offsets[:-1], g.offsets[1:])
            ]
        )
    )
    with np.errstate(invalid="ignore"):
        b = np.floor((g.t - t0[seg]) / width_s)
    use = np.isfinite(b) & (b >= 0) & (b < n_bins)
    use &= np.array([str(n) in keep for n in g.names], bool)[seg]
    key = (seg * n_bins + np.where(use, b, 0).astype(np.int64))[use]
    cut = np.flatnonzero(key[1:] != key[:-1]) + 1
    offsets = np.r_[0, cut, len(key)]
    r = am.segment_measures(
        am.take_columns(g.eye, use),
        am.take_columns(g.dir, use),
        offsets,
        distance_m=distance_m,
        measures="adcd",
    )
    first = key[offsets[:-1]] if len(key) else np.zeros(0, np.int64)
    ok = r["n"] >= 3
    out = pd.DataFrame(
        {
            "trial": g.names[first // n_bins][ok].astype(str),
            "bin": (first % n_bins + 1)[ok].astype(int),
            "n": r["n"][ok].astype(int),
            "adcd_deg": r["adcd_deg"][ok].astype(float),
            "adcd_compensated_deg": r["adcd_compensated_deg"][ok].astype(float),
        }
    )
    return out if len(out) else pd.DataFrame()


def _fig_bins(study, per_bin, best_bin, caption):
    from pipeline.report.style import axis_label, new_figure, save_figure

    fig, ax = new_figure()
    ax.errorbar(
        per_bin["bin"],
        per_bin["mean"],
        yerr=[per_bin["mean"] - per_bin["ci_low"], per_bin["ci_high"] - per_bin["mean"]],
        marker="o",
        capsize=2,
    )
    b = per_bin[per_bin["bin"] == best_bin]
    ax.plot(b["bin"], b["mean"], "x", color="red", markersize=9, mew=2)
    ax.set_xlabel(axis_label("Bin (3 s)"))
    ax.set_ylabel(axis_label("Compensated ADCD", "deg"))
    ax.set_xticks(per_bin["bin"])
    return save_figure(fig, study, "fig6_7_compensated_bins", caption=caption)


def run(study, params: dict, inputs) -> AnalysisResult:
    opts = params
    dist = A.need_target_distance(opts, study)
    seed = int(params["seed"])
    n_boot = int(params["n_boot"])
    n_bins = int(params["bins"])
    width = float(params["bin_width_s"])
    reader = inputs
    samples, trials, inputs = A.load(reader, opts)
    if not A.has_positions(samples):
        why = A.NEEDS_POSITIONS.format(what="sway compensation")
        return AnalysisResult(
            analysis=NAME,
            study=study.name,
            table=pd.DataFrame({"reason": [why]}),
            parameters=dict(opts),
            inputs=inputs,
            seed=seed,
            not_applicable={NAME: why},
        )
    # two chains of work: the per-trial measures and fig. 6.6 here, the time bins and every
    # test alongside (a forked process when the runner has a CPU to spare); the samples are
    # grouped first, so both read the same arrays
    names = A.grouped(samples).names
    win = study.design.get("trial_window_s")
    start_s = win[0] if win else None
    # scipy.stats is imported once, before the fork, as this module's imports did before they
    # became lazy (pipeline/lazy.py): left to the processes, the run of this analysis alone was
    # slower in each of three alternating pairs
    side = reader.alongside(
        _bins_and_tests, samples, names, dist, n_bins, width, start_s, preload=("scipy.stats",)
    )
    with side:
        table = A.trial_measures(samples, trials, opts, compensate=True)
        opts.update(A.roles(study, {}, opts, table))
        dt = A.aiming_trials(table, opts)
        dt["abs_azimuth_deg"] = dt["azimuth_nominal_deg"].abs()
        ss = np.random.SeedSequence(seed)
        s_c, s_u, s_f, s_tr, s_az = ss.spawn(5)
        side.send((dt, dict(opts), n_boot, (s_c, s_u, s_tr, s_az)))
        figs = []
        pts = (
            A.figure_points(samples, dt["trial"], compensated=True, distance_m=dist)
            if opts["figures"]
            else None
        )
        figs += A.figure(
            opts,
            A.direction_grid_figure,
            study.name,
            "fig6_6_compensated_directions",
            pts,
            dt,
            "adcd_compensated_deg",
            caption=f"Fig. 6.6: Angular Distance from Center Direction per aiming direction "
            f"after head rotation compensation: lines of sight intersected with the marker "
            f"plane at {dist:g} m, seen from the mean eye position.",
        )
        est, tests, bins_table, na, best_bin = side.result()
    if best_bin is not None:  # fig. 6.7 drawn here: matplotlib is imported in one process
        figs += A.figure(
            opts,
            _fig_bins,
            study.name,
            bins_table,
            best_bin,
            caption=f"Fig. 6.7: Compensated Angular Distance from Center Direction "
            f"in {n_bins} periods of {width:g} s (mean over subjects, 95% "
            f"bootstrap CI); the red X marks the best period "
            f"(bin {best_bin}).",
        )
    est["n_trials"] = float(len(dt))
    out = dt.copy()
    if len(bins_table):
        out = pd.concat(
            [out.assign(kind="trial"), bins_table.assign(kind="bin_mean")], ignore_index=True
        )
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=out,
        tests=tests,
        estimates=est,
        parameters={k: v for k, v in opts.items()},
        inputs=inputs,
        seed=seed,
        figures=figs,
        not_applicable=na,
        per_trial=A.per_trial(dt, opts),
    )


def _bins_and_tests(receive, samples, names, dist, n_bins, width, start_s):
    """The compensated ADCD per time bin and every estimate and test of :func:`run` after the
    per-trial table: ``(estimates, tests, per-bin table, not_applicable, best bin or None)``
    (fig. 6.7 is drawn from the last two). The bins of every trial are measured before the per-trial table arrives (by
    ``receive()``); each (trial, bin) is measured on its own rows, so those of the trials
    analysed are the values :func:`binned` gives for them alone."""
    bt_all = binned(samples, names, dist, n_bins, width, start_s=start_s)
    from pipeline.stats.groups import bootstrap_ci, compare_within
    from pipeline.stats.trends import settling_trend

    dt, opts, n_boot, (s_c, s_u, s_tr, s_az) = receive()
    subj = opts["subject"]
    tests: list[TestResult] = []
    est: dict = {}

    def mean_ci(col, s):
        m = dt.groupby(subj if dt[subj].nunique() > 1 else "trial")[col].mean().to_numpy(float)
        lo, hi, _ = bootstrap_ci(
            lambda i: np.mean(m[i], axis=-1), len(m), n_boot, s, vectorized=True
        )
        return float(np.mean(m)), lo, hi

    (
        est["precision_compensated_deg"],
        est["precision_compensated_ci_low_deg"],
        est["precision_compensated_ci_high_deg"],
    ) = mean_ci("adcd_compensated_deg", s_c)
    est["precision_uncompensated_deg"], _, _ = mean_ci("adcd_deg", s_u)
    est["compensation_factor"] = (
        est["precision_uncompensated_deg"] / est["precision_compensated_deg"]
    )
    if dt["abs_azimuth_deg"].nunique() >= 2 and dt[subj].nunique() >= 2:
        tests += compare_within(
            dt,
            "adcd_compensated_deg",
            "abs_azimuth_deg",
            subj,
            n_boot=n_boot,
            seed=s_az,
            name="compensated ADCD across |azimuth| (isotropy of directions)",
        )
    # ---- 10 bins of 3 s (fig. 6.7)
    bt = pd.DataFrame()
    if len(bt_all):
        keep = set(str(t) for t in dt["trial"])
        bt = bt_all[bt_all["trial"].isin(keep)].reset_index(drop=True)
        if not len(bt):
            bt = pd.DataFrame()
    bins_table = pd.DataFrame()
    best_bin = None
    one = dt[subj].nunique() < 2  # one subject: its trials are the units
    unit = "trial" if one else subj
    na = {}
    if len(bt) and bt["bin"].nunique() >= 3 and bt["trial"].nunique() < 2:
        na["compensated ADCD across bins"] = "one trial: per-bin values only, no test"
    elif len(bt) and bt["bin"].nunique() >= 3:
        bt = bt.merge(dt[["trial", subj]], on="trial")
        tr = settling_trend(
            bt, "adcd_compensated_deg", "bin", unit, unit="deg", n_boot=n_boot, seed=s_tr
        )
        label_trend_units(tr.tests, tr.n_subjects, one_subject=one)
        tests += tr.tests
        est["best_bin_compensated"] = float(tr.best_bin)
        est["compensated_quadratic_p"] = tr.lmm.get("quadratic_p")
        bins_table = tr.per_bin
        best_bin = tr.best_bin
    return est, tests, bins_table, na, best_bin
