"""Head-aiming accuracy, renormalised to the reference marker (Paper IV, figs. 6.8-6.9).

The background markers' positions in the tracker frame were not known, so (thesis 6.4.1)
"define the middle background marker at (0°, 0°) as reference, and renormalize all datasets
according to this reference point". Here a dataset group is one subject's session
(subject x repetition); its renormalisation is the rotation that carries the mean direction
``m₀`` of its (0°, 0°) trial onto straight ahead, ``R = Rx(-e₀) Rz(a₀)`` with ``(a₀, e₀)``
the Fick angles of ``m₀`` (azimuth positive right, elevation up). A rotation, rather than a
subtraction of angles, because a misaligned tracker frame is a rotation: it is removed exactly
at every azimuth.

Per trial the renormalised mean direction gives the yaw and pitch offsets from the nominal
marker direction; per direction their mean and the principal component of the pooled scatter
(fig. 6.8, dashed line), and the individual datasets labelled ``subject:repetition`` for one
direction (fig. 6.9, default (60°, 10°)). The effects of azimuth and elevation on the yaw SD
and on the pitch SD: a repeated-measures ANOVA (pingouin) of the log SD on the subject x
direction means (repetitions averaged), sphericity-corrected (Huynh-Feldt; the
Greenhouse-Geisser epsilon in the note), with generalized η²;
the thesis's two-way ANOVA of every dataset as an independent observation (statsmodels OLS,
type II) is kept as a labelled replication.

Estimates: ``accuracy_offset_deg`` (mean angular distance of the renormalised mean direction
from the nominal marker over all non-reference trials), ``accuracy_<az>_<el>_yaw_deg`` and
``..._pitch_deg`` per direction.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.errors import InputError
from pipeline.measures import aiming as am
from pipeline.results import AnalysisResult, TestResult
from pipeline.stats.apa import apa_effect, apa_f
from pipeline.stats.repeated import rm_anova

from . import _aiming as A

NAME = "aiming_accuracy"
INPUTS = ["ingested", "preprocessed"]
PARAMETERS = A.PARAMETERS + (
    Param(
        "reference_azimuth_deg",
        float,
        0.0,
        "azimuth of the marker every session is renormalised to, deg",
    ),
    Param("reference_elevation_deg", float, 0.0, "its elevation, deg"),
    Param("label_azimuth_deg", float, 60.0, "azimuth of the direction shown in fig. 6.9, deg"),
    Param("label_elevation_deg", float, 10.0, "its elevation, deg"),
)


def renormalisation(m0):
    """Rotation (``scipy.spatial.transform.Rotation``) carrying direction ``m0`` to straight
    ahead (0°, 0°): ``Rx(-e₀) Rz(a₀)``."""
    from scipy.spatial.transform import Rotation

    a0, e0 = am.direction_angles(np.asarray(m0, float))
    # direction_from_angles(a, e) = Rz(-a) Rx(e) ŷ, so its inverse is Rx(-e) Rz(a)
    # (scipy composes right to left: Rz(a) is applied first)
    return Rotation.from_euler("x", float(-e0), degrees=True) * Rotation.from_euler(
        "z", float(a0), degrees=True
    )


def principal_component_deg(yaw, pitch) -> float:
    """Angle (degrees from the yaw axis, in (-90, 90]) of the first principal component."""
    x = np.c_[yaw, pitch]
    x = x[np.isfinite(x).all(1)]
    if len(x) < 3:
        return float("nan")
    w, v = np.linalg.eigh(np.cov(x.T))
    pc = v[:, -1]
    ang = float(np.degrees(np.arctan2(pc[1], pc[0])))
    return ang - 180.0 if ang > 90 else ang + 180.0 if ang <= -90 else ang


def two_way_anova(table: pd.DataFrame, dv: str, a: str, b: str) -> list[TestResult]:
    """The thesis's two-way ANOVA ``dv ~ C(a) * C(b)`` (statsmodels OLS, type II), partial η²,
    with every dataset an independent observation (a replication, not the inference)."""
    import statsmodels.formula.api as smf

    # statsmodels.api's anova_lm, without importing the rest of statsmodels.api
    from statsmodels.stats.anova import anova_lm

    d = table[[dv, a, b]].dropna().rename(columns={dv: "_y", a: "_a", b: "_b"})
    form = (
        "_y ~ C(_a) * C(_b)"
        if d["_b"].nunique() > 1 and d["_a"].nunique() > 1
        else ("_y ~ C(_a)" if d["_a"].nunique() > 1 else "_y ~ C(_b)")
    )
    fit = smf.ols(form, data=d).fit()
    aov = anova_lm(fit, typ=2)
    ss_res = float(aov.loc["Residual", "sum_sq"])
    df_res = float(aov.loc["Residual", "df"])
    names = {"C(_a)": a, "C(_b)": b, "C(_a):C(_b)": f"{a} x {b}"}
    out = []
    for term in aov.index:
        if term == "Residual":
            continue
        F, p = float(aov.loc[term, "F"]), float(aov.loc[term, "PR(>F)"])
        df1 = float(aov.loc[term, "df"])
        eta = float(aov.loc[term, "sum_sq"]) / (float(aov.loc[term, "sum_sq"]) + ss_res)
        out.append(
            TestResult(
                name=f"{dv}: effect of {names.get(term, term)} (datasets as independent, as in "
                f"the thesis)",
                test="two-way ANOVA (type II)",
                statistic=F,
                statistic_name="F",
                df=[df1, df_res],
                p=p,
                n=int(len(d)),
                effect_size=eta,
                effect_size_name="partial eta squared",
                apa=apa_f(F, df1, df_res, p, apa_effect("ηp²", eta)),
                unit=f"datasets treated as independent ({len(d)} subject x direction x "
                f"repetition SDs)",
                role="replication",
                note="OLS on one SD per dataset; the datasets of a subject are not independent",
            )
        )
    return out


def accuracy_tests(tab: pd.DataFrame, dv: str, az: str, el: str, subject: str) -> list:
    """Repeated-measures ANOVA of log SD over azimuth x elevation on subject x direction means
    (repetitions averaged; Huynh-Feldt corrected, generalized η²)."""
    d = tab[[subject, az, el, dv]].dropna().copy()
    d = d[d[dv] > 0]
    d[f"log_{dv}"] = np.log(d[dv])
    within = [f for f in (az, el) if d[f].nunique() > 1]
    if not within or d[subject].nunique() < 2:
        return []
    return rm_anova(d, f"log_{dv}", within, subject, dv_label=f"log {dv}")


def _fig_accuracy(study, pts, per_dir, caption):
    from pipeline.report.style import PALETTE, PanelGrid, axis_label, save_figure

    az = sorted(per_dir["azimuth_nominal_deg"].unique())
    el = sorted(per_dir["elevation_nominal_deg"].unique(), reverse=True)
    lim = (
        float(
            np.nanquantile(
                np.abs(pts[["yaw_offset_deg", "pitch_offset_deg"]].to_numpy(float)), 0.995
            )
        )
        * 1.1
        if len(pts)
        else 1.0
    )
    lim = max(lim, 1e-3)
    grid = PanelGrid(len(el), len(az), lim, width="double", height_in=1.3 * len(el) + 0.4)
    p_az, p_el = pts["azimuth_nominal_deg"].to_numpy(), pts["elevation_nominal_deg"].to_numpy()
    yaw, pitch = pts["yaw_offset_deg"].to_numpy(float), pts["pitch_offset_deg"].to_numpy(float)
    for i, e in enumerate(el):
        for j, a in enumerate(az):
            sel = (p_az == a) & (p_el == e)
            grid.scatter(i, j, yaw[sel], pitch[sel])
            grid.plot(i, j, 0, 0, "+", color="red", markersize=8, mew=1.5)
            r = per_dir[(per_dir.azimuth_nominal_deg == a) & (per_dir.elevation_nominal_deg == e)]
            if len(r):
                r = r.iloc[0]
                grid.plot(
                    i,
                    j,
                    r.mean_yaw_offset_deg,
                    r.mean_pitch_offset_deg,
                    "o",
                    mfc="none",
                    color=PALETTE[2],
                    markersize=7,
                    mew=1.5,
                )
                if np.isfinite(r.principal_component_deg):
                    t = np.radians(r.principal_component_deg)
                    grid.plot(
                        i,
                        j,
                        r.mean_yaw_offset_deg + lim * np.array([-1, 1]) * np.cos(t),
                        r.mean_pitch_offset_deg + lim * np.array([-1, 1]) * np.sin(t),
                        "--",
                        color="k",
                        lw=0.8,
                    )
            grid.title(i, j, f"({a:g}°, {e:g}°)")
    grid.finish(
        axis_label("Yaw offset", "deg"),
        axis_label("Pitch offset", "deg"),
        s=0.5,
        alpha=0.3,
        lw=0,
        color=PALETTE[0],
    )
    return save_figure(grid.fig, study, "fig6_8_accuracy_directions", caption=caption)


def _fig_labels(study, pts, tab, a, e, rep, caption):
    from matplotlib.colors import to_rgba_array

    from pipeline.report.style import axis_label, level_colors, new_figure, save_figure

    s = pts[(pts.azimuth_nominal_deg == a) & (pts.elevation_nominal_deg == e)]
    t = tab[(tab.azimuth_nominal_deg == a) & (tab.elevation_nominal_deg == e)]
    subs = sorted(t["subject"].unique())
    col = level_colors(subs)
    fig, ax = new_figure(width="single", height_in=3.2)
    # every dataset's points, dataset after dataset (the later on top), in one scatter
    at = {tr: k for k, tr in enumerate(t["trial"])}
    order = s["trial"].map(at)
    s = s.assign(_k=order).dropna(subset=["_k"]).sort_values("_k", kind="stable")
    subject_of = dict(zip(t["trial"], t["subject"]))
    ax.scatter(
        s.yaw_offset_deg,
        s.pitch_offset_deg,
        s=0.5,
        alpha=0.3,
        lw=0,
        color=to_rgba_array([col[subject_of[tr]] for tr in s["trial"]]),
        rasterized=True,
    )
    reps = t[rep] if rep in t.columns else [None] * len(t)
    for sub, rp, y, p in zip(t["subject"], reps, t["yaw_offset_deg"], t["pitch_offset_deg"]):
        lab = f"{sub}:{rp}" if rep in t.columns else str(sub)
        ax.annotate(lab, (y, p), fontsize=6, color=col[sub], ha="center", va="center")
    ax.plot(0, 0, "+", color="red", markersize=9, mew=1.5)
    ax.set_xlabel(axis_label("Yaw offset", "deg"))
    ax.set_ylabel(axis_label("Pitch offset", "deg"))
    ax.set_title(f"({a:g}°, {e:g}°)", fontsize=8)
    return save_figure(fig, study, "fig6_9_accuracy_subjects", caption=caption)


def run(study, params: dict, inputs) -> AnalysisResult:
    opts = params
    seed = int(params["seed"])
    samples, trials, inputs = A.load(inputs, opts)
    table = A.aiming_trials(A.trial_measures(samples, trials, opts, compensate=False), opts)
    az, el, subj = "azimuth_nominal_deg", "elevation_nominal_deg", opts["subject"]
    rep = opts["repetition"]
    if table[az].isna().all():
        raise InputError(
            f"accuracy needs the marker directions: no numeric factor {opts['azimuth']!r}",
            path=study.toml_path,
            key="design.factors",
        )
    group = [subj] + ([rep] if rep in table.columns else [])
    ref_a, ref_e = float(params["reference_azimuth_deg"]), float(params["reference_elevation_deg"])
    rot = {}
    for key, g in table.groupby(group, sort=True):
        r = g[(g[az] == ref_a) & (g[el] == ref_e)]
        if len(r) == 0:
            raise InputError(
                f"dataset group {key} has no reference trial at ({ref_a:g}°, {ref_e:g}°)",
                path=study.toml_path,
                key="design.factors",
            )
        rot[key if isinstance(key, tuple) else (key,)] = r
    sm = A.by_trial(samples)
    rows, pts = [], {k: [] for k in ("trial", az, el, "yaw_offset_deg", "pitch_offset_deg")}
    # the trials' rows as dicts (the values a row of iterrows holds) and each group's trials
    # by one mask over the whole columns, in table order
    records = table.to_dict("records")
    cols = {c: table[c].to_numpy() for c in group}
    for key, ref in rot.items():
        inside = np.ones(len(table), bool)
        for c, v in zip(group, key):
            inside &= cols[c] == v
        m0 = np.nanmean(np.vstack([am.mean_direction(sm[t][2]) for t in ref["trial"]]), axis=0)
        R = renormalisation(m0)
        for i in np.flatnonzero(inside):
            tr = records[i]
            d = R.apply(sm[tr["trial"]][2])
            d = d[np.isfinite(d).all(1)]
            md = am.mean_direction(d)
            ma, me = am.direction_angles(md)
            nominal = am.direction_from_angles(tr[az], tr[el])
            off = float(np.degrees(np.arccos(np.clip(md @ nominal, -1, 1))))
            rows.append(
                {
                    **tr,
                    "yaw_offset_deg": float(ma - tr[az]),
                    "pitch_offset_deg": float(me - tr[el]),
                    "offset_deg": off,
                    "reference": bool(tr[az] == ref_a and tr[el] == ref_e),
                }
            )
            idx = np.linspace(0, len(d) - 1, min(len(d), 150)).round().astype(int)
            sa, se = am.direction_angles(d[idx])
            pts["trial"].append(np.full(len(idx), tr["trial"], dtype=object))
            pts[az].append(np.full(len(idx), tr[az], dtype=float))
            pts[el].append(np.full(len(idx), tr[el], dtype=float))
            pts["yaw_offset_deg"].append(sa - tr[az])
            pts["pitch_offset_deg"].append(se - tr[el])
    tab = pd.DataFrame(rows)
    # the samples drawn (150 per dataset): the scatter of figs. 6.8-6.9 and the principal
    # component of each direction
    pts = pd.DataFrame({k: np.concatenate(v) for k, v in pts.items()})
    per_dir = []
    for (a, e), g in tab.groupby([az, el], sort=True):
        p = pts[(pts[az] == a) & (pts[el] == e)]
        per_dir.append(
            {
                az: a,
                el: e,
                "n_datasets": len(g),
                "mean_yaw_offset_deg": g.yaw_offset_deg.mean(),
                "mean_pitch_offset_deg": g.pitch_offset_deg.mean(),
                "sd_yaw_offset_deg": g.yaw_offset_deg.std(ddof=1),
                "sd_pitch_offset_deg": g.pitch_offset_deg.std(ddof=1),
                "principal_component_deg": principal_component_deg(
                    p.yaw_offset_deg, p.pitch_offset_deg
                ),
            }
        )
    per_dir = pd.DataFrame(per_dir)
    est = {
        "accuracy_offset_deg": float(tab.loc[~tab.reference, "offset_deg"].mean())
        if (~tab.reference).any()
        else float("nan")
    }
    for r in per_dir.itertuples():
        k = f"accuracy_{getattr(r, az):g}_{getattr(r, el):g}".replace("-", "m")
        est[f"{k}_yaw_deg"] = r.mean_yaw_offset_deg
        est[f"{k}_pitch_deg"] = r.mean_pitch_offset_deg
    tests = []
    for dv in ("sd_yaw_deg", "sd_pitch_deg"):
        if tab[az].nunique() > 1 or tab[el].nunique() > 1:
            tests += accuracy_tests(tab, dv, az, el, subj)
    for dv in ("sd_yaw_deg", "sd_pitch_deg"):
        if tab[az].nunique() > 1 or tab[el].nunique() > 1:
            tests += two_way_anova(tab, dv, az, el)
    figs = A.figure(
        opts,
        _fig_accuracy,
        study.name,
        pts,
        per_dir,
        caption="Fig. 6.8: Aiming accuracy per aiming direction after "
        "renormalising every session to the (0°, 0°) marker: red cross "
        "the marker, green circle the mean of all datasets, dashed line "
        "the principal component of the scatter.",
    )
    la = float(params["label_azimuth_deg"])
    le = float(params["label_elevation_deg"])
    if not ((tab[az] == la) & (tab[el] == le)).any():
        la, le = float(tab[az].max()), float(tab.loc[tab[az] == tab[az].max(), el].max())
    figs += A.figure(
        opts,
        _fig_labels,
        study.name,
        pts,
        tab,
        la,
        le,
        rep,
        caption=f"Fig. 6.9: The individual datasets (subject:repetition) of "
        f"head-aiming accuracy for direction ({la:g}°, {le:g}°).",
    )
    out = pd.concat(
        [tab.assign(kind="dataset"), per_dir.assign(kind="direction")], ignore_index=True
    )
    per_trial = A.per_trial(tab, opts).join(
        tab[["yaw_offset_deg", "pitch_offset_deg", "offset_deg", "reference"]]
    )
    for t in tests:
        if not t.unit:
            t.unit = f"datasets (trials, N = {t.n}) treated as independent, as in the thesis"
    na = {}
    if (tab[az].nunique() > 1 or tab[el].nunique() > 1) and tab[subj].nunique() < 2:
        na["repeated-measures ANOVA of log SD"] = (
            "one subject: the test across subjects "
            "needs >= 2 subjects; the thesis's ANOVA of "
            "the datasets is shown as a replication"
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
        per_trial=per_trial,
        not_applicable=na,
    )
