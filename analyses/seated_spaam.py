"""Seated SPAAM verified with an eyepoint measurement device (Paper VII, thesis 6.7).

Per session (:mod:`analyses._spaam_sessions`): the eyepoint from both decompositions (RQ and
closed form) against the eyepoint the device measured, as the distance ``t_diff`` and its x, y,
z components (head-sensor frame, RAS letters); the aiming precision of the session as the RMS
reprojection error of the DLT (px); and the depth range R of the points along the principal
axis (m). Estimates: ``t_diff`` and its components per decomposition, the share of sessions
whose measured eyepoint lies below the calibrated one (``measured_eyepoint_lower_share_*``,
head frame z up), the mean distance between the two decompositions' eyepoints
(``decomposition_eyepoint_difference_mean_mm``), the mean aiming precision and depth range.
Paper VII found ``t_diff`` about 5 cm on average, no correlation between R and ``t_diff``
(Spearman's rho here, scipy), the measured eyepoint consistently lower than the calibrated
one, and a considerable difference between the two decompositions (its Table 2),
compared here parameter by parameter with the Wilcoxon signed-rank test (paired by session).

For a simulated study the sessions are also simulated again with each eye and display term
beyond the pinhole alone and all together (:func:`model_term_table`; table
``seated_spaam_model_terms`` and its figure), which says which term gives which part of
``t_diff`` and of the measured eye being lower.

The same code runs on real sessions: with ``real_sessions_dir`` naming a folder (inside the study
folder) of HMD-Calibration sessions (Itoh & Klinker 2014; one sub-folder per session), the spread of the
calibrated eyepoint across sessions is reported per axis (SD and range, mm).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.lazy import module
from pipeline.results import AnalysisResult, TestResult
from pipeline.stats.apa import apa_join, format_number, format_p

sst = module("scipy.stats", __name__, "sst")  # imported on first use

NAME = "seated_spaam"
INPUTS = ["raw", "param:real_sessions_dir"]
PARAMETERS = (
    Param(
        "real_sessions_dir",
        Path,
        None,
        "a folder of HMD-Calibration sessions (one sub-folder each), relative to the study folder",
    ),
)

PARAMS = (
    "fx_px",
    "fy_px",
    "skew_px",
    "cx_px",
    "cy_px",
    "rx_deg",
    "ry_deg",
    "rz_deg",
    "eyepoint_x_m",
    "eyepoint_y_m",
    "eyepoint_z_m",
)


def real_session_spread(folder: Path) -> pd.DataFrame:
    """Calibrate every session sub-folder of an HMD-Calibration ``dataset`` folder; one row per
    session and decomposition (eyepoint in the HMD-tracker frame, m)."""
    from analyses._spaam_sessions import calibrate_sets, read_hmd_calibration_session

    folder = Path(folder)
    names = sorted(p.name for p in folder.iterdir() if (p / "MarkerSPAAM_DataSPAAM2D.txt").exists())
    Xs, xs = zip(*(read_hmd_calibration_session(folder / n) for n in names))
    res = calibrate_sets(list(Xs), list(xs))
    res.insert(0, "session", [names[i] for i in res["set"]])
    return res


def model_term_table(study) -> pd.DataFrame:
    """Which eye and display term of the simulation gives which part of ``t_diff``.

    The study's sessions are simulated again (same seeds and draws) with no term beyond the
    pinhole, with each term of :data:`pipeline.simulate.spaam.MODEL_TERMS` alone and with all
    of them, and calibrated as the sessions are. One row per configuration: ``t_diff`` (mean
    over sessions, both decompositions), its mean components (calibrated minus measured, head
    frame RAS: x right, y anterior, z up; z > 0: the measured eye lower), the share of sessions
    with the measured eye lower, the mean distance between the RQ and closed-form eyepoints,
    the mean |skew| of the estimated and of the true camera, and the aiming precision."""
    from analyses._spaam_sessions import simulated_term_sessions
    from pipeline.simulate.spaam import MODEL_TERMS, model_terms

    t = model_terms(study.config.get("simulate", {}))
    present = {
        "eye rotation centre": t["rotation_centre_m"] > 0,
        "finite virtual image": t["virtual_image_m"] > 0,
        "tilted panel behind the magnifier": t["panel_tilt_deg"] != 0,
        "see-through viewpoint offset": bool(np.any(t["viewpoint_offset_m"])),
    }
    names = [n for n in MODEL_TERMS if present[n]]
    configs = [()] + [(n,) for n in names] + ([tuple(names)] if len(names) > 1 else [])
    rows = []
    memo: dict = {}  # the press sway of each session, the same for every configuration
    for on in configs:
        r = simulated_term_sessions(study, on, memo)
        a = r[r.decomposition == "rq"].reset_index(drop=True)
        b = r[r.decomposition == "closed-form"].reset_index(drop=True)
        dc = np.column_stack([b[f"eyepoint_{x}_m"] - a[f"eyepoint_{x}_m"] for x in "xyz"])
        rows.append(
            {
                "terms": " + ".join(on) if on else "none (pinhole: noise and device error)",
                "n_sessions": len(a),
                "t_diff_mean_mm_rq": 1000 * a.t_diff_m.mean(),
                "t_diff_mean_mm_closed_form": 1000 * b.t_diff_m.mean(),
                **{f"t_diff_{x}_mean_mm_rq": 1000 * a[f"t_diff_{x}_m"].mean() for x in "xyz"},
                "measured_eyepoint_lower_share_rq": float((a.t_diff_z_m > 0).mean()),
                "decomposition_eyepoint_difference_mean_mm": float(
                    1000 * np.linalg.norm(dc, axis=1).mean()
                ),
                "skew_abs_mean_px_estimated": float(a.skew_px.abs().mean()),
                "skew_abs_mean_px_true": float(a.true_skew_px.abs().mean()),
                "aiming_precision_px_mean": float(a.reprojection_rms_px.mean()),
            }
        )
    return pd.DataFrame(rows)


def _term_figure(study, terms: pd.DataFrame) -> list:
    from pipeline.report import style as st

    fig, ax = st.new_figure()
    y = np.arange(len(terms))
    comps = (("t_diff_mean_mm_rq", "|t_diff|"), ("t_diff_y_mean_mm_rq", "y (anterior)"))
    comps += (("t_diff_z_mean_mm_rq", "z (up)"),)
    h = 0.8 / len(comps)
    for k, (col, lab) in enumerate(comps):
        ax.barh(y + (k - 1) * h, terms[col], height=h, label=lab)
    ax.set_yticks(y)
    ax.set_yticklabels([t.replace(" + ", " +\n") for t in terms.terms], fontsize=6)
    ax.invert_yaxis()
    ax.axvline(50.0, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel(st.axis_label("calibrated (RQ) - measured eyepoint, mean of the sessions", "mm"))
    ax.legend(fontsize=6)
    parts = "; ".join(
        f"{r.terms}: t_diff {r.t_diff_mean_mm_rq:.1f} mm, z {r.t_diff_z_mean_mm_rq:+.1f} mm, "
        f"measured lower in {r.measured_eyepoint_lower_share_rq:.0%}, RQ vs closed form "
        f"{r.decomposition_eyepoint_difference_mean_mm:.2f} mm"
        for r in terms.itertuples()
    )
    return st.save_figure(
        fig,
        study.name,
        "seated_spaam_model_terms",
        caption=(
            "Which term of the simulated eye and display gives which part of the distance "
            "between calibrated and measured eyepoint (Paper VII: 5 cm on average, dashed; the "
            "measured eye lower in all 27 sessions): the sessions simulated again with the same "
            "draws, each term alone and all together; head frame x right, y anterior, z up. "
            + parts
            + ". Table: tables/seated_spaam_model_terms.csv."
        ),
    )


def run(study, params: dict, inputs) -> AnalysisResult:
    from analyses._montecarlo import write_table
    from analyses._spaam_sessions import calibrate_study_sessions
    from pipeline.report import style as st

    est, tests, figures = {}, [], []
    tables = []
    ses = None
    try:
        ses = calibrate_study_sessions(inputs)
    except Exception as e:  # no alignment logs: only the real sessions
        from pipeline.errors import StudyError

        if not isinstance(e, StudyError):
            raise
    if ses is not None and len(ses):
        tables.append(ses.assign(part="sessions"))
        for dec in ("rq", "closed-form"):
            q = ses[ses.decomposition == dec]
            tag = dec.replace("-", "_")
            if "t_diff_m" in q:
                est[f"t_diff_mean_mm_{tag}"] = float(1000 * q.t_diff_m.mean())
                for a in "xyz":
                    est[f"t_diff_{a}_mean_mm_{tag}"] = float(1000 * q[f"t_diff_{a}_m"].mean())
                # Paper VII: the measured eyepoint lower than the calibrated one (head frame z
                # up, t_diff = calibrated - measured) in every session
                est[f"measured_eyepoint_lower_share_{tag}"] = float((q.t_diff_z_m > 0).mean())
        q = ses[ses.decomposition == "rq"]
        est["aiming_precision_px_mean"] = float(q.reprojection_rms_px.mean())
        est["depth_range_m_mean"] = float(q.depth_range_m.mean())
        # the skew RQ estimates (the closed form assumes it is 0, thesis 4.2.3), RMS over sessions
        est["skew_rms_px_rq"] = float(np.sqrt((q.skew_px**2).mean()))
        if "t_diff_m" in q and len(q) >= 3:
            rho, p = sst.spearmanr(q.depth_range_m, q.t_diff_m)
            est["spearman_rho_depth_range_t_diff"] = float(rho)
            tests.append(
                TestResult(
                    name="depth range R vs t_diff (RQ)",
                    test="Spearman",
                    statistic=float(rho),
                    p=float(p),
                    n=len(q),
                    statistic_name="rho",
                    df=len(q) - 2,
                    apa=f"rs({len(q) - 2}) = {format_number(rho, None, False)}, {format_p(p)}",
                    unit=f"calibration sessions ({len(q)})",
                    note="thesis 6.7.2: no correlation found",
                )
            )
        # the two decompositions parameter by parameter (Table 2 equivalent)
        a = ses[ses.decomposition == "rq"].set_index("session")
        b = ses[ses.decomposition == "closed-form"].set_index("session").loc[a.index]
        comp = []
        for par in PARAMS:
            d = (b[par] - a[par]).to_numpy(float)
            row = {
                "parameter": par,
                "rq_mean": a[par].mean(),
                "rq_sd": a[par].std(ddof=1),
                "closed_form_mean": b[par].mean(),
                "closed_form_sd": b[par].std(ddof=1),
                "difference_mean": d.mean(),
                "difference_max_abs": np.abs(d).max(),
            }
            if np.any(np.abs(d) > 1e-9 * (1 + np.abs(a[par].to_numpy(float)))):
                w = sst.wilcoxon(b[par], a[par])
                row.update(wilcoxon_W=float(w.statistic), p=float(w.pvalue))
                tests.append(
                    TestResult(
                        name=f"{par}: closed form vs RQ",
                        test="Wilcoxon signed-rank",
                        statistic=float(w.statistic),
                        p=float(w.pvalue),
                        n=len(d),
                        statistic_name="W",
                        apa=apa_join(
                            f"W = {format_number(w.statistic)}", f"N = {len(d)}", format_p(w.pvalue)
                        ),
                        unit=f"calibration sessions ({len(d)}, paired)",
                        note="paired by session (Paper VII, Table 2)",
                    )
                )
            comp.append(row)
        comp = pd.DataFrame(comp)
        # the two decompositions' eyepoints apart, per session (Table 2: "a considerable
        # difference"; equal for a camera matrix that is an exact pinhole)
        dc = np.column_stack([b[f"eyepoint_{x}_m"] - a[f"eyepoint_{x}_m"] for x in "xyz"])
        est["decomposition_eyepoint_difference_mean_mm"] = float(
            1000 * np.linalg.norm(dc, axis=1).mean()
        )
        sim = study.config.get("simulate", {})
        if sim.get("model") == "spaam" and "t_diff_m" in q:
            terms = model_term_table(study)
            write_table(study.name, "seated_spaam_model_terms", terms)
            tables.append(terms.assign(part="model_terms"))
            figures += _term_figure(study, terms)
            slug = {"eye rotation centre": "rotation_centre"}
            slug.update({"finite virtual image": "virtual_image"})
            slug.update({"see-through viewpoint offset": "viewpoint_offset"})
            slug.update({"tilted panel behind the magnifier": "panel_tilt"})
            for r in terms.itertuples():
                on = r.terms.split(" + ")
                tag = "none" if r.Index == 0 else ("all" if len(on) > 1 else slug[on[0]])
                est[f"model_terms_{tag}_t_diff_mean_mm_rq"] = float(r.t_diff_mean_mm_rq)
                est[f"model_terms_{tag}_t_diff_z_mean_mm_rq"] = float(r.t_diff_z_mean_mm_rq)
                est[f"model_terms_{tag}_decomposition_eyepoint_difference_mean_mm"] = float(
                    r.decomposition_eyepoint_difference_mean_mm
                )
                est[f"model_terms_{tag}_skew_abs_mean_px_true"] = float(r.skew_abs_mean_px_true)
        write_table(study.name, "seated_spaam_decompositions", comp)
        write_table(study.name, "seated_spaam_sessions", ses)
        if "t_diff_m" in q:
            fig, ax = st.new_figure()
            ax.scatter(q.depth_range_m, 1000 * q.t_diff_m, s=10)
            ax.set_xlabel(st.axis_label("Depth range R of the points", "m"))
            ax.set_ylabel(st.axis_label("t_diff (calibrated - measured eyepoint)", "mm"))
            figures += st.save_figure(
                fig,
                study.name,
                "seated_spaam_R_vs_tdiff",
                caption=(
                    "Distance between calibrated (RQ) and measured eyepoint against the depth range "
                    "of the session's points, one point per session (Paper VII)."
                ),
            )
    real = inputs.path("real_sessions_dir")
    if real is not None and real.is_dir():
        rs = real_session_spread(inputs.record(real))
        tables.append(rs.assign(part="real_sessions"))
        write_table(study.name, "seated_spaam_real_sessions", rs)
        est["real_skew_rms_px_rq"] = float(
            np.sqrt((rs[rs.decomposition == "rq"].skew_px ** 2).mean())
        )
        for dec in ("rq", "closed-form"):
            q = rs[rs.decomposition == dec]
            for a in "xyz":
                v = 1000 * q[f"eyepoint_{a}_m"]
                tag = dec.replace("-", "_")
                est[f"real_eyepoint_{a}_sd_mm_{tag}"] = float(v.std(ddof=1))
                est[f"real_eyepoint_{a}_range_mm_{tag}"] = float(v.max() - v.min())
    table = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()
    return AnalysisResult(
        analysis=NAME,
        study=study.name,
        table=table,
        tests=tests,
        estimates=est,
        parameters=dict(params),
        inputs=inputs.provenance(),
        seed=None,
        figures=figures,
    )
