"""SPAAM sessions of a calibration study, calibrated in one batch (Papers VI-VII).

Each alignment log (``[tracker] format = "alignments"``: per alignment the head pose, the
crosshair pixel and the world marker) is one calibration session. The markers are expressed
in head coordinates (``X_i = R_i^T (M_i - p_i)``, thesis 5.5), the camera matrix is solved by
the normalised DLT (the calibration core's ``dlt_batch``) and decomposed by both
decompositions. Per session: the eyepoint in the head-sensor frame (RAS letters, m) from
each decomposition, the reprojection RMS (px, the aiming precision the points were acquired
with), the depth range R of the points along the principal axis (m), and, where the session
has an eyepoint-device reading beside it (``<log>.json``, thesis 6.7.1), ``t_diff``: the
distance between calibrated and measured eyepoint and its components.

Logs are read by :func:`pipeline.ingest.alignments.read_alignment_table`; the real SPAAM
sessions of Itoh & Klinker (3DUI 2014) are the ``hmd_calibration`` format
(:mod:`analyses.spaam_sessions`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.calibration import batch
from pipeline.calibration.spaam import markers_in_head

PARAMS = ("fx", "fy", "skew", "cx", "cy")


def read_alignment_log(path: Path, **options) -> pd.DataFrame:
    """The calibration core's alignment-table reader (head pose, pixel, marker per row)."""
    from pipeline.ingest.alignments import read_alignment_table

    return read_alignment_table(path, **options)


def read_hmd_calibration_session(folder: Path):
    """(points_3d (N, 3) m, points_2d (N, 2) px) of one HMD-Calibration session folder."""
    from pipeline.ingest.hmd_calibration import read_session

    s = read_session(folder)
    return s.points_3d_m, s.points_2d_px


def calibrate_sets(X_list, x_list) -> pd.DataFrame:
    """Both decompositions of the DLT of each correspondence set (lists of arrays), batched by
    number of points; one row per set and decomposition."""
    by_n: dict[int, list[int]] = {}
    for i, X in enumerate(X_list):
        by_n.setdefault(len(X), []).append(i)
    out = []
    for n, idx in by_n.items():
        X = np.stack([X_list[i] for i in idx])
        x = np.stack([x_list[i] for i in idx])
        P = batch.dlt_batch(X, x)
        rms = batch.reprojection_rms_batch(P, X, x)
        depth = np.einsum("bj,bnj->bn", P[:, 2, :3], X) + P[:, 2, 3:4]
        R = depth.max(axis=1) - depth.min(axis=1)
        for method in ("rq", "closed-form"):
            d = batch.decompose_batch(P, method=method)
            for k, i in enumerate(idx):
                r = {
                    "set": i,
                    "decomposition": method,
                    "n_points": n,
                    "reprojection_rms_px": rms[k],
                    "depth_range_m": R[k],
                    "eyepoint_x_m": d["C"][k, 0],
                    "eyepoint_y_m": d["C"][k, 1],
                    "eyepoint_z_m": d["C"][k, 2],
                }
                for p in PARAMS:
                    r[f"{p}_px"] = d[p][k]
                for j, a in enumerate("xyz"):
                    r[f"r{a}_deg"] = d["euler_deg"][k, j]
                out.append(r)
    return pd.DataFrame(out).sort_values(["set", "decomposition"]).reset_index(drop=True)


def _columns(df: pd.DataFrame, names) -> np.ndarray:
    """``df[list(names)].to_numpy(float)``, one column at a time (no intermediate frame)."""
    return np.column_stack([df[n].to_numpy(float) for n in names])


def calibrate_study_sessions(inputs) -> pd.DataFrame:
    """One row per session and decomposition of a calibration study's raw alignment logs
    (read through the analysis's :class:`pipeline.contract.Inputs`), with the design fields
    (subject, pattern, repetition, ...) and the device reading."""
    study = inputs.study
    files = inputs.raw_files()
    X_list, x_list, meta = [], [], []
    for rf in files:
        df = read_alignment_log(inputs.record(rf.path), **study.reader_options())
        X = markers_in_head(
            _columns(df, ("head_x_m", "head_y_m", "head_z_m")),
            _columns(df, ("head_qw", "head_qx", "head_qy", "head_qz")),
            _columns(df, ("marker_x_m", "marker_y_m", "marker_z_m")),
        )
        X_list.append(X)
        x_list.append(_columns(df, ("u_px", "v_px")))
        m = {"session": rf.trial, "source": rf.rel, **rf.fields}
        side = rf.path.with_suffix(".json")
        if side.exists():
            dev = json.loads(inputs.record(side).read_text()).get("eyepoint_device", {})
            for a in "xyz":
                if f"eye_{a}_m" in dev:
                    m[f"measured_eyepoint_{a}_m"] = float(dev[f"eye_{a}_m"])
        meta.append(m)
    res = calibrate_sets(X_list, x_list)
    res = pd.DataFrame(meta).iloc[res["set"]].reset_index(drop=True).join(res)
    if "measured_eyepoint_x_m" in res:
        d = np.column_stack(
            [res[f"eyepoint_{a}_m"] - res[f"measured_eyepoint_{a}_m"] for a in "xyz"]
        )
        for j, a in enumerate("xyz"):
            res[f"t_diff_{a}_m"] = d[:, j]
        res["t_diff_m"] = np.sqrt((d**2).sum(axis=1))
    return res


def simulated_term_sessions(study, on, memo: dict | None = None) -> pd.DataFrame:
    """The study's simulated sessions again, with only the eye and display terms named in ``on``
    (:data:`pipeline.simulate.spaam.MODEL_TERMS`) switched on and the same seeds, subjects'
    eyes and draws as ``boresight simulate``; calibrated as :func:`calibrate_study_sessions`
    does (both decompositions, ``t_diff`` against the device reading). In memory: the
    alignment logs are rounded as the written logs are (6 decimals for poses). ``memo``: kept
    between calls for different ``on`` (the draws that do not depend on the terms are then
    simulated once, :func:`pipeline.simulate.spaam.simulate_session`)."""
    from pipeline.simulate.eye import draw_eye_offsets, skull_model
    from pipeline.simulate.spaam import simulate_session, with_terms
    from pipeline.simulate.study import child_rng, trial_cells

    cfg = with_terms(study.config.get("simulate", {}), on)
    seed = int(cfg["seed"])
    cells = trial_cells(study)
    ecfg = cfg.get("eye", {})
    mean, sd = skull_model(ecfg.get("model", "hmd"), ecfg.get("mean_m"), ecfg.get("sd_m"))
    X_list, x_list, meta = [], [], []
    for i, s in enumerate(study.subjects):
        e_off = draw_eye_offsets(child_rng(seed, i, 0), mean, sd)[0]
        for j, cell in enumerate(cells[s]):
            pat = str(cell.get("pattern", cfg.get("pattern", "Magic")))
            ses = simulate_session(child_rng(seed, i, 1 + j), cfg, pat, e_off, memo)
            r = np.round(ses["rows"], 6)
            X_list.append(markers_in_head(r[:, 2:5], r[:, 5:9], r[:, 11:14]))
            x_list.append(np.round(ses["rows"][:, 9:11], 3))
            dev = ses["device"]
            meta.append(
                {
                    "session": f"{s}/{j}",
                    **{f"measured_eyepoint_{a}_m": dev[f"eye_{a}_m"] for a in "xyz"},
                    "true_skew_px": _true_skew(ses["truth"]),
                }
            )
    res = calibrate_sets(X_list, x_list)
    res = pd.DataFrame(meta).iloc[res["set"]].reset_index(drop=True).join(res)
    d = np.column_stack([res[f"eyepoint_{a}_m"] - res[f"measured_eyepoint_{a}_m"] for a in "xyz"])
    for j, a in enumerate("xyz"):
        res[f"t_diff_{a}_m"] = d[:, j]
    res["t_diff_m"] = np.sqrt((d**2).sum(axis=1))
    return res


def _true_skew(truth: dict) -> float:
    from pipeline.calibration.decompose import decompose

    P = np.array([[truth[f"P{r}{c}"] for c in range(4)] for r in range(3)])
    return float(decompose(P, "rq").skew)
