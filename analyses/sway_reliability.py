"""Test-retest reliability of every sway measure across repetitions, and equivalence tests.

For each measure (the thesis's and Prieto's time-domain measures, the areas, the frequency,
diffusion and complexity measures) and each condition cell (the levels of the other within
factors), :func:`pipeline.stats.reliability.reliability` across the levels of the
``repetition`` factor: ICC(2,1), ICC(3,1) and ICC(3,k) with 95 % intervals, SEM and MDC95.
The unit of analysis is the subject (repeated trials of one subject in one repetition are
averaged). The tidy table, the tests (one per ICC form) and the estimates (ICC(2,1), SEM,
MDC95) cover the measures named in ``measures`` (``"all"``: every per-trial measure). With ``equivalence`` (a table
measure -> margin in the measure's unit) the first two repetition levels are also compared by
paired two one-sided tests (TOST) within each cell. The figure shows ICC(2,1) with its interval
per measure and cell. With one subject, or one level of the repetition factor, the result says
why reliability is not applicable (and has no table rows, tests or figure).

When the study runs sway_diffusion before this analysis (``INPUTS``: ``"sway_diffusion?"``), on
the same preprocessed table with the same diffusion and complexity parameters, its per-trial
table is read instead of computing those measures again (the same values).

Parameters: ``repetition`` (factor whose levels are the repeated measurements, default
``"repetition"``), ``measures`` (default :data:`MEASURES`), ``equivalence`` (default none),
``alpha`` (0.05, TOST), and those of sway_spectrum and sway_diffusion, which fix how the
measures are computed.
"""

from __future__ import annotations

import pandas as pd

from pipeline.contract import Param
from pipeline.errors import InputError
from pipeline.results import AnalysisResult
from pipeline.stats.reliability import equivalence, reliabilities, reliability_tests

from . import _posture as P
from . import _sway_measures as M

NAME = "sway_reliability"
#: sway_diffusion's per-trial table, when the study runs it first with the same measure
#: parameters, instead of computing the diffusion and complexity measures again
INPUTS = ["preprocessed", "sway_diffusion?"]

MEASURES = [
    "sway_path_mm",
    "distance_from_center_point_mm",
    "mean_velocity_mm_s",
    "rms_ml_mm",
    "rms_ap_mm",
    "ellipse_area_95_mm2",
    "convex_hull_area_mm2",
    "confidence_circle_area_95_mm2",
    "sway_area_per_second_mm2_s",
    "mean_frequency_hz_rd",
    "median_frequency_hz_ml",
    "median_frequency_hz_ap",
    "power_frequency_95_hz_ap",
    "diffusion_short_mm2_s_r",
    "diffusion_long_mm2_s_r",
    "critical_time_s_r",
    "sample_entropy_ap",
    "dfa_alpha_ap",
]
PARAMETERS = (
    P.PARAMETERS
    + M.SPECTRUM
    + M.DIFFUSION
    + (
        Param(
            "repetition",
            str,
            "repetition",
            "the factor (or id field) whose levels repeat the measurement",
            factor=True,
        ),
        Param(
            "measures",
            str | list[str],
            MEASURES,
            'measures in the table, tests and estimates ("all": every per-trial measure)',
        ),
        Param("equivalence", dict, {}, "measure -> TOST margin in its unit (none by default)"),
        Param("alpha", float, 0.05, "TOST significance level", min=0.0, max=0.5),
    )
)


def all_measures(eye, trials, factors, o, key=None, diffusion=None) -> tuple[pd.DataFrame, dict]:
    """One row per trial: design columns and every per-trial sway measure; the parameters
    of the spectrum and diffusion measures as used. ``diffusion``: ``(table, parameters)``
    of :func:`analyses._sway_measures.diffusion_table` computed elsewhere (sway_diffusion's
    result), used when it covers every trial."""
    tm = P.trial_measures(eye, trials, factors)
    areas, apar = M.area_table(eye)
    spec, spar, _ = M.spectrum_table(eye, o)
    if diffusion is not None and set(tm["trial"]) <= set(diffusion[0]["trial"]):
        diff, dpar = diffusion
    else:
        diff, dpar, _ = M.diffusion_table(eye, o, key=key)
    for t in (areas, spec, diff):
        tm = tm.merge(t, on="trial", how="left")
    return tm, {"areas": apar, "spectrum": spar, "diffusion": dpar}


def shared_diffusion(inputs, o: dict, eye_sha: str) -> tuple[pd.DataFrame, dict] | None:
    """sway_diffusion's per-trial diffusion and complexity measures and their parameters as
    :func:`analyses._sway_measures.diffusion_table` gives them, read from its result when the
    study runs it before this analysis (INPUTS ``"sway_diffusion?"``) on the same preprocessed
    table with the same measure parameters; None otherwise (they are computed here).

    Its table is the long form (``measure``, ``value`` per trial, measures in the order of the
    columns): turned back into one column per measure, in that order; Parquet keeps every
    float64 as it was."""
    if "sway_diffusion" not in inputs.entries():
        return None
    env = inputs.result("sway_diffusion")
    if env is None:
        return None
    prov = env.get("provenance") or {}
    theirs = prov.get("parameters") or {}
    keys = (*M.DIFFUSION_DEFAULTS, *M.COMPLEXITY_DEFAULTS)
    read = {r.get("path"): r.get("sha256") for r in prov.get("inputs") or []}
    if (
        read.get("preprocessed/eye.parquet") != eye_sha
        or any(k not in theirs or theirs[k] != o[k] for k in keys)
        or not isinstance(theirs.get("diffusion"), dict)
    ):
        return None
    long = inputs.table("results/sway_diffusion.parquet", columns=["trial", "measure", "value"])
    if long.empty or long.duplicated(["trial", "measure"]).any():
        return None
    names = list(dict.fromkeys(long["measure"]))
    wide = long.pivot(index="trial", columns="measure", values="value")[names]
    wide.columns.name = None
    return wide.reset_index(), dict(theirs["diffusion"])


def run(study, params: dict, inputs) -> AnalysisResult:
    o = params
    rep, subj = o["repetition"], o["subject"]
    reader = inputs
    eye, trials, inputs = P.load(inputs)
    if rep not in trials.columns:
        raise InputError(
            f"reliability needs repeated measurements: factor {rep!r} is not in "
            f"the trials table (columns: {', '.join(map(str, trials.columns))}); "
            f"set [[analysis]] repetition to the factor whose levels repeat the "
            f"measurement",
            key="analysis.repetition",
        )
    factors = [f for f in study.factors if f in trials.columns]
    if rep not in factors:
        factors.append(rep)
    key = inputs[0]["sha256"]
    shared = shared_diffusion(reader, o, key)
    tm, mpar = all_measures(eye, trials, factors, o, key=key, diffusion=shared)
    cells_by = [f for f in factors if f != rep]
    skip = {"rate_hz", "n_samples", "trial", "subject", "session", *factors}
    cols = [c for c in tm.columns if c not in skip and pd.api.types.is_numeric_dtype(tm[c])]
    want = o.get("measures", MEASURES)
    tested = cols if want == "all" else [c for c in want if c in cols]
    cols = tested
    groups = tm.groupby(cells_by, observed=True, sort=False) if cells_by else [((), tm)]
    rows, tests, est = [], [], {}
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        cell = ", ".join(f"{f}={v}" for f, v in zip(cells_by, key)) or "all"
        tag = "_".join(str(v) for v in key)
        # every measure of the cell in one pass (the values of reliability(), bit for bit)
        try:
            rels = reliabilities(g, [c for c in cols if g[c].notna().sum() >= 4], subj, rep)
        except InputError:
            rels = {}
        for c in cols:
            rel = rels.get(c)
            if rel is None:
                continue
            for r in rel["icc"].itertuples():
                rows.append(
                    {
                        "measure": c,
                        "unit": M.measure_unit(c),
                        "cell": cell,
                        **dict(zip(cells_by, key)),
                        "form": r.form,
                        "icc": r.icc,
                        "ci_low": r.ci_low,
                        "ci_high": r.ci_high,
                        "F": r.F,
                        "df1": r.df1,
                        "df2": r.df2,
                        "p": r.p,
                        "label": r.label,
                        "sem": rel["sem"],
                        "mdc95": rel["mdc95"],
                        "n": rel["n"],
                        "k": rel["k"],
                        "n_dropped": rel["n_dropped"],
                    }
                )
            if c in tested:
                tests += reliability_tests(rel, f"{c} ({cell})", M.measure_unit(c))
                sfx = f"{c}_{tag}" if tag else c
                est[f"icc2_1_{sfx}"] = float(rel["icc"]["icc"].iloc[0])
                est[f"sem_{sfx}"] = rel["sem"]
                est[f"mdc95_{sfx}"] = rel["mdc95"]
        for c, margin in dict(o["equivalence"]).items():
            if c not in cols:
                raise InputError(
                    f"equivalence measure {c!r} is not a sway measure; known: {', '.join(cols)}",
                    key="analysis.equivalence",
                )
            tests.append(
                equivalence(
                    g,
                    c,
                    rep,
                    subj,
                    float(margin),
                    alpha=float(o["alpha"]),
                    name=f"{c} ({cell}): repetitions equivalent within "
                    f"±{float(margin):g} {M.measure_unit(c)}",
                )
            )
    est["n_subjects"] = int(tm[subj].nunique())
    est["n_repetitions"] = int(tm[rep].nunique())
    parameters = {
        **o,
        "measures": tested,
        "measure_parameters": mpar,
        "sem": "sqrt(MS_error) of the two-way ANOVA (Weir 2005)",
        "mdc95": "1.96 * sqrt(2) * SEM",
    }
    if not rows:
        # one subject, or one level of the repetition factor: nothing to estimate, said so
        why = (
            f"test-retest reliability needs at least 2 subjects, each measured at 2 or more "
            f"levels of {rep!r} in the same condition; this study has {est['n_subjects']} "
            f"subject(s) and {est['n_repetitions']} level(s) of {rep!r}"
        )
        return AnalysisResult(
            analysis=NAME,
            study=study.name,
            table=pd.DataFrame({"measure": pd.Series(dtype=str), "icc": pd.Series(dtype=float)}),
            tests=[],
            estimates=est,
            parameters=parameters,
            inputs=inputs,
            seed=None,
            figures=[],
            not_applicable={"reliability": why},
        )
    table = pd.DataFrame(rows)
    figures = _figures(study, table, rep, tested)
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tests,
        estimates=est,
        parameters=parameters,
        inputs=inputs,
        seed=None,
        figures=figures,
    )


def _figures(study, table, rep, tested) -> list:
    from pipeline.report import figures_sway as F

    t = table[table["measure"].isin(tested)]
    if t.empty:
        return []
    n, k = int(t["n"].max()), int(t["k"].max())
    return F.reliability_figure(
        study.name,
        t,
        f"Test-retest reliability across the {k} levels of {rep}: ICC(2,1) (two-way random, "
        f"absolute agreement) with its 95 % interval per measure and condition, N = {n} "
        f"subjects; guides at .5, .75 and .9 (Koo & Li 2016: poor, moderate, good, "
        f"excellent).",
    )
