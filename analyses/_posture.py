"""Shared input of the postural-stability analyses (Papers I-II): eye positions per trial,
per-trial sway measures, Distance from Center Point per time bin.

Reads ``data/<study>/preprocessed/eye.parquet`` and ``preprocessed/trials.parquet`` (design
factors and what preprocessing counted). The parameters the four analyses share are
:data:`PARAMETERS` (viewing factor and its aiming level, subject column, bootstrap, seed),
:data:`ROMBERG` (the eyes-closed and eyes-open levels) and :data:`BINS` (settling bins,
thesis 6.1.2); ``boresight describe <analysis>`` lists them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.contract import Param
from pipeline.errors import InputError
from pipeline.measures.sway import binned_distance_from_center_point, sway_measures

VARIANTS = {"sensor": "sensor", "nominal": "eye", "long": "eye_long", "short": "eye_short"}


#: parameters shared by the posture analyses (each adds its own)
PARAMETERS = (
    Param("viewing", str, "viewing", "the viewing-condition factor", factor=True),
    Param(
        "background",
        str,
        "background",
        "the factor nested in it (ignored when the design has no such factor)",
    ),
    Param("boresight", str, "Boresight", "the aiming (boresight) level", level_of="viewing"),
    Param("subject", str, "subject", "the column that identifies subjects"),
    Param("n_boot", int, 2000, "bootstrap resamples of every interval", min=1),
    Param("seed", int, 0, "base seed of every bootstrap", default_from="simulate.seed"),
)

#: the two levels of the Romberg coefficient
ROMBERG = (
    Param(
        "eyes_closed",
        str,
        "EyesClosed",
        "eyes-closed level (Romberg coefficient)",
        level_of="viewing",
    ),
    Param(
        "eyes_open", str, "EyesOpen", "eyes-open level (Romberg coefficient)", level_of="viewing"
    ),
)

#: settling bins (thesis 6.1.2: 10 bins of 3 s)
BINS = (
    Param("bins", int, 10, "number of settling bins", min=1),
    Param("bin_s", float, 3.0, "width of a settling bin, s", min=0.0),
)


def load(inputs, variants=("nominal",)) -> tuple[pd.DataFrame, pd.DataFrame, list]:
    """eye table, trials table and the input records (path relative to data/<study>, sha256),
    read through the analysis's :class:`pipeline.contract.Inputs`.

    Only the columns the posture measures use are read (Parquet column projection): trial,
    time, the positions of ``variants`` (keys of :data:`VARIANTS`) and ``forward_x`` (whether
    the positions carry the eye offset, :func:`analyses._design.measured`); ``variants=None``
    reads every column.
    """
    rel = "preprocessed/eye.parquet"
    cols = None
    if variants is not None:
        names = inputs.columns(rel)
        want = ["trial", "t_s", "forward_x"] + [
            f"{VARIANTS[v]}_{a}_m" for v in variants for a in "xyz"
        ]
        cols = [c for c in names if c in want]
    eye = inputs.table(rel, columns=cols)
    trials = inputs.table("preprocessed/trials.parquet")
    trials["trial"] = trials["trial"].astype(str)
    eye["trial"] = eye["trial"].astype(str)
    return eye, trials, inputs.provenance()


def stacks(eye: pd.DataFrame, variant: str = "nominal"):
    """Yield ``(trial ids, positions (T, N, D), rate_hz)`` for groups of equal-length trials
    (interleaved copies; the measures read :func:`planar` instead)."""
    for ids, comps, rate in planar(eye, variant):
        yield ids, np.stack(comps, axis=-1), rate


def _groups(eye: pd.DataFrame):
    """``(trial ids, row starts, length)`` per group of equal-length trials, in table order;
    the rows must be grouped by trial."""
    tr = eye["trial"].to_numpy()
    if len(tr) == 0:
        return []
    cut = np.flatnonzero(tr[1:] != tr[:-1]) + 1
    starts = np.r_[0, cut]
    sizes = np.diff(np.r_[starts, len(tr)])
    ids = tr[starts]
    if len(pd.unique(ids)) != len(ids):
        raise InputError("eye.parquet rows are not grouped by trial", key="trial")
    by_len: dict = {}
    for k, n in enumerate(sizes):
        by_len.setdefault(int(n), []).append(k)
    return [(ids[ks], starts[ks], n) for n, ks in by_len.items()]


def planar(eye: pd.DataFrame, variant: str = "nominal"):
    """Yield ``(trial ids, [x, y(, z)] each (T, N), rate_hz)`` for groups of equal-length
    trials: one planar array per axis, a view of the column when the group's rows are
    consecutive (the usual layout), else one gather per axis. Planar (centre-of-pressure)
    data without z gives two axes."""
    pre = VARIANTS[variant]
    cols = [eye[f"{pre}_{a}_m"].to_numpy(float) for a in "xyz"]
    present = [c for c in cols if np.isfinite(c).any()]
    if len(present) >= 2:
        cols = present
    t = eye["t_s"].to_numpy(float)
    for ids, starts, n in _groups(eye):
        if np.all(np.diff(starts) == n):  # consecutive rows: views
            a = int(starts[0])
            comps = [c[a : a + len(ids) * n].reshape(len(ids), n) for c in cols]
        else:
            idx = starts[:, None] + np.arange(n)
            comps = [c[idx] for c in cols]
        t0 = int(starts[0])
        dt = np.median(np.diff(t[t0 : t0 + n])) if n > 1 else np.nan
        yield [str(i) for i in ids], comps, float(1.0 / dt)


def _design(trials: pd.DataFrame, factors) -> pd.DataFrame:
    keep = [
        c
        for c in dict.fromkeys(["trial", "subject", "session", *factors, "repetition", "run"])
        if c in trials.columns
    ]
    d = trials[keep].copy()
    for c in keep:
        d[c] = d[c].astype(str)
    return d


def trial_measures(
    eye: pd.DataFrame, trials: pd.DataFrame, factors=(), variant: str = "nominal"
) -> pd.DataFrame:
    """One row per trial: design columns and every sway measure, lengths in mm.

    ``sway_path_mm`` and ``distance_from_center_point_mm`` are three-dimensional (Paper I);
    the Prieto measures are of the horizontal plane (ML = x, AP = y). ``n_missing`` and
    ``n_gaps`` count the missing samples and their runs (a gap breaks the path; distances
    ignore missing samples: :func:`pipeline.measures.sway.sway_measures`). The trials of
    each length are measured in one batched call on planar column views.
    """
    rows = []
    for ids, comps, rate in planar(eye, variant):
        m = sway_measures(comps, rate)
        d = pd.DataFrame({"trial": ids})
        for k, v in m.items():
            if k in ("n_missing", "n_gaps"):
                d[k] = v
            elif k == "ellipse_area_95":
                d["ellipse_area_95_mm2"] = v * 1e6
            elif k == "mean_velocity":
                d["mean_velocity_mm_s"] = v * 1e3
            elif k == "principal_sway_direction_deg":
                d[k] = v
            else:
                d[f"{k}_mm"] = v * 1e3
        d["rate_hz"] = rate
        d["n_samples"] = comps[0].shape[1]
        rows.append(d)
    out = pd.concat(rows, ignore_index=True)
    return _design(trials, factors).merge(out, on="trial", how="inner")


def binned_dcp(
    eye: pd.DataFrame,
    trials: pd.DataFrame,
    n_bins: int,
    bin_s: float,
    factors=(),
    variant: str = "nominal",
) -> pd.DataFrame:
    """Distance from Center Point (mm) per trial and bin (1-based): bins of ``bin_s`` seconds
    from the start of the trial window; trials shorter than ``n_bins * bin_s`` are an error."""
    rows = []
    for ids, P, rate in stacks(eye, variant):
        n_need = int(round(n_bins * bin_s * rate))
        if P.shape[1] < n_need:
            raise InputError(
                f"trials have {P.shape[1] / rate:.2f} s of data; {n_bins} bins of "
                f"{bin_s} s need {n_bins * bin_s} s",
                key="analysis.bins",
            )
        b = binned_distance_from_center_point(P[:, :n_need], n_bins) * 1e3
        for i, tr in enumerate(ids):
            for j in range(n_bins):
                rows.append((tr, j + 1, b[i, j]))
    d = pd.DataFrame(rows, columns=["trial", "bin", "distance_from_center_point_mm"])
    return _design(trials, factors).merge(d, on="trial", how="inner")


def bin_distances(
    eye: pd.DataFrame,
    trials: pd.DataFrame,
    trial_ids,
    bin_number: int,
    n_bins: int,
    bin_s: float,
    variant: str = "nominal",
):
    """Per-sample distances (mm) from each trial's centre point within one bin, with the
    subject of each value (for the Weibull fit of Paper I, Fig. 6.2): the values of
    :func:`bin_distance_parts` joined."""
    parts = bin_distance_parts(eye, trials, trial_ids, bin_number, n_bins, bin_s, variant)
    return (
        np.concatenate([v for v, _ in parts.values()]),
        np.concatenate([g for _, g in parts.values()]),
    )


def bin_distance_parts(
    eye: pd.DataFrame,
    trials: pd.DataFrame,
    trial_ids,
    bin_number: int,
    n_bins: int,
    bin_s: float,
    variant: str = "nominal",
) -> dict:
    """``{trial: (distances (mm), subjects)}`` for the trials of ``trial_ids`` that the table
    holds, in table order: the per-sample distances from the trial's centre point within bin
    ``bin_number`` (1-based) of ``n_bins`` bins of ``bin_s`` seconds (rate from the median
    sample interval). The rows must be grouped by trial; each trial's rows are a slice of the
    position columns read once (no per-trial table scan)."""
    pre = VARIANTS[variant]
    cols = [f"{pre}_{a}_m" for a in "xyz"]
    cols = [c for c in cols if eye[c].notna().any()] or cols  # planar (x, y): no z
    subj = dict(zip(trials["trial"], trials["subject"].astype(str)))
    want = set(trial_ids)
    tr = eye["trial"].to_numpy()
    if len(tr) == 0:
        return {}
    starts = np.r_[0, np.flatnonzero(tr[1:] != tr[:-1]) + 1]
    ends = np.r_[starts[1:], len(tr)]
    if len(pd.unique(tr[starts])) != len(starts):
        raise InputError("eye.parquet rows are not grouped by trial", key="trial")
    pos = eye[cols].to_numpy(float)
    t_all = eye["t_s"].to_numpy()
    out = {}
    for a, b in zip(starts, ends):
        trial = tr[a]
        if trial not in want:
            continue
        rate = 1.0 / np.median(np.diff(t_all[a:b]))
        n_need = int(round(n_bins * bin_s * rate))
        edges = (np.arange(n_bins + 1) * n_need) // n_bins
        p = pos[a:b][edges[bin_number - 1] : edges[bin_number]]
        d = np.linalg.norm(p - p.mean(axis=0), axis=1) * 1e3
        out[trial] = (d, np.full(len(d), subj.get(trial, trial), dtype=object))
    return out
