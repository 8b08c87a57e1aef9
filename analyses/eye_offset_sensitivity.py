"""Eye-offset correction and its sensitivity (Paper II, thesis 6.2.1-6.2.2).

The correction: how much the rotated skull-model offset moves each sample relative to its
trial's centre point, :math:`c_i = (e_i - \\bar e) - (p_i - \\bar p)`, per axis (the thesis
found about 2.9 mm on average, mainly anterior-posterior). The sensitivity analysis re-runs
the viewing-condition tests (Friedman and Kruskal-Wallis on Sway Path and Distance from Center
Point) with the sensor position (no offset) and with the offset lengthened and shortened by
the pooled SD of the skull model, and tabulates whether any conclusion (p < alpha) changes.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.results import AnalysisResult
from pipeline.stats import kruskal
from pipeline.stats.design import compare

from . import _posture as P
from ._design import check_roles
from .sway_conditions import MEASURES

NAME = "eye_offset_sensitivity"
INPUTS = ["preprocessed"]
PARAMETERS = P.PARAMETERS + (
    Param("alpha", float, 0.05, "significance level of a changed conclusion", min=0.0, max=1.0),
    Param("n_boot_sensitivity", int, 200, "bootstrap resamples of each re-run test", min=1),
)


def corrections_mm(eye: pd.DataFrame) -> np.ndarray:
    """(N, 3) per-sample correction in mm, centre points taken per trial."""
    e = eye[["eye_x_m", "eye_y_m", "eye_z_m"]].to_numpy(float)
    s = eye[["sensor_x_m", "sensor_y_m", "sensor_z_m"]].to_numpy(float)
    d = e - s
    dm = pd.DataFrame(d).groupby(eye["trial"].to_numpy()).transform("mean").to_numpy()
    return (d - dm) * 1e3


def not_applicable(study, o, inputs, why: str) -> AnalysisResult:
    """The result of an analysis that cannot apply to this study's data: no values, the
    reason in ``not_applicable``."""
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=pd.DataFrame({"reason": [why]}),
        estimates={},
        parameters=o,
        inputs=inputs,
        seed=int(o["seed"]),
        not_applicable={NAME: why},
    )


def run(study, params: dict, inputs) -> AnalysisResult:
    o = params
    alpha = float(o["alpha"])
    eye, trials, inputs = P.load(inputs, variants=None)  # every variant, sensor, forward
    if (
        not np.isfinite(eye["forward_x"].to_numpy(float)).any()
        or not np.isfinite(eye["sensor_x_m"].to_numpy(float)).any()
    ):
        return not_applicable(
            study,
            o,
            inputs,
            "the eye offset needs head positions and "
            "orientations; this study's samples lack "
            + (
                "orientations"
                if np.isfinite(eye["sensor_x_m"].to_numpy(float)).any()
                else "positions"
            ),
        )
    o.update(check_roles(study, {}, o, trials))
    factors = [f for f in (o["viewing"], o["background"]) if f and f in trials.columns]
    c = corrections_mm(eye)
    norm = np.linalg.norm(c, axis=1)
    per_trial = (
        pd.DataFrame(
            {
                "trial": eye["trial"].to_numpy(),
                "c": norm,
                "cx": np.abs(c[:, 0]),
                "cy": np.abs(c[:, 1]),
                "cz": np.abs(c[:, 2]),
            }
        )
        .groupby("trial")
        .mean()
    )
    est = {
        "eye_offset_correction_mean_mm": float(per_trial["c"].mean()),
        "eye_offset_correction_ml_mean_mm": float(per_trial["cx"].mean()),
        "eye_offset_correction_ap_mean_mm": float(per_trial["cy"].mean()),
        "eye_offset_correction_vertical_mean_mm": float(per_trial["cz"].mean()),
        "eye_offset_correction_p95_mm": float(np.percentile(norm, 95)),
    }
    rows, tests, na = [], [], {}
    n_boot = int(o["n_boot_sensitivity"])
    if o["viewing"] is None:
        na["sensitivity tests"] = "no vision factor (viewing) to compare"
    for variant in ("nominal", "sensor", "long", "short") if o["viewing"] else ():
        tm = P.trial_measures(eye, trials, factors, variant)
        ss = np.random.SeedSequence([int(o["seed"]), 4])
        for dv, child in zip(MEASURES, ss.spawn(len(MEASURES))):
            s1, s2 = child.spawn(2)
            cmp = compare(
                tm, dv, o["viewing"], subject=o["subject"], n_boot=n_boot, seed=s1, posthoc=False
            )
            if cmp.reason:
                na[f"{dv} across {o['viewing']}"] = cmp.reason
            found = cmp.tests[:1]  # the omnibus test of the design
            if cmp.role == "within":
                k = kruskal(tm, dv, o["viewing"], n_boot=n_boot, seed=s2)
                k.unit = f"trials (N = {k.n}) as independent, as in the thesis"
                found.append(k)
            for t in found:
                t.name = f"{dv} across {o['viewing']}, offset {variant}"
                if t.test == "Kruskal-Wallis":
                    t.role = "replication"  # trials as independent, as in the thesis
                elif variant != "nominal":
                    t.role = "secondary"  # sensitivity of the primary test
                tests.append(t)
                rows.append(
                    {
                        "variant": variant,
                        "measure": dv,
                        "test": t.test,
                        "statistic": t.statistic,
                        "df": t.df,
                        "p": t.p,
                        "n": t.n,
                        "effect_size": t.effect_size,
                        "significant": bool(t.p < alpha),
                        "apa": t.apa,
                    }
                )
    table = pd.DataFrame(
        rows,
        columns=[
            "variant",
            "measure",
            "test",
            "statistic",
            "df",
            "p",
            "n",
            "effect_size",
            "significant",
            "apa",
        ],
    )
    nominal = table[table.variant == "nominal"].set_index(["measure", "test"])["significant"]
    table["conclusion_changed"] = [
        bool(r.significant != nominal.loc[(r.measure, r.test)]) for r in table.itertuples()
    ]
    est["eye_offset_conclusions_changed"] = int(table["conclusion_changed"].sum())
    est["eye_offset_tests_compared"] = int((table.variant != "nominal").sum())
    prov = eye.attrs.get("provenance", {}).get("eye_offset", {})
    est["eye_offset_length_mm"] = float(np.linalg.norm(prov.get("vector_m", [np.nan] * 3)) * 1e3)
    est["eye_offset_pooled_sd_mm"] = float(prov.get("pooled_sd_m", np.nan) * 1e3)
    from pipeline.report import figures_posture as F

    figs = F.eye_offset_correction_figure(study.name, c)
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
        not_applicable=na,
    )
