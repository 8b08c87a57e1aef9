"""Shared input of the head-aiming analyses (Papers III-IV): samples, trials, per-trial measures.

The aiming analyses read ``data/<study>/preprocessed/eye.parquet`` (eye position ``eye_x_m,
eye_y_m, eye_z_m`` and the head forward vector, or the orientation quaternion) when
preprocessing has run, and otherwise the head sensor of ``data/<study>/ingested/samples.parquet``
(eye = sensor position, plus the study's ``[eye_offset].vector_m`` counter-rotated by the
orientation when given). Design factors come from ``ingested/trials.parquet``.

The parameters the four analyses share are :data:`PARAMETERS` (``boresight describe
<analysis>`` lists them with each analysis's own).
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np
import pandas as pd

from pipeline.contract import ID_FIELDS, Param
from pipeline.errors import InputError
from pipeline.measures import aiming as am

log = logging.getLogger("boresight.analyses.aiming")

_FWD_NAMES = [
    ("forward_x", "forward_y", "forward_z"),
    ("fwd_x", "fwd_y", "fwd_z"),
    ("forward_x_m", "forward_y_m", "forward_z_m"),
]
EYE = ["eye_x_m", "eye_y_m", "eye_z_m"]
DIR = ["dir_x", "dir_y", "dir_z"]


#: parameters shared by the aiming analyses (each adds its own)
PARAMETERS = (
    Param(
        "forward",
        str | list[float],
        "y",
        "sensor-frame forward axis: x, y or z with an optional sign, or a 3-vector",
        default_from="preprocess.forward",
    ),
    Param("viewing", str, "viewing", "the viewing-condition factor", factor=True),
    Param(
        "boresight",
        str,
        "Boresight",
        "its aiming level: direction analyses use these trials",
        level_of="viewing",
    ),
    Param("azimuth", str, "azimuth_deg", "the marker-azimuth factor (deg)", factor=True),
    Param("elevation", str, "elevation_deg", "the marker-elevation factor (deg)", factor=True),
    Param("repetition", str, "repetition", "the repetition field"),
    Param("subject", str, "subject", "the column that identifies subjects"),
    Param(
        "target_distance_m",
        float | None,
        None,
        "distance of the background markers from the mean eye, m (sway compensation)",
        min=0.0,
        default_from=(
            "simulate.target_distance_m",
            "simulate.marker_distance_m",
            "simulate.aiming.target_distance_m",
            "simulate.aiming.marker_distance_m",
        ),
    ),
    Param(
        "factors",
        list[str],
        lambda study: list(ID_FIELDS) + list(study.factors) + list(getattr(study, "between", {})),
        "design columns copied into each trial's row",
        default_doc="subject, session, repetition, run and every design factor",
    ),
    Param("figures", bool, True, "write the figures"),
    Param("seed", int, 0, "base seed of every bootstrap", default_from="simulate.seed"),
)


def load(inputs, opts: dict):
    """Samples (trial, t_s, eye_*_m, dir_*) in RAS, trials table, and input records, read
    through the analysis's :class:`pipeline.contract.Inputs`; only the columns these need
    are read from the Parquet files (column projection)."""
    study = inputs.study
    src = (
        "preprocessed/eye.parquet"
        if inputs.exists("preprocessed/eye.parquet")
        else "ingested/samples.parquet"
    )
    key = _load_key(inputs, src, opts)
    hit = _LOADED.get("entry")
    if hit is not None and hit[0] == key:
        # the same files and options as the analysis before: the same table (a shallow copy:
        # a column an analysis adds or changes stays its own), and a copy of the trials
        return hit[1].copy(deep=False), hit[2].copy(), inputs.provenance()
    trials = inputs.table("ingested/trials.parquet")
    if src == "preprocessed/eye.parquet":
        eye_p = inputs.file("preprocessed/eye.parquet")
        names = inputs.columns("preprocessed/eye.parquet")
        fwd = next((c for c in _FWD_NAMES if all(x in names for x in c)), ())
        want = ["trial", "t_s", "sensor", *EYE, *fwd, "qw", "qx", "qy", "qz"]
        if fwd:
            want = want[:-4]  # forward vectors stored: no quaternions needed
        df = inputs.table("preprocessed/eye.parquet", columns=[c for c in names if c in want])
        if "sensor" in df.columns and df["sensor"].nunique() > 1:
            df = df[df["sensor"] == "head"]
        missing = [c for c in ["trial", "t_s"] + EYE if c not in df.columns]
        if missing:
            raise InputError(f"eye.parquet lacks columns {', '.join(missing)}", path=eye_p)
        fwd = next((c for c in _FWD_NAMES if all(x in df.columns for x in c)), None)
        if fwd is not None:
            d = [df[c].to_numpy(float) for c in fwd]  # columns: one copy below
        elif all(c in df.columns for c in ("qw", "qx", "qy", "qz")):
            d = am.forward_vectors(df[["qw", "qx", "qy", "qz"]].to_numpy(float), opts["forward"])
        else:
            raise InputError("eye.parquet has neither forward_x/y/z nor qw..qz", path=eye_p)
        eye = [df[c].to_numpy(float) for c in EYE]
    else:
        names = inputs.columns("ingested/samples.parquet")
        want = ["trial", "t_s", "sensor", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]
        df = inputs.table("ingested/samples.parquet", columns=[c for c in names if c in want])
        if "sensor" in df.columns and (df["sensor"] == "head").any():
            df = df[df["sensor"] == "head"]
        q = df[["qw", "qx", "qy", "qz"]].to_numpy(float)
        d = am.forward_vectors(q, opts["forward"])
        eye = df[["x_m", "y_m", "z_m"]].to_numpy(float)
        off = study.config.get("eye_offset", {}).get("vector_m")
        if off is not None:
            from pipeline.geometry import axes_matrix, quat_rotate

            off = np.asarray(off, float)
            if study.tracker.get("axes"):  # given in the tracker's letters
                off = axes_matrix(study.tracker["axes"]) @ off
            eye = eye + quat_rotate(q, np.broadcast_to(off, eye.shape))
        win = study.design.get("trial_window_s")
        if win:
            keep = (df["t_s"].to_numpy(float) >= win[0]) & (df["t_s"].to_numpy(float) < win[1])
            df, d, eye = df[keep], d[keep], eye[keep]
    out = pd.DataFrame(
        {
            "trial": _trial_ids(df["trial"]),
            "t_s": df["t_s"].to_numpy(float),
            **dict(zip(EYE, _columns(eye))),
            **dict(zip(DIR, _columns(d))),
        }
    )
    # no attrs: the frame constructor leaves the provenance (tens of kB) behind, which pandas
    # deep-copied into each column taken from the frame read
    bare = pd.DataFrame(trials)
    trials = pd.DataFrame({c: bare[c].to_numpy() for c in bare.columns})
    _LOADED["entry"] = (key, out, trials)
    return out.copy(deep=False), trials.copy(), inputs.provenance()


def _columns(a) -> list:
    """The three columns of an ``(N, 3)`` array (views), or the columns given."""
    return [a[:, j] for j in range(3)] if isinstance(a, np.ndarray) else list(a)


#: the last table :func:`load` built, with its key (one study at a time)
_LOADED: dict = {}


def _load_key(inputs, src: str, opts: dict) -> tuple:
    """What :func:`load`'s result depends on: the two files read (path and sha256, recorded as
    read here), the forward axis, and for the ingested samples the study's eye offset, tracker
    axes and trial window."""
    import json

    study = inputs.study
    files = []
    for rel in ("ingested/trials.parquet", src):
        p = inputs.file(rel)
        files.append((str(p), inputs.opened.get(rel)))
    extra = None
    if src != "preprocessed/eye.parquet":
        extra = json.dumps(
            [
                study.config.get("eye_offset", {}).get("vector_m"),
                study.tracker.get("axes"),
                study.design.get("trial_window_s"),
            ],
            default=str,
        )
    return (tuple(files), json.dumps(opts.get("forward"), default=str), extra)


def _trial_ids(col: pd.Series):
    """Trial ids as strings: a categorical column keeps its codes with its categories as
    strings (one conversion per trial, and :func:`grouped` sorts the categories instead of
    every row); anything else is converted row by row."""
    if isinstance(col.dtype, pd.CategoricalDtype) and not col.isna().any():
        cats = [str(c) for c in col.cat.categories]
        if len(set(cats)) == len(cats):
            return pd.Categorical.from_codes(col.cat.codes.to_numpy(), categories=cats)
    return col.astype(str).to_numpy()


class Grouped(NamedTuple):
    """The samples sorted by trial, then time, as whole columns split by offsets."""

    names: np.ndarray  # trial ids (str objects), sorted
    offsets: np.ndarray  # (len(names) + 1,) row boundaries
    t: np.ndarray  # (N,)
    eye: np.ndarray  # (N, 3)
    dir: np.ndarray  # (N, 3)


_GROUPED: dict = {}


def grouped(samples: pd.DataFrame) -> Grouped:
    """The samples as :class:`Grouped` (one stable sort, skipped when already in order),
    computed once per table and kept while the table lives."""
    key = _buffers(samples)
    hit = _GROUPED.get("entry")
    if key is not None and hit is not None and hit[0] == key:
        return hit[2]
    tr = samples["trial"]
    if isinstance(tr.dtype, pd.CategoricalDtype) and not tr.isna().any():
        # sorted categories, codes remapped
        cats = np.asarray([str(c) for c in tr.cat.categories], dtype=object)
        rank = np.argsort(np.argsort(cats, kind="stable"), kind="stable")
        codes = rank[tr.cat.codes.to_numpy()]
        names = np.sort(cats)
        used = np.bincount(codes, minlength=len(names)) > 0
        if not used.all():
            codes = (np.cumsum(used) - 1)[codes]
            names = names[used]
    else:
        codes, names = pd.factorize(tr.astype(str), sort=True)
    t = samples["t_s"].to_numpy(float)
    codes = codes.astype(np.int64)
    order = None
    same = codes[1:] == codes[:-1]
    if not (np.all(codes[1:] >= codes[:-1]) and np.all(t[1:][same] >= t[:-1][same])):
        order = np.lexsort((t, codes))
        codes, t = codes[order], t[order]

    def cols(c):
        v = samples[c].to_numpy(float)
        return v if order is None else v[order]

    e = np.column_stack([cols(c) for c in EYE])
    d = np.column_stack([cols(c) for c in DIR])
    offsets = np.searchsorted(codes, np.arange(len(names) + 1))
    g = Grouped(np.asarray(names, dtype=object), offsets, t, e, d)
    _GROUPED.clear()  # one table at a time
    _MEASURES.clear()
    if key is not None:
        # the table is kept with its key: its buffers cannot be freed and reused meanwhile
        _GROUPED["entry"] = (key, samples, g)
    return g


def _buffers(samples: pd.DataFrame) -> tuple | None:
    """The memory of the columns :func:`grouped` reads (address, shape, strides of each; the
    trial codes and categories): equal only for the same table or a shallow copy of it (pandas
    copies on write, so a changed column is new memory). ``None`` (never equal) when the trial
    ids are not categorical."""
    tr = samples["trial"]
    if not isinstance(tr.dtype, pd.CategoricalDtype):
        return None
    out: list = [len(samples), tuple(str(c) for c in tr.cat.categories)]
    for a in [tr.array.codes] + [samples[c].to_numpy() for c in ["t_s", *EYE, *DIR]]:
        out.append((a.__array_interface__["data"][0], a.dtype.str, a.shape, a.strides))
    return tuple(out)


def by_trial(samples: pd.DataFrame) -> dict:
    """``{trial: (t_s, eye_m, dir)}`` numpy arrays per trial, sorted by time (views of
    :func:`grouped`)."""
    g = grouped(samples)
    o = g.offsets
    return {str(n): (g.t[a:b], g.eye[a:b], g.dir[a:b]) for n, a, b in zip(g.names, o[:-1], o[1:])}


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return np.nan


def _kept(g: Grouped, keep_trial: np.ndarray, need_pos: bool | None):
    """Rows of :func:`grouped` samples a per-trial measure uses, as whole columns.

    A row is kept when its direction is finite and (``need_pos``: always; ``None``: in trials
    that have any position) its eye position is finite; trials with fewer than 3 kept rows, and
    trials outside ``keep_trial``, are left out. Returns ``(rows, trials, offsets, has_pos,
    n_rows, n_kept)``: the kept row mask, the indices of the trials measured (in sorted
    order), the row boundaries of their kept rows, and per trial of the table whether it has
    positions, its row count and its kept row count.
    """
    n_tr = len(g.names)
    sizes = np.diff(g.offsets)
    seg = np.repeat(np.arange(n_tr), sizes)
    fin_e = np.isfinite(g.eye)
    any_e = fin_e[:, 0] | fin_e[:, 1] | fin_e[:, 2]
    has_pos = np.bincount(seg, weights=any_e, minlength=n_tr) > 0
    ok = am.finite_rows(g.dir)
    if need_pos is None:
        ok &= am.finite_rows(g.eye) | ~has_pos[seg]
    elif need_pos:
        ok &= am.finite_rows(g.eye)
    ok &= keep_trial[seg]
    n_ok = np.bincount(seg[ok], minlength=n_tr)
    good = keep_trial & (n_ok >= 3)
    rows = ok & good[seg]
    idx = np.flatnonzero(good)
    offsets = np.r_[0, np.cumsum(n_ok[idx])].astype(np.int64)
    return rows, idx, offsets, has_pos, sizes, n_ok


def _sectors_visited(az_deg: np.ndarray, seg: np.ndarray, n_seg: int, bins: int = 12):
    """Per segment, how many of ``bins`` equal azimuth sectors over [-180, 180] hold a sample
    (the bin rule of ``np.histogram(az, bins, range=(-180, 180))``, done for all rows)."""
    first, last = -180.0, 180.0
    edges = np.linspace(first, last, bins + 1)
    inside = (az_deg >= first) & (az_deg <= last)
    a, sg = az_deg[inside], seg[inside]
    k = ((a - first) * (bins / (last - first))).astype(np.intp)
    k[k == bins] -= 1
    k[a < edges[k]] -= 1
    k[(a >= edges[k + 1]) & (k != bins - 1)] += 1
    used = np.zeros((n_seg, bins), bool)
    used[sg, k] = True
    return used.sum(axis=1)


def trial_measures(
    samples: pd.DataFrame, trials: pd.DataFrame, opts: dict, compensate: bool = True
) -> pd.DataFrame:
    """One row per trial: design factors and the aiming measures.

    Columns: ``trial, subject, <factors>, azimuth_deg, elevation_deg`` (numeric nominal marker
    direction), ``n``, ``n_dropped`` (non-finite samples left out), ``adcd_deg`` (Angular
    Distance from Center Direction), ``kappa`` (vMF concentration), ``sd_yaw_deg``,
    ``sd_pitch_deg``, ``mean_azimuth_deg``, ``mean_elevation_deg`` (world Fick angles of the
    mean direction), ``sample_elevation_mean_deg`` (mean elevation of the samples: for a
    viewer looking around, whose mean direction is short, the height of the gaze),
    ``azimuth_sectors_visited`` (of twelve 30-degree sectors), ``sway_path_m`` (3-D Sway Path
    of the eye over the kept samples, thesis 6.1.1; NaN without positions), and with
    ``compensate``, positions and a target distance ``adcd_compensated_deg``.

    All trials are measured at once over the whole columns, split by offsets
    (:func:`pipeline.measures.aiming.segment_measures`); each value equals the per-trial
    function on the trial's kept samples (tests/test_grouped_measures.py). The table is kept
    for the next call on the same samples (the same column memory, :func:`grouped`), trials
    and options, so the analyses of one run measure the trials once; the compensated ADCD is
    computed (and kept) the first time it is asked for.
    """
    g = grouped(samples)
    dist = opts.get("target_distance_m")
    dist = float(dist) if compensate and dist else None
    base = _base_measures(g, trials, opts, dist)
    table = base["table"].copy()
    pos = base["pos"]
    if dist is not None and pos.any():
        comp = base["compensated"].get(dist)
        if comp is None:  # the trials measured before without it
            rows_k, off = base["rows"], base["offsets"]
            seg = np.repeat(np.arange(len(off) - 1), np.diff(off))
            e = _eye_rows(g, rows_k, pos, seg)
            m = am.segment_measures(
                e,
                am.take_columns(g.dir, rows_k),
                off,
                distance_m=dist,
                measures="adcd",
                burn=True,
            )
            _keep_compensated(base, dist, m)
            comp = base["compensated"][dist]
        table["adcd_compensated_deg"] = comp
    return table


def _keep_compensated(entry: dict, dist: float, m: dict) -> None:
    """The compensated ADCD of the measured trials (NaN without positions) and the burn
    patterns seen from the mean eyes (for the figure, :func:`figure_points`), kept with the
    per-trial table for this distance."""
    entry["compensated"][dist] = np.where(entry["pos"], m["adcd_compensated_deg"], np.nan).astype(
        float
    )
    entry["burn"][dist] = {
        k: m[k]
        for k in (
            "directions_compensated",
            "mean_compensated",
            "segment_compensated",
            "rows_compensated",
        )
    }


def _eye_rows(g: Grouped, rows: np.ndarray, pos: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """The eye positions of the kept rows, 0 in the trials without positions (orientation
    only), whose position measures are NaN."""
    e = am.take_columns(g.eye, rows)
    if pos.all():
        return e
    return np.where(pos[seg][:, None], e, 0.0)


#: the trial table of the last samples measured (one entry; cleared with :func:`grouped`'s)
_MEASURES: dict = {}


def _base_measures(g: Grouped, trials: pd.DataFrame, opts: dict, dist: float | None) -> dict:
    """The per-trial table of :func:`trial_measures` without the compensated ADCD, with the
    rows measured, kept for the same :class:`Grouped`, trials and options; when measured here
    with a marker distance ``dist``, the compensated ADCD in the same pass (the directions
    normalised and their means summed once)."""
    key = tuple(repr(opts.get(k)) for k in ("subject", "factors", "azimuth", "elevation"))
    hit = _MEASURES.get("entry")
    if (
        hit is not None
        and hit["grouped"] is g
        and hit["key"] == key
        and hit["trials"].columns.equals(trials.columns)
        and hit["trials"].equals(trials)
    ):
        for w in hit["warnings"]:
            log.warning(w)
        return hit
    rows_k, idx, off, has_pos, sizes, n_ok = _kept(g, np.ones(len(g.names), bool), None)
    warnings = [
        f"trial {g.names[i]}: fewer than 3 finite samples, left out"
        for i in np.flatnonzero(n_ok < 3)
    ]
    for w in warnings:
        log.warning(w)
    if not len(idx):
        raise InputError(
            "no trial has 3 or more samples with a finite head orientation", key="trial"
        )
    seg = np.repeat(np.arange(len(idx)), np.diff(off))
    pos = has_pos[idx]
    d = am.take_columns(g.dir, rows_k)
    # orientation-only trials: no positions (their position measures are NaN below)
    e = _eye_rows(g, rows_k, pos, seg)
    both = dist is not None and bool(pos.any())
    m = am.segment_measures(
        e,
        d,
        off,
        t_s=g.t[rows_k],
        distance_m=dist if both else None,
        measures="all",
        burn=both,
    )
    saz, sel = am.direction_angles(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        sel_mean = np.bincount(seg, weights=sel, minlength=len(idx)) / m["n"]
    sectors = _sectors_visited(saz, seg, len(idx))
    path = np.where(pos, m["sway_path_m"], np.nan)
    tri = {str(r["trial"]): r for r in trials.to_dict("records")}
    rows = []
    for k, i in enumerate(idx):
        trial = str(g.names[i])
        meta = tri.get(trial, {})
        rows.append(
            {
                "trial": trial,
                "subject": str(meta.get(opts["subject"], "")),
                **{c: meta[c] for c in opts["factors"] if c in meta and c != "subject"},
                "azimuth_nominal_deg": _num(meta.get(opts["azimuth"])),
                "elevation_nominal_deg": _num(meta.get(opts["elevation"])),
                "n": int(m["n"][k]),
                "n_dropped": int(sizes[i] - n_ok[i]),
                "adcd_deg": float(m["adcd_deg"][k]),
                "kappa": float(m["kappa"][k]),
                "sd_yaw_deg": float(m["sd_yaw_deg"][k]),
                "sd_pitch_deg": float(m["sd_pitch_deg"][k]),
                "mean_azimuth_deg": float(m["mean_azimuth_deg"][k]),
                "mean_elevation_deg": float(m["mean_elevation_deg"][k]),
                "sample_elevation_mean_deg": float(sel_mean[k]),
                "azimuth_sectors_visited": int(sectors[k]),
                "sway_path_m": float(path[k]),
                "duration_s": float(m["duration_s"][k]),
            }
        )
    entry = {
        "grouped": g,
        "key": key,
        "trials": trials.copy(),
        "warnings": warnings,
        "table": pd.DataFrame(rows),
        "rows": rows_k,
        "index": idx,
        "offsets": off,
        "pos": pos,
        "compensated": {},
        "burn": {},
    }
    if both:
        _keep_compensated(entry, float(dist), m)
    _MEASURES["entry"] = entry
    return entry


def aiming_trials(table: pd.DataFrame, opts: dict) -> pd.DataFrame:
    """The trials of the aiming (boresight) condition: all trials if there is no viewing
    factor or it has no boresight level."""
    v = opts["viewing"]
    if v in table.columns and (table[v].astype(str) == str(opts["boresight"])).any():
        return table[table[v].astype(str) == str(opts["boresight"])].copy()
    return table.copy()


def figure(opts: dict, fn, *args, **kw) -> list:
    """``fn(*args, **kw)`` (a figure writer returning its paths) unless ``figures = false``."""
    return list(fn(*args, **kw)) if opts.get("figures", True) else []


def has_positions(samples: pd.DataFrame) -> bool:
    """Whether any sample has an eye (or sensor) position; orientation-only logs have none."""
    return bool(np.isfinite(samples[EYE].to_numpy(float)).any())


#: the one line an analysis reports when the data have orientations only
NEEDS_POSITIONS = (
    "{what} needs head positions (sway compensation intersects each line of "
    "sight from the eye's position); these samples have orientations only"
)


def need_target_distance(opts: dict, study) -> float:
    d = opts.get("target_distance_m")
    if d is None or not np.isfinite(float(d)) or float(d) <= 0:
        raise InputError(
            "sway compensation needs the markers' distance: set "
            "target_distance_m in this [[analysis]] table",
            path=study.toml_path,
            key="analysis.target_distance_m",
        )
    return float(d)


def tangent_samples(
    samples: pd.DataFrame,
    trials_kept,
    max_per_trial: int = 150,
    compensated: bool = False,
    distance_m: float | None = None,
) -> pd.DataFrame:
    """Yaw and pitch (degrees) of each sample around its trial's mean direction.

    With ``compensated`` the components are those of the burn pattern seen from the mean eye
    (:func:`pipeline.measures.aiming.sway_compensation`). At most ``max_per_trial`` evenly
    spaced samples per trial are kept (``0`` keeps all). The statistics of circularity use
    these values: without compensation all trials are computed at once, to the bit as the
    per-trial :func:`pipeline.measures.aiming.tangent_angles` (:func:`_tangent_rows`); with
    it each trial goes through :func:`pipeline.measures.aiming.sway_compensation`.
    """
    if not compensated:
        return _tangent_rows(samples, trials_kept, max_per_trial)
    keep = set(str(t) for t in trials_kept)
    names, ts, yaws, pitches = [], [], [], []
    for trial, (t, e, d) in by_trial(samples).items():
        if trial not in keep:
            continue
        ok = np.isfinite(d).all(1) & (np.isfinite(e).all(1) if compensated else True)
        d, e, t = d[ok], e[ok], t[ok]
        if len(d) < 3:
            continue
        if compensated:
            c = am.sway_compensation(e, d, distance_m=distance_m, components=True)
            fin = np.isfinite(c["points_m"]).all(1)
            yaw, pitch, t = c["yaw_deg"], c["pitch_deg"], t[fin]
        else:
            yaw, pitch = am.tangent_angles(d)
        idx = _subsample(len(yaw), max_per_trial)
        names.append(np.full(len(idx), trial, dtype=object))
        ts.append(t[idx])
        yaws.append(yaw[idx])
        pitches.append(pitch[idx])
    if not names:
        return pd.DataFrame(columns=["trial", "t_s", "yaw_deg", "pitch_deg"])
    return pd.DataFrame(
        {
            "trial": np.concatenate(names),
            "t_s": np.concatenate(ts),
            "yaw_deg": np.concatenate(yaws),
            "pitch_deg": np.concatenate(pitches),
        }
    )


def _tangent_rows(samples: pd.DataFrame, trials_kept, max_per_trial: int) -> pd.DataFrame:
    """:func:`tangent_samples` without compensation, all trials at once over the whole columns:
    each step does what :func:`pipeline.measures.aiming.tangent_angles` does on one trial's
    finite rows, element by element on each coordinate's column (the normalisations, the mean
    as a sum in row order, the tangent frame of each mean, the contraction of each row with
    its trial's frame in the order ``einsum`` sums it, the angles), so the values are those of
    the per-trial loop to the bit (tests/test_grouped_measures.py compares them with ``==``)."""
    g = grouped(samples)
    keep = set(str(t) for t in trials_kept)
    want = np.array([str(n) in keep for n in g.names], bool)
    rows_k, idx, off, _, _, _ = _kept(g, want, False)
    cols = ["trial", "t_s", "yaw_deg", "pitch_deg"]
    if not len(idx):
        return pd.DataFrame(columns=cols)
    n_seg = len(idx)
    seg = np.repeat(np.arange(n_seg), np.diff(off))
    with np.errstate(invalid="ignore", divide="ignore"):
        # tangent_angles: as_directions(x), a column at a time
        d1 = am.unit_columns(*am.columns(am.take_columns(g.dir, rows_k)))
        # mean_direction(d): each row normalised once more, summed in row order
        s = np.stack(
            [np.bincount(seg, weights=c, minlength=n_seg) for c in am.unit_columns(*d1)], 1
        )
        m = s / np.linalg.norm(s, axis=1, keepdims=True)
    f = am.tangent_frame(m)  # (S, 3, 3); as_directions(m) inside, as for one trial
    t = g.t[rows_k]
    if max_per_trial:  # the rows kept (each row's angles depend on it and its trial's frame)
        sel = np.concatenate(
            [off[k] + _subsample(int(off[k + 1] - off[k]), max_per_trial) for k in range(n_seg)]
        )
        seg, t, d1 = seg[sel], t[sel], tuple(c[sel] for c in d1)
    yaw, pitch = np.empty(len(seg)), np.empty(len(seg))
    for a in range(0, len(seg), am.BLOCK_ROWS):
        sl = slice(a, min(a + am.BLOCK_ROWS, len(seg)))
        yaw[sl], pitch[sl] = am.tangent_columns(tuple(c[sl] for c in d1), f, seg[sl])
    return pd.DataFrame(
        {
            # the trial of each row taken from the strings of the trials (one string array;
            # the column pandas makes of a row-long object array, several times faster)
            "trial": pd.array(g.names[idx].astype(str), dtype="str").take(seg),
            "t_s": t,
            "yaw_deg": yaw,
            "pitch_deg": pitch,
        }
    )


def _subsample(n: int, most: int) -> np.ndarray:
    """Indices of at most ``most`` evenly spaced of ``n`` rows (all of them for ``most = 0``)."""
    if not most or n <= most:
        return np.arange(n)
    return np.linspace(0, n - 1, most).round().astype(int)


def figure_points(
    samples: pd.DataFrame,
    trials_kept,
    max_per_trial: int = 150,
    compensated: bool = False,
    distance_m: float | None = None,
) -> pd.DataFrame:
    """:func:`tangent_samples` for a figure: the same samples (at most ``max_per_trial`` per
    trial), computed for all trials at once over the whole columns (:func:`grouped`), the yaw
    and pitch only of the samples kept. Without compensation they are those of
    :func:`tangent_samples` (:func:`_tangent_rows`); the compensated ones agree with it to
    rounding (1e-12 relative, tests/test_grouped_measures.py), not bit for bit: matrix
    products over a trial's rows and over all rows round differently."""
    if not compensated:
        return _tangent_rows(samples, trials_kept, max_per_trial)
    g = grouped(samples)
    keep = set(str(t) for t in trials_kept)
    want = np.array([str(n) in keep for n in g.names], bool)
    kept = _burn_points(g, want, float(distance_m), max_per_trial)
    if kept is not None:
        return kept
    rows_k, idx, off, _, _, _ = _kept(g, want, True)
    cols = ["trial", "t_s", "yaw_deg", "pitch_deg"]
    if not len(idx):
        return pd.DataFrame(columns=cols)
    n_seg = len(idx)
    seg = np.repeat(np.arange(n_seg), np.diff(off))
    t = g.t[rows_k]
    r = am.take_rows(g.dir, rows_k)  # the rows as tangent_angles gets them
    if compensated:
        # the burn pattern of each trial (:func:`pipeline.measures.aiming.burn_pattern`),
        # seen from its mean eye position
        e = am.take_rows(g.eye, rows_k)
        d = am.as_directions(r)
        e0 = _seg_sum3(e, seg, n_seg) / np.diff(off)[:, None]
        target = e0 + float(distance_m) * _seg_mean_direction(r, seg, n_seg)
        w = target - e0
        nrm = (w / np.linalg.norm(w, axis=1, keepdims=True))[seg]
        dn = np.einsum("ij,ij->i", d, nrm)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.einsum("ij,ij->i", target[seg] - e, nrm) / dn
        u = e + s[:, None] * d - e0[seg]
        fin = (dn > 0) & (s > 0) & np.isfinite(u).all(axis=1)
        r, t, seg = u[fin], t[fin], seg[fin]
        off = np.r_[0, np.cumsum(np.bincount(seg, minlength=n_seg))].astype(np.int64)
    m = _seg_mean_direction(r, seg, n_seg)
    sel = np.concatenate(
        [off[k] + _subsample(int(off[k + 1] - off[k]), max_per_trial) for k in range(n_seg)]
    )
    yaw, pitch = am.tangent_angles(r[sel][:, None, :], center=m[seg[sel]])
    return pd.DataFrame(
        {
            "trial": g.names[idx][seg[sel]].astype(str),
            "t_s": t[sel],
            "yaw_deg": yaw[:, 0],
            "pitch_deg": pitch[:, 0],
        }
    )


def _burn_points(g: Grouped, want: np.ndarray, dist: float, most: int) -> pd.DataFrame | None:
    """The compensated :func:`figure_points` from the burn patterns :func:`trial_measures`
    computed for these samples and distance (``None`` when it has not): the unit vectors from
    each trial's mean eye, at most ``most`` evenly spaced per trial, in the tangent frame of
    their mean direction. Rows and order are those of the computation below in
    :func:`figure_points` (trials with positions, rows whose line of sight meets the plane)."""
    hit = _MEASURES.get("entry")
    if hit is None or hit["grouped"] is not g or dist not in hit["burn"]:
        return None
    b = hit["burn"][dist]
    measured = hit["index"]  # measured trial k is grouped trial measured[k]
    use = want[measured] & hit["pos"]  # those asked for, with positions
    seg = b["segment_compensated"]
    counts = np.bincount(seg, minlength=len(measured))
    starts = np.r_[0, np.cumsum(counts)]
    parts = [
        starts[k] + _subsample(int(counts[k]), most) for k in np.flatnonzero(use & (counts >= 1))
    ]
    cols = ["trial", "t_s", "yaw_deg", "pitch_deg"]
    if not parts:
        return pd.DataFrame(columns=cols)
    sel = np.concatenate(parts)
    u = np.column_stack([c[sel] for c in b["directions_compensated"]])  # kept as columns
    sg = seg[sel]
    yaw, pitch = am.tangent_angles(u[:, None, :], center=b["mean_compensated"][sg])
    t = g.t[hit["rows"]][b["rows_compensated"][sel]]
    return pd.DataFrame(
        {
            "trial": g.names[measured][sg].astype(str),
            "t_s": t,
            "yaw_deg": yaw[:, 0],
            "pitch_deg": pitch[:, 0],
        }
    )


def _seg_sum3(x: np.ndarray, seg: np.ndarray, n_seg: int) -> np.ndarray:
    """Sums of the rows ``x (N, 3)`` per segment id, in row order."""
    return np.stack([np.bincount(seg, weights=x[:, k], minlength=n_seg) for k in range(3)], 1)


def _seg_mean_direction(x: np.ndarray, seg: np.ndarray, n_seg: int) -> np.ndarray:
    """:func:`pipeline.measures.aiming.mean_direction` of the rows of each segment (each
    row normalised once)."""
    s = _seg_sum3(am.as_directions(x), seg, n_seg)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / np.linalg.norm(s, axis=1, keepdims=True)


def direction_grid_figure(
    study: str,
    name: str,
    points: pd.DataFrame,
    table: pd.DataFrame,
    value: str,
    caption: str,
    scale_deg: float | None = None,
):
    """Panels per marker (rows elevation, columns azimuth): yaw-pitch scatter with the mean
    ``value`` (degrees) written in each panel (thesis figs. 6.5, 6.6), all at one scale
    (:class:`pipeline.report.style.PanelGrid`)."""
    from pipeline.report.style import PALETTE, PanelGrid, axis_label, save_figure

    az = sorted(table["azimuth_nominal_deg"].dropna().unique())
    el = sorted(table["elevation_nominal_deg"].dropna().unique(), reverse=True)
    if not az or not el:
        az, el = [np.nan], [np.nan]
    pts = points.merge(table[["trial", "azimuth_nominal_deg", "elevation_nominal_deg"]], on="trial")
    lim = scale_deg
    if lim is None:
        lim = (
            float(np.nanquantile(np.abs(pts[["yaw_deg", "pitch_deg"]].to_numpy(float)), 0.995))
            if len(pts)
            else 1.0
        )
    lim = max(lim, 1e-6) * 1.05
    grid = PanelGrid(len(el), len(az), lim, width="double", height_in=1.3 * len(el) + 0.4)
    p_az, p_el = pts["azimuth_nominal_deg"].to_numpy(), pts["elevation_nominal_deg"].to_numpy()
    t_az, t_el = table["azimuth_nominal_deg"].to_numpy(), table["elevation_nominal_deg"].to_numpy()
    yaw, pitch = pts["yaw_deg"].to_numpy(float), pts["pitch_deg"].to_numpy(float)
    values = table[value].to_numpy(float)
    for i, e in enumerate(el):
        for j, a in enumerate(az):
            sel = (p_az == a) & (p_el == e) if np.isfinite(a) else np.ones(len(pts), bool)
            grid.scatter(i, j, yaw[sel], pitch[sel])
            tsel = (t_az == a) & (t_el == e) if np.isfinite(a) else np.ones(len(table), bool)
            v = float(np.nanmean(values[tsel])) if np.isfinite(values[tsel]).any() else np.nan
            grid.title(i, j, f"({a:g}°, {e:g}°): {v:.3f}°" if np.isfinite(a) else f"{v:.3f}°")
    grid.finish(
        axis_label("Yaw", "deg"),
        axis_label("Pitch", "deg"),
        s=0.5,
        alpha=0.3,
        lw=0,
        color=PALETTE[0],
    )
    return save_figure(grid.fig, study, name, caption=caption)


def box_figure(
    study: str,
    name: str,
    table: pd.DataFrame,
    by: str,
    value: str,
    ylabel: str,
    unit: str,
    caption: str,
    scale: float = 1.0,
):
    """Box plot of one value per trial across the levels of ``by`` (thesis figs. 6.3, 6.4)."""
    from pipeline.report.style import axis_label, new_figure, save_figure

    levels = [lv for lv in pd.unique(table[by].astype(str))]
    fig, ax = new_figure()
    data = [table.loc[table[by].astype(str) == lv, value].to_numpy(float) * scale for lv in levels]
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(levels) + 1), levels)
    ax.set_xlabel(by)
    ax.set_ylabel(axis_label(ylabel, unit))
    return save_figure(fig, study, name, caption=caption)


#: the per-trial measures of the aiming analyses, in the order of the per-trial table
TRIAL_MEASURES = [
    "adcd_deg",
    "adcd_compensated_deg",
    "kappa",
    "sd_yaw_deg",
    "sd_pitch_deg",
    "mean_azimuth_deg",
    "mean_elevation_deg",
    "sample_elevation_mean_deg",
    "azimuth_sectors_visited",
    "sway_path_m",
    "duration_s",
    "n",
    "n_dropped",
]


def roles(study, params: dict, opts: dict, table: pd.DataFrame) -> dict:
    """The vision factor and its aiming-task level checked against the trials
    (:func:`analyses._design.check_roles`)."""
    from ._design import check_roles

    r = check_roles(study, params, opts, table)
    return {"viewing": r["viewing"], "boresight": r["boresight"]}


def per_trial(table: pd.DataFrame, opts: dict) -> pd.DataFrame:
    """One row per trial: subject, factor levels, repetition and every aiming measure."""
    from ._design import per_trial_columns

    facs = [f for f in opts["factors"] if f not in ("subject", "session", "repetition", "run")]
    cols = per_trial_columns(
        table, facs, ["azimuth_nominal_deg", "elevation_nominal_deg", *TRIAL_MEASURES]
    )
    return table[cols].copy()
