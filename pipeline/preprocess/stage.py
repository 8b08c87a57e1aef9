"""The preprocess stage: ingested samples into eye positions and head forward vectors.

``preprocess_study(study)`` reads ``data/<study>/ingested/samples.parquet`` (+ trials) and
writes ``data/<study>/preprocessed/eye.parquet`` (``data_schema/eye.schema.json``) and
``preprocessed/trials.parquet`` (the ingested trials table plus what preprocessing counted),
both with provenance. Steps, per trial of the chosen sensor, in this order:

1. drop samples flagged DUPLICATE_TIME or NONMONOTONIC_TIME and samples with a missing
   position or orientation value (counted);
2. quaternion hygiene: renormalise, one hemisphere (:func:`quaternion_hygiene`, flagged
   RENORMALISED);
3. resampling by linear interpolation (nlerp for quaternions) to a uniform rate where the
   source is irregular, or always when ``resample_hz`` is set (flagged INTERPOLATED);
4. the trial window (``trial_window_s``, default ``design.trial_window_s``; samples outside are
   dropped and counted);
5. Hampel spike removal of the sensor positions (flagged SPIKE): a deviation from the
   running median beyond ``spike_threshold`` robust SDs and beyond ``spike_min_m``;
6. optional zero-phase Butterworth low-pass of the positions and, with
   ``lowpass_orientation = true``, of the orientations by the same filter
   (:func:`quaternion_lowpass`: rotation vectors about the trial's mean orientation);
7. the skull-model eye offset (:mod:`.eye`) with its sensitivity variants, and the head
   forward vector.

Steps 1-4 run per trial on separate 1-D columns (elementwise numpy); steps 5-7 on stacks of
a few equal-length trials at a time (small enough to stay in the CPU cache).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import paths
from ..errors import InputError
from ..ingest.recording import Flag
from ..measures.aiming import forward_vectors
from ..store import provenance, read_parquet, sha256_file, write_parquet
from ..study import Study, load_study
from .eye import eye_positions, offset_variants, skull_offset
from .filters import (
    butterworth_lowpass,
    hampel,
    is_uniform,
    quaternion_hygiene_columns,
    quaternion_lowpass,
    resample_uniform_columns,
    trial_window,
)

log = logging.getLogger("boresight.preprocess")

__all__ = [
    "PREPROCESS_DEFAULTS",
    "preprocess_params",
    "preprocess_trials",
    "cut_trials",
    "preprocess_study",
    "TrialCounts",
    "EYE_COLUMNS",
]

PREPROCESS_DEFAULTS = {
    "sensor": None,  # sensor role; default "head" if present, else the first sensor
    "trial_window_s": None,  # [start, end) seconds from the first sample; default design's
    "spikes": True,
    "spike_window_s": 0.05,  # Hampel window 2k+1 samples, k = round(window_s * rate / 2) >= 1
    "spike_threshold": 3.0,  # robust SDs
    "spike_min_m": 0.002,  # and at least this far from the running median
    "resample_hz": None,  # None: only irregular trials, to their nominal/effective rate
    "lowpass_hz": None,  # None: no low-pass
    "lowpass_order": 4,
    "lowpass_orientation": False,  # the same low-pass on the orientations (quaternion-safe)
    "forward": "y",  # sensor-frame forward axis for the head forward vector
    "quaternion_tol": 1e-6,
}

EYE_COLUMNS = [
    "trial",
    "t_s",
    "eye_x_m",
    "eye_y_m",
    "eye_z_m",
    "eye_long_x_m",
    "eye_long_y_m",
    "eye_long_z_m",
    "eye_short_x_m",
    "eye_short_y_m",
    "eye_short_z_m",
    "sensor_x_m",
    "sensor_y_m",
    "sensor_z_m",
    "forward_x",
    "forward_y",
    "forward_z",
    "flags",
]


@dataclass
class TrialCounts:
    """What preprocessing changed in one trial (nothing is dropped or repaired silently)."""

    samples_in: int = 0
    dropped_timestamps: int = 0  #: duplicate or backward timestamps
    dropped_missing: int = 0  #: some position/orientation value missing
    renormalised: int = 0
    sign_flipped: int = 0
    interpolated: int = 0  #: resampled samples not at a source time
    dropped_window: int = 0  #: outside the trial window
    spikes: int = 0  #: samples with a replaced spike
    samples_out: int = 0
    rate_hz: float = float("nan")
    resampled: bool = False


def preprocess_params(study: Study | None = None, overrides: dict | None = None) -> dict:
    """The ``[preprocess]`` table merged over :data:`PREPROCESS_DEFAULTS` and checked."""
    p = dict(PREPROCESS_DEFAULTS)
    cfg = dict(study.config.get("preprocess", {})) if study is not None else {}
    cfg.update(overrides or {})
    unknown = sorted(set(cfg) - set(p))
    if unknown:
        raise InputError(
            f"unknown key {unknown[0]!r}; expected one of {', '.join(sorted(p))}",
            path=getattr(study, "toml_path", None),
            key=f"preprocess.{unknown[0]}",
        )
    p.update(cfg)
    if p["trial_window_s"] is None and study is not None:
        p["trial_window_s"] = study.design.get("trial_window_s")
    tw = p["trial_window_s"]
    if tw is not None and (len(tw) != 2 or not tw[1] > tw[0]):
        raise InputError(
            f"trial_window_s must be [start, end] with end > start, got {tw!r}",
            path=getattr(study, "toml_path", None),
            key="preprocess.trial_window_s",
        )
    if not isinstance(p["lowpass_orientation"], bool):
        raise InputError(
            f"lowpass_orientation must be true or false, got {p['lowpass_orientation']!r}",
            path=getattr(study, "toml_path", None),
            key="preprocess.lowpass_orientation",
        )
    for k in ("spike_window_s", "spike_threshold"):
        if not (isinstance(p[k], (int, float)) and p[k] > 0):
            raise InputError(
                f"{k} must be a positive number, got {p[k]!r}",
                path=getattr(study, "toml_path", None),
                key=f"preprocess.{k}",
            )
    return p


def _phase1_columns(t, cols: list, flags, nominal_hz, p) -> tuple:
    """Per trial: drop bad rows, quaternion hygiene, resample, trial window; the trial given
    as 1-D columns (``cols``: x, y, z, qw, qx, qy, qz): ``(t, cols, flags, counts)``.
    Elementwise numpy on separate columns instead of reductions over the short axis of
    ``(N, 3)`` / ``(N, 4)`` rows and row gathers, which cost several times more per value
    (tests/test_preprocess.py keeps the row-array version as its bit-for-bit reference)."""
    c = TrialCounts(samples_in=len(t))
    flags = np.asarray(flags, dtype=np.uint16)
    bad_t = (flags & np.uint16(Flag.DUPLICATE_TIME | Flag.NONMONOTONIC_TIME)) != 0
    n_bad = int(np.count_nonzero(bad_t))
    keep = ~bad_t
    c.dropped_timestamps = n_bad
    tk = t[keep] if n_bad else t
    if len(tk) > 1:
        # strictly increasing stamps are their own running maximum: nothing more to drop
        later = tk[1:] > tk[:-1]
        if not later.all():
            runmax = np.maximum.accumulate(tk)
            later = tk[1:] > runmax[:-1]
        n_late = int(np.count_nonzero(~later))
        if n_late:
            idx = np.flatnonzero(keep)
            keep[idx[1:][~later]] = False
            c.dropped_timestamps += n_late
    qfin = [np.isfinite(a) for a in cols[3:]]
    has_q = bool(qfin[0].any() or qfin[1].any() or qfin[2].any() or qfin[3].any())
    fin = None
    for a in cols[:3]:
        f = np.isfinite(a)
        if f.any():  # a force plate provides no z
            fin = f if fin is None else fin & f
    if has_q:
        qall = qfin[0] & qfin[1] & qfin[2] & qfin[3]
        fin = qall if fin is None else fin & qall
    if fin is not None:
        missing = ~fin & keep
        c.dropped_missing = int(np.count_nonzero(missing))
        keep &= ~missing
    if keep.all():
        flags = flags.copy()
    else:
        sel = np.flatnonzero(keep)
        t, flags = t.take(sel), flags.take(sel)
        cols = [a.take(sel) for a in cols]
    if len(t) < 4:
        raise InputError(f"only {len(t)} usable samples", key="samples")
    if has_q:
        qc, changed, c.renormalised, c.sign_flipped = quaternion_hygiene_columns(
            *cols[3:], p["quaternion_tol"]
        )
        cols = cols[:3] + qc
        flags[changed] |= np.uint16(Flag.RENORMALISED)
    rate = p["resample_hz"]
    uniform = is_uniform(t)
    if rate is None and not uniform:
        rate = nominal_hz if nominal_hz and np.isfinite(nominal_hz) else 1.0 / np.median(np.diff(t))
    if rate is not None:
        t, cols, flags, c.interpolated = resample_uniform_columns(
            t, cols, float(rate), flags, quaternion_columns=slice(3, 7) if has_q else None
        )
        c.resampled = True
        c.rate_hz = float(rate)
    else:
        c.rate_hz = float(1.0 / np.median(np.diff(t)))
    tw = p["trial_window_s"]
    if tw is not None:
        t0 = t[0]
        rel = t - t0
        w, c.dropped_window = trial_window(rel, float(tw[0]), float(tw[1]))
        if c.dropped_window:
            sel = np.flatnonzero(w)
            t, flags = rel.take(sel), flags.take(sel)
            cols = [a.take(sel) for a in cols]
        else:
            t = rel
    return t, cols, flags, c


#: samples per stack filtered at once (trials of one length and rate): the stacks of a few
#: trials and their temporaries fit in the CPU cache, a whole study's would not
_STACK_ROWS = 32768


def preprocess_trials(trials: list[dict], params: dict, offset: dict) -> tuple[pd.DataFrame, list]:
    """Preprocess a list of trials (array level; the stage and the benchmark call this).

    Each item: ``{"trial", "t_s" (N,), "position_m" (N, 3), "quaternion" (N, 4), "flags" (N,),
    "nominal_rate_hz"}``. Returns the eye table (columns :data:`EYE_COLUMNS`) and a list of
    :class:`TrialCounts` in the order given.
    """
    inputs = []
    for tr in trials:
        pos = np.asarray(tr["position_m"], float)
        q = np.asarray(tr["quaternion"], float)
        inputs.append(
            (
                np.asarray(tr["t_s"], float),
                [pos[:, k] for k in range(pos.shape[1])] + [q[:, k] for k in range(q.shape[1])],
                np.asarray(tr["flags"]),
                tr.get("nominal_rate_hz"),
            )
        )
    return _preprocess(inputs, [tr["trial"] for tr in trials], params, offset)


def _preprocess(inputs: list, labels: list, params: dict, offset: dict) -> tuple:
    """:func:`preprocess_trials` of trials given as ``(t_s, [x, y, z, qw, qx, qy, qz],
    flags, nominal_rate_hz)`` (1-D arrays) with their labels."""
    p = params
    stage1 = []
    for (t, cols, fl, nominal), label in zip(inputs, labels):
        try:
            stage1.append(_phase1_columns(t, cols, fl, nominal, p))
        except InputError as e:
            raise InputError(
                f"trial {label}: {e.message if hasattr(e, 'message') else e}", key="samples"
            ) from None
    counts = [s[3] for s in stage1]
    # the trials one after the other as whole columns, trial i at rows st1[i]:st1[i + 1]
    st1 = np.r_[0, np.cumsum([len(s[0]) for s in stage1])].astype(np.int64)
    if stage1:
        t1 = np.concatenate([s[0] for s in stage1])
        c1 = [np.concatenate([s[1][k] for s in stage1]) for k in range(len(stage1[0][1]))]
        f1 = np.concatenate([s[2] for s in stage1])
    else:
        t1, f1 = np.empty(0), np.empty(0)
        c1 = [np.empty(0) for _ in range(7)]
    stage1.clear()
    # positions and quaternions stay whole 1-D columns: each stack gathers its rows into
    # its own (T, N, k) block (a whole-study (N, 3) / (N, 4) copy would be a pass over
    # every sample and its memory fresh pages on top of the columns)
    pcols, qcols = c1[:3], c1[3:]

    def stacked(cols: list, rows, T: int, n: int) -> np.ndarray:
        out = np.empty((T * n, len(cols)))
        for k, c in enumerate(cols):
            out[:, k] = c[rows]
        return out.reshape(T, n, len(cols))

    var = offset_variants(offset["vector_m"], offset["pooled_sd_m"], offset["sensitivity_sd"])
    L = float(np.linalg.norm(var["nominal"]))
    scale = {
        "eye": 1.0,
        "eye_long": np.linalg.norm(var["long"]) / L if L else 1.0,
        "eye_short": np.linalg.norm(var["short"]) / L if L else 1.0,
    }
    names = list(dict.fromkeys(str(x) for x in labels))
    index = {n: i for i, n in enumerate(names)}
    code_of = np.array([index[str(x)] for x in labels], np.int32)
    # the output has the trials in the order given, samples in time order within a trial:
    # trial i at rows st1[i]:st1[i + 1], as the columns above (t_s is theirs unchanged)
    total = int(st1[-1])
    columns = {name: np.empty(total) for name in EYE_COLUMNS[2:-1]}
    flags = np.empty(total, np.uint16)
    codes = np.empty(total, np.int32)

    def rows_of(trials: list) -> slice | np.ndarray:
        if trials[-1] - trials[0] == len(trials) - 1:  # consecutive trials: a slice
            return slice(int(st1[trials[0]]), int(st1[trials[-1] + 1]))
        return np.concatenate([np.arange(st1[i], st1[i + 1]) for i in trials])

    def put(dst: np.ndarray, rows, values: np.ndarray) -> None:
        if isinstance(rows, slice):
            dst[rows].reshape(values.shape)[...] = values
        else:
            dst[rows] = values.reshape(-1)

    # group equal-length trials with equal rates for batched filtering
    groups: dict = {}
    for i, c in enumerate(counts):
        groups.setdefault((int(st1[i + 1] - st1[i]), round(c.rate_hz, 9)), []).append(i)
    for (n, rate), idx in groups.items():
        g_rows = rows_of(idx)
        has_q = all(bool(np.isfinite(c[g_rows]).all()) for c in qcols)
        # every step below treats each trial on its own: a group is filtered a few trials
        # at a time, so that the (T, N, ...) stacks and their temporaries stay in the cache
        step = max(1, _STACK_ROWS // max(n, 1))
        for c0 in range(0, len(idx), step):
            part = idx[c0 : c0 + step]
            rows = rows_of(part)
            T = len(part)
            P = stacked(pcols, rows, T, n)  # (T, N, 3)
            Q = stacked(qcols, rows, T, n)  # (T, N, 4)
            F = np.array(f1[rows], dtype=np.uint16).reshape(T, n)  # (T, N), its own copy
            if p["spikes"]:
                k = max(1, int(round(p["spike_window_s"] * rate / 2)))
                P, sp = hampel(P, k, p["spike_threshold"], float(p["spike_min_m"]))
                F[sp] |= np.uint16(Flag.SPIKE)
                for j, i in enumerate(part):
                    counts[i].spikes = int(sp[j].sum())
            if p["lowpass_hz"]:
                if n > 3 * (2 * int(p["lowpass_order"]) + 1):
                    P = butterworth_lowpass(
                        P, rate, float(p["lowpass_hz"]), int(p["lowpass_order"])
                    )
            if p["lowpass_hz"] and p["lowpass_orientation"] and has_q:
                if n > 3 * (2 * int(p["lowpass_order"]) + 1):
                    Q = quaternion_lowpass(Q, rate, float(p["lowpass_hz"]), int(p["lowpass_order"]))
            if has_q:
                # R(q) o is linear in o: the variants are the nominal rotated offset rescaled
                ref = offset["reference"]
                r = (
                    np.stack(
                        [
                            eye_positions(np.zeros((n, 3)), Q[j], var["nominal"], ref)
                            for j in range(T)
                        ]
                    )
                    if ref == "mean"
                    else eye_positions(np.zeros_like(P), Q, var["nominal"], "sensor")
                )
            for name in ("eye", "eye_long", "eye_short"):
                if has_q and isinstance(rows, slice):
                    # P + r * scale, a component at a time straight into the output rows
                    # (the same products and sums, without the (T, N, 3) temporaries)
                    for a, ax in enumerate("xyz"):
                        dst = columns[f"{name}_{ax}_m"][rows].reshape(T, n)
                        np.multiply(r[..., a], scale[name], out=dst)
                        np.add(P[..., a], dst, out=dst)
                    continue
                e = P + r * scale[name] if has_q else P
                for a, ax in enumerate("xyz"):
                    put(columns[f"{name}_{ax}_m"], rows, e[..., a])
            for a, ax in enumerate("xyz"):
                put(columns[f"sensor_{ax}_m"], rows, P[..., a])
            fw = forward_vectors(Q, p["forward"]) if has_q else np.full(P.shape, np.nan)
            for a, ax in enumerate("xyz"):
                put(columns[f"forward_{ax}"], rows, fw[..., a])
            put(flags, rows, F)
            put(codes, rows, np.repeat(np.asarray(part, np.int32), n).reshape(T, n))
            for i in part:
                counts[i].samples_out = n
    columns = {"t_s": t1, **columns}
    # copy=False: the columns become the frame's own (no 2-D block stacked from them)
    df = pd.DataFrame(
        {
            "trial": pd.Categorical.from_codes(code_of[codes], names),
            **columns,
            "flags": flags,
        },
        copy=False,
    )
    return df, counts


#: sensor kinds (``[tracker].sensor_kinds`` or the sensor's role name): what was measured
SENSOR_KINDS = ("head", "hmd", "cop", "cog", "marker")

#: above this rate an unfiltered centre of pressure is dominated by quantisation noise
COP_UNFILTERED_MAX_HZ = 200.0


def sensor_kind(sensor: str, tracker: dict) -> str:
    """The kind of a sensor role: ``[tracker].sensor_kinds[role]``, else the role itself when
    it is a kind (``cop``, ``head``, ...), else ``marker``."""
    kinds = tracker.get("sensor_kinds") or {}
    k = kinds.get(sensor, sensor)
    return k if k in SENSOR_KINDS else "marker"


def unfiltered_cop_warnings(sensor: str, tracker: dict, rates_hz, params: dict) -> list[str]:
    """A warning when a centre of pressure sampled above 200 Hz is measured without a low-pass:
    at 1 kHz its quantisation noise dominates the Sway Path (a 10 Hz low-pass is usual)."""
    r = np.asarray(rates_hz, float)
    r = r[np.isfinite(r)]
    if (
        sensor_kind(sensor, tracker) != "cop"
        or params.get("lowpass_hz")
        or not len(r)
        or r.max() <= COP_UNFILTERED_MAX_HZ
    ):
        return []
    return [
        f"centre of pressure sampled at {r.max():g} Hz is measured without a low-pass: "
        f"quantisation noise inflates the Sway Path; set [preprocess] lowpass_hz (10 Hz, "
        f"4th-order Butterworth, is usual for quiet standing)"
    ]


#: the columns of ingested/samples.parquet the stage reads (Parquet column projection)
SAMPLE_COLUMNS = ["trial", "sensor", "t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz", "flags"]


def _columns_present(path, wanted: list[str]) -> list[str] | None:
    """``wanted`` in the file's column order, or None (read all) when one is missing, so a
    missing column is reported where it is used, as before."""
    import pyarrow.parquet as pq

    names = pq.read_schema(path).names
    return [c for c in names if c in wanted] if set(wanted) <= set(names) else None


def _read_samples(path, columns: list[str] | None) -> pd.DataFrame:
    """The ingested samples table as a DataFrame without provenance (the stage records its
    input by hash; pandas would deep-copy ``attrs`` into every column and slice taken).

    Numeric columns without nulls, and float columns (nulls as NaN), are taken from Arrow
    one column at a time, each its own array: the values of ``Table.to_pandas`` without the
    2-D block it gathers the float columns into (one more copy of the whole table). Any
    other column (the trial and sensor dictionaries, an integer column with nulls) is
    converted by pandas as before."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path, columns=columns)
    data = {}
    for name in table.column_names:
        col = table.column(name)
        typ = col.type
        if pa.types.is_floating(typ) or (pa.types.is_integer(typ) and col.null_count == 0):
            data[name] = col.to_numpy()
        else:
            data[name] = table.select([name]).to_pandas()[name]
    return pd.DataFrame(data, copy=False)


def _str_codes(col: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Codes of a column's values as strings, in order of first appearance (what
    ``col.astype(str)`` then grouping with ``sort=False`` gives), without converting every
    row: the distinct values are converted, and merged when two give the same string."""
    codes, uniq = pd.factorize(col, sort=False, use_na_sentinel=True)
    names = [str(u) for u in uniq]
    if (codes < 0).any() or len(set(names)) != len(names):
        codes, uniq = pd.factorize(col.astype(str), sort=False)
        names = [str(u) for u in uniq]
    return codes.astype(np.int64), names


def trial_columns(samples: pd.DataFrame, rows: np.ndarray | None = None) -> tuple:
    """The trials of an ingested samples table (the rows where ``rows`` is true) as whole
    columns: ``(names, starts, t_s, [x, y, z, qw, qx, qy, qz], flags)``, 1-D arrays, trial
    ``names[i]`` at rows ``starts[i]:starts[i + 1]``, trials in order of their first row and
    each trial's rows in table order (a stable sort by trial, skipped when the rows are
    already grouped)."""
    if rows is not None and not rows.all():
        samples = samples[rows]
    code, names = _str_codes(samples["trial"])
    t = samples["t_s"].to_numpy(float)
    cols = [samples[c].to_numpy(float) for c in ("x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")]
    flags = samples["flags"].to_numpy(np.uint16)
    if len(code) > 1 and not (code[1:] >= code[:-1]).all():
        order = np.argsort(code, kind="stable")
        t, flags = t[order], flags[order]
        cols = [a[order] for a in cols]
    offsets = np.r_[0, np.cumsum(np.bincount(code, minlength=len(names)))]
    return names, offsets, t, cols, flags


def cut_trials(samples: pd.DataFrame, rows: np.ndarray | None = None) -> list[dict]:
    """The trials of an ingested samples table (the rows where ``rows`` is true) as arrays.

    Returns, in order of each trial's first row, ``{"trial", "t_s", "position_m",
    "quaternion", "flags"}`` with each trial's rows in table order: slices of the whole
    columns (:func:`trial_columns`) at each trial's offsets, not a pandas group per trial.
    """
    names, offsets, t, cols, flags = trial_columns(samples, rows)
    pos, quat = np.column_stack(cols[:3]), np.column_stack(cols[3:])
    return [
        {
            "trial": n,
            "t_s": t[a:b],
            "position_m": pos[a:b],
            "quaternion": quat[a:b],
            "flags": flags[a:b],
        }
        for n, a, b in zip(names, offsets[:-1], offsets[1:])
    ]


def preprocess_study(study: Study | str, overrides: dict | None = None) -> dict:
    """Run the preprocess stage of a study; returns output paths and per-trial counts."""
    st = study if isinstance(study, Study) else load_study(study)
    p = preprocess_params(st, overrides)
    offset = skull_offset(st.config.get("eye_offset", {}), st.tracker.get("axes"))
    src = paths.ingested_dir(st.name) / "samples.parquet"
    src_t = paths.ingested_dir(st.name) / "trials.parquet"
    if not src.exists():
        raise InputError("no ingested samples; run `boresight ingest` first", path=src)
    samples = _read_samples(src, _columns_present(src, SAMPLE_COLUMNS))
    trials_tab = (
        read_parquet(src_t)
        if src_t.exists()
        else pd.DataFrame({"trial": samples["trial"].unique()})
    )
    trials_tab.attrs.clear()  # likewise (the output has its own provenance)
    sensor_code, sensors = _str_codes(samples["sensor"])
    sensor = p["sensor"] or ("head" if "head" in sensors else sensors[0])
    if sensor not in sensors:
        raise InputError(
            f"sensor {sensor!r} not in the samples ({', '.join(sensors)})",
            path=st.toml_path,
            key="preprocess.sensor",
        )
    nominal = {}
    if "nominal_rate_hz" in trials_tab:
        nominal = dict(zip(trials_tab["trial"].astype(str), trials_tab["nominal_rate_hz"]))
    names, starts, t, cols, flags = trial_columns(samples, sensor_code == sensors.index(sensor))
    del samples
    eye, counts = _preprocess(
        [
            (t[a:b], [c[a:b] for c in cols], flags[a:b], nominal.get(n))
            for n, a, b in zip(names, starts[:-1], starts[1:])
        ],
        names,
        p,
        offset,
    )
    out = paths.preprocessed_dir(st.name)
    fields = [f.name for f in dataclasses.fields(TrialCounts)]
    cdf = pd.DataFrame(
        [{"trial": n, **{f: getattr(c, f) for f in fields}} for n, c in zip(names, counts)]
    )
    trials_out = trials_tab.copy()
    trials_out["trial"] = trials_out["trial"].astype(str)
    trials_out = trials_out.drop(
        columns=[c for c in cdf.columns if c != "trial" and c in trials_out]
    )
    trials_out = trials_out.merge(
        cdf.rename(columns={"rate_hz": "preprocessed_rate_hz"}), on="trial", how="inner"
    )
    totals = {
        k: int(cdf[k].sum()) for k in cdf.columns if k not in ("trial", "rate_hz", "resampled")
    }
    warnings = unfiltered_cop_warnings(sensor, st.tracker, cdf["rate_hz"].to_numpy(float), p)
    for w in warnings:
        log.warning("%s: %s", st.name, w)
    inputs = [{"path": "data/" + st.name + "/ingested/samples.parquet", "sha256": sha256_file(src)}]
    if src_t.exists():
        inputs.append(
            {"path": "data/" + st.name + "/ingested/trials.parquet", "sha256": sha256_file(src_t)}
        )
    prov = provenance(
        stage="preprocess",
        study=st.name,
        sensor=sensor,
        sensor_kind=sensor_kind(sensor, st.tracker),
        parameters=p,
        eye_offset=offset,
        inputs=inputs,
        counts=totals,
        warnings=warnings,
    )
    write_parquet(eye, out / "eye.parquet", prov)
    write_parquet(trials_out, out / "trials.parquet", prov)
    log.info(
        "preprocess %s: %d trials, %d samples in, %d out; %d spikes, %d interpolated, "
        "%d outside the window, %d bad timestamps, %d missing values dropped, %d "
        "quaternions renormalised/flipped",
        st.name,
        len(names),
        totals["samples_in"],
        totals["samples_out"],
        totals["spikes"],
        totals["interpolated"],
        totals["dropped_window"],
        totals["dropped_timestamps"],
        totals["dropped_missing"],
        totals["renormalised"] + totals["sign_flipped"],
    )
    return {"eye": out / "eye.parquet", "trials": out / "trials.parquet", "counts": totals}
