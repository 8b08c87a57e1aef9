"""Weibull model of translational head-aiming precision (Paper I, thesis 6.1.2, Figure 6.2).

The distances of the eye positions from each trial's centre point in one bin of the Boresight
trials, fixed in advance (``weibull_window_s``, default the thesis's 12-15 s; or ``bin``, a
number 1-10; ``bin = "best"`` takes the settling trend's best bin, chosen by the same data, and
says so), pooled over subjects, fitted (a) as the thesis did, the curve
P(x) = A·α·β^(-α)·x^(α-1)·exp(-(x/β)^α) to the histogram of the quantised distances, and (b)
by maximum likelihood with location 0, with subject-cluster bootstrap CIs, a
parametric-bootstrap Anderson-Darling p-value and an AIC comparison with the Rayleigh
distribution (α = 2), both on an effective sample (each trial thinned at its integrated
autocorrelation time; ``n_eff`` stated). ``weibull_alpha`` and ``weibull_beta`` are the ML estimates; the thesis's
curve-fit values are ``weibull_curve_alpha`` and ``weibull_curve_beta``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.errors import InputError
from pipeline.results import AnalysisResult, TestResult
from pipeline.stats import weibull_curve_fit, weibull_mle
from pipeline.stats.apa import format_number, format_p

from . import _posture as P
from . import settling_trend as S

NAME = "weibull_precision"
INPUTS = ["preprocessed"]
PARAMETERS = (
    P.PARAMETERS
    + P.BINS
    + (
        Param(
            "weibull_window_s",
            list[float],
            [12.0, 15.0],
            "the bin fitted, fixed in advance: its start and end, s (thesis 12-15 s)",
        ),
        Param(
            "bin",
            int | str,
            "window",
            "the bin fitted: 'window' (weibull_window_s), a bin "
            "1-bins, or 'best' (the settling trend's best bin, chosen by the same data)",
        ),
        Param("quantum_mm", float, 0.1, "histogram bin width of the curve fit, mm", min=0.0),
        Param(
            "n_ad_boot",
            int,
            500,
            "parametric-bootstrap samples of the Anderson-Darling test",
            min=1,
        ),
        Param(
            "n_boot_weibull",
            int,
            500,
            "subject-cluster bootstrap resamples of alpha and beta",
            min=1,
        ),
    )
)


def fixed_bin(o: dict) -> int:
    """The bin (1-based) of ``weibull_window_s`` (default the thesis's 12-15 s, Paper I), or
    ``bin`` when it is given as a number; ``bin = "best"`` takes the settling trend's best bin
    (chosen by the same data: the fit is then on a selected bin, and the report says so)."""
    nb, w = int(o["bins"]), float(o["bin_s"])
    if o.get("bin") not in (None, "window", "best"):
        b = int(o["bin"])
        if not 1 <= b <= nb:
            raise InputError(
                f"bin must be 'best', 'window' or 1-{nb}, got {o['bin']!r}", key="analysis.bin"
            )
        return b
    lo, hi = (float(v) for v in o.get("weibull_window_s", (12.0, 15.0)))
    b = int(round(lo / w)) + 1
    if abs((b - 1) * w - lo) > 1e-9 or abs(b * w - hi) > 1e-9 or not 1 <= b <= nb:
        raise InputError(
            f"weibull_window_s = [{lo:g}, {hi:g}] is not one of the {nb} bins of {w:g} s",
            key="analysis.weibull_window_s",
        )
    return b


def run(study, params: dict, inputs) -> AnalysisResult:
    o = params
    eye, trials, inputs = P.load(inputs)
    selected = o["bin"] == "best"
    # the settling trend (a mixed model) only when it picks the bin
    b, tr, design, na = S.compute(study, o, eye, trials, trend=selected)
    if selected and tr is None:  # one trial: the bin of its smallest mean DCP
        per = b.groupby("bin")["distance_from_center_point_mm"].mean()
        bin_number = int(per.idxmin())
    elif selected:
        bin_number = tr.best_bin
    else:
        bin_number = fixed_bin(o)
    ids = sorted(set(b["trial"]))
    # one subject: its trials are the resampled clusters
    clusters = trials.assign(subject=trials["trial"]) if design.unit == "trial" else trials
    found = P.bin_distance_parts(eye, clusters, ids, bin_number, int(o["bins"]), float(o["bin_s"]))
    parts = [found[t] for t in ids]  # trial order: the segments of the thinning
    x = np.concatenate([v for v, _ in parts])
    groups = np.concatenate([g for _, g in parts])
    segments = np.concatenate([np.full(len(v), i) for i, (v, _) in enumerate(parts)])
    q = float(o["quantum_mm"])
    curve = weibull_curve_fit(x, quantum=q)
    mle = weibull_mle(
        x,
        groups=groups,
        segments=segments,
        n_boot=int(o["n_boot_weibull"]),
        n_ad_boot=int(o["n_ad_boot"]),
        seed=np.random.SeedSequence([int(o["seed"]), 3]),
    )
    n_sub = len(set(groups))
    which = (
        f"bin {bin_number}, chosen as the best bin by the same data"
        if selected
        else f"bin {bin_number} ({(bin_number - 1) * float(o['bin_s']):g}-"
        f"{bin_number * float(o['bin_s']):g} s, fixed in advance)"
    )
    eff = (
        f"effective sample: each of {len(ids)} trials thinned at its autocorrelation time "
        f"(median lag {mle.thin_lag_median:g} samples), n_eff = {mle.n_eff} of {mle.n}"
    )
    tests = [
        TestResult(
            name=f"Weibull goodness of fit, {which}",
            test="Anderson-Darling (parametric bootstrap)",
            statistic=mle.ad_statistic,
            statistic_name="A2",
            p=mle.ad_p,
            n=mle.n_eff,
            apa=f"A² = {format_number(mle.ad_statistic)}, {format_p(mle.ad_p)} "
            f"({int(o['n_ad_boot'])} parametric-bootstrap samples, "
            f"n_eff = {mle.n_eff})",
            unit=f"thinned samples ({mle.n_eff} of {mle.n}, {len(ids)} trials of "
            f"{n_sub} {'trials' if design.unit == 'trial' else 'subjects'}); autocorrelation "
            f"honoured by thinning",
            note=eff,
        ),
        TestResult(
            name=f"Weibull vs Rayleigh (alpha = 2), {which}",
            test="AIC comparison",
            statistic=mle.delta_aic,
            statistic_name="delta AIC (Rayleigh - Weibull)",
            p=float("nan"),
            n=mle.n_eff,
            apa=f"ΔAIC = {format_number(mle.delta_aic)} "
            f"({'Weibull' if mle.delta_aic > 2 else 'Rayleigh' if mle.delta_aic < -2 else 'no clear'} "
            f"preference, n_eff = {mle.n_eff})",
            unit=f"thinned samples ({mle.n_eff} of {mle.n})",
            note=f"AIC Weibull {format_number(mle.aic)}, Rayleigh "
            f"{format_number(mle.rayleigh_aic)}; {eff}",
        ),
        TestResult(
            name=f"Weibull curve fit to the histogram, {which}",
            test="Pearson correlation of fitted and observed frequencies (thesis)",
            statistic=curve.r,
            statistic_name="r",
            p=float("nan"),
            n=int(len(curve.frequency)),
            apa=f"r = {format_number(curve.r, 3, False)} over "
            f"{len(curve.frequency)} bins of {q:g} mm",
            unit=f"histogram bins ({len(curve.frequency)}) of {mle.n} pooled samples",
            role="replication",
            note=f"alpha = {format_number(curve.alpha)} (SE {format_number(curve.alpha_se)}), "
            f"beta = {format_number(curve.beta)} mm (SE {format_number(curve.beta_se)}), "
            f"A = {format_number(curve.A)}",
        ),
    ]
    est = {
        "weibull_alpha": mle.alpha,
        "weibull_beta": mle.beta,
        "weibull_alpha_ci_low": mle.alpha_ci[0],
        "weibull_alpha_ci_high": mle.alpha_ci[1],
        "weibull_beta_ci_low": mle.beta_ci[0],
        "weibull_beta_ci_high": mle.beta_ci[1],
        "weibull_curve_alpha": curve.alpha,
        "weibull_curve_beta": curve.beta,
        "weibull_curve_A": curve.A,
        "weibull_curve_r": curve.r,
        "weibull_ad_statistic": mle.ad_statistic,
        "weibull_ad_p": mle.ad_p,
        "weibull_delta_aic_rayleigh": mle.delta_aic,
        "weibull_bin": bin_number,
        "weibull_n_values": mle.n,
        "weibull_n_dropped_nonpositive": mle.n_dropped_nonpositive,
        "weibull_n_subjects": n_sub,
        "weibull_n_effective": mle.n_eff,
        "weibull_thin_lag_median": mle.thin_lag_median,
        "weibull_bin_selected_by_data": float(selected),
    }
    table = pd.DataFrame(
        {
            "distance_bin_mm": curve.centres,
            "frequency_per_mm": curve.frequency,
            "curve_fit_per_mm": curve.fitted,
        }
    )
    from pipeline.report import figures_posture as F

    figs = F.weibull_figure(
        study.name, curve, mle, bin_number, float(o["bin_s"]), o.get("boresight") or "all trials"
    )
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tests,
        estimates=est,
        parameters=o,
        inputs=inputs,
        seed=int(o["seed"]),
        figures=figs,
        design=design.as_dict(),
        not_applicable=na,
    )
