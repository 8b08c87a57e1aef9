"""The common result of every reader: canonical samples plus metadata and counts.

Canonical ``samples`` columns (``data_schema/samples.schema.json``):

========  =========  ====================================================================
column    dtype      meaning
========  =========  ====================================================================
trial     category   trial id (file stem when read without a study)
sensor    category   sensor role or name (``head``, a marker name, ``cop``)
t_s       float64    seconds from the recording's first sample
x_m       float64    position, metres, world frame RAS (x right)
y_m       float64    position, metres, world frame RAS (y anterior)
z_m       float64    position, metres, world frame RAS (z superior)
qw..qz    float64    unit quaternion, scalar first, sensor to world (RAS)
flags     uint16     bitmask, see :class:`Flag`
========  =========  ====================================================================

A column a source does not provide (z for a force plate, position for an orientation-only
HMD log) is NaN; ``Recording.meta["provides"]`` says which groups are present.
"""

from __future__ import annotations

import enum
import functools
import os
from dataclasses import dataclass, fields
from os import PathLike

import numpy as np
import pandas as pd

from ..alongside import stage_threads
from ..errors import InputError, ReaderError
from ..geometry.frames import axes_matrix, remap_positions, remap_quaternions  # noqa: F401

SAMPLE_COLUMNS = ["trial", "sensor", "t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz", "flags"]
POSITION_COLUMNS = ["x_m", "y_m", "z_m"]
QUAT_COLUMNS = ["qw", "qx", "qy", "qz"]

POSITION_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
ANGLE_UNITS = {"deg": np.pi / 180.0, "rad": 1.0}


class Flag(enum.IntFlag):
    """Per-sample bitmask stored in ``samples.flags`` (documented in data_schema)."""

    INTERPOLATED = 1  #: value filled by interpolation or resampling
    SPIKE = 2  #: spurious reading detected (and replaced) by preprocessing
    DROPOUT = 4  #: part of the row was missing in the source (some values NaN)
    OUT_OF_RANGE = 8  #: position outside the declared range or |q| far from 1
    DUPLICATE_TIME = 16  #: same timestamp as the previous sample of this sensor
    NONMONOTONIC_TIME = 32  #: timestamp earlier than the previous sample of this sensor
    RENORMALISED = 64  #: quaternion renormalised or sign-flipped by preprocessing


@dataclass
class Counts:
    """What a reader saw: nothing is dropped or repaired silently."""

    rows_read: int = 0  #: sample rows (sensor x frame) in the source
    rows_kept: int = 0  #: rows in ``samples``
    dropouts: int = 0  #: rows missing entirely or all zero (dropped)
    partial: int = 0  #: rows with some values missing (kept, flagged DROPOUT)
    duplicate_timestamps: int = 0
    nonmonotonic_timestamps: int = 0
    out_of_range: int = 0
    truncated: int = 0  #: a last line cut while being written (no newline), dropped

    def add(self, other: Counts) -> Counts:
        return Counts(**{k: getattr(self, k) + getattr(other, k) for k in _COUNT_FIELDS})

    def as_dict(self) -> dict:
        """The counts by name, in field order (what ``dataclasses.asdict`` gives for these
        int fields, without its recursive deep copy)."""
        return {k: getattr(self, k) for k in _COUNT_FIELDS}


_COUNT_FIELDS = tuple(f.name for f in fields(Counts))


class Recording:
    """A tracker file read into the canonical schema.

    Attributes
    ----------
    table : pyarrow.Table
        Canonical samples (see module docstring) as Arrow: metres and seconds, RAS world
        frame, a missing value as null. This is what the store writes; the readers build it
        without copying the parsed columns where they can.
    samples : DataFrame
        The same samples as pandas (missing values NaN, ids categorical), converted from
        ``table`` on first use and kept. A DataFrame changed in place must be assigned back
        (``rec.samples = df``), which makes it the source of ``table`` from then on; assigning
        ``rec.table`` likewise replaces both.
    meta : dict
        ``reader``, ``source``, ``options``, ``nominal_rate_hz``, ``effective_rate_hz``,
        ``provides`` (subset of ``["position", "orientation"]``), ``sensors``, ``source_axes``,
        ``source_position_unit`` and reader-specific entries (JSON-serialisable).
    counts : Counts
    """

    def __init__(
        self,
        samples: pd.DataFrame | None = None,
        meta: dict | None = None,
        counts: Counts | None = None,
        *,
        table=None,
    ):
        if (samples is None) == (table is None):
            raise TypeError("Recording needs exactly one of samples (DataFrame) or table")
        self._df = samples
        self._table = table
        self.meta = {} if meta is None else meta
        self.counts = Counts() if counts is None else counts

    @property
    def samples(self) -> pd.DataFrame:
        if self._df is None:
            self._df = self._table.to_pandas(split_blocks=True)
        return self._df

    @samples.setter
    def samples(self, df: pd.DataFrame) -> None:
        self._df = df
        self._table = None

    @property
    def table(self):
        if self._table is None:
            import pyarrow as pa

            self._table = pa.Table.from_pandas(self._df, preserve_index=False)
        return self._table

    @table.setter
    def table(self, table) -> None:
        self._table = table
        self._df = None

    def summary(self) -> str:
        """One line per file: rows read/kept, dropouts, timestamp problems, rates."""
        c = self.counts
        nom = self.meta.get("nominal_rate_hz")
        eff = self.meta.get("effective_rate_hz")

        def f(v):
            return "?" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.4g}"

        return (
            f"{self.meta.get('source', '?')}: {self.meta.get('reader', '?')}, "
            f"{c.rows_read} rows read, {c.rows_kept} kept, {c.dropouts} dropouts dropped, "
            f"{c.partial} partial, {c.duplicate_timestamps} duplicate and "
            f"{c.nonmonotonic_timestamps} non-monotonic timestamps, {c.out_of_range} out of "
            f"range{'; the last line was cut (truncated file) and dropped' if c.truncated else ''}"
            f"; rate nominal {f(nom)} Hz, effective {f(eff)} Hz"
        )

    def __len__(self) -> int:
        return self._table.num_rows if self._table is not None else len(self._df)

    def __repr__(self) -> str:
        return (
            f"Recording({self.meta.get('source', '?')!r}, reader="
            f"{self.meta.get('reader', '?')!r}, rows={len(self)}, "
            f"sensors={self.meta.get('sensors')})"
        )


def unit_factor(unit: str, table: dict, key: str, path=None) -> float:
    """Scale factor of ``unit`` from ``table``; :class:`InputError` naming the key otherwise."""
    try:
        return table[unit]
    except (KeyError, TypeError):
        raise InputError(
            f"unknown unit {unit!r}; expected one of {', '.join(table)}", path=path, key=key
        ) from None


def effective_rate(t_s: np.ndarray) -> float:
    """Effective sampling rate in Hz: ``1 / median(Δt)`` over positive steps (NaN if none)."""
    t = np.asarray(t_s, dtype=float)
    t = t[np.isfinite(t)]
    if len(t) < 2:
        return float("nan")
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else float("nan")


def build_samples(
    path: str | PathLike,
    t: np.ndarray,
    sensors: dict,
    *,
    reader: str,
    options: dict | None = None,
    time_unit: str = "s",
    position_unit: str = "m",
    axes: str = "RAS",
    nominal_rate_hz: float | None = None,
    trial: str | None = None,
    max_abs_position_m: float = 20.0,
    extra_meta: dict | None = None,
    consume: bool = False,
    truncated: int = 0,
) -> Recording:
    """Assemble a :class:`Recording` from per-sensor arrays in source units and axes.

    Every reader ends here, so units, axes, dropouts, timestamp checks and counts are handled
    in one place.

    Parameters
    ----------
    t : (N,) array
        Timestamps of the frames in ``time_unit`` (NaN allowed: such rows are dropouts).
    sensors : dict
        ``name -> {"position": P or None, "quaternion": Q or None}`` in source units and axes;
        quaternions scalar first, sensor to source. ``P`` is an ``(N, 2|3)`` array, or a list
        of 2 or 3 columns; ``Q`` an ``(N, 4)`` array or a list of 4 columns ``w, x, y, z``. A
        column is a 1-D float array or a pyarrow (chunked) float64 array with nulls for
        missing values; Arrow columns pass into the output without a copy when no unit,
        sign or dropped row changes them. A row whose values are all missing (NaN or null)
        or all exactly zero is a dropout and dropped; a row with some missing is kept and
        flagged ``DROPOUT``.
    axes : str
        Source axis letters (see :mod:`pipeline.geometry.frames`); 2 letters for planar data.
    truncated : int
        1 when the reader dropped a last line cut while the file was written
        (:func:`pipeline.ingest._text.cut_offset`); stored in ``counts.truncated``.
    consume : bool
        Take ownership of the arrays in ``sensors``: each entry is removed from ``sensors``
        when it is read. Default False: ``sensors`` is left untouched. Input arrays are never
        modified either way; the output may share their memory (no copy is made of a column
        that passes unchanged), so they must not be modified after the call.

    The samples are assembled as an Arrow table, one chunk per sensor and column
    (:attr:`Recording.table`); a value missing in the output is null there and NaN in
    :attr:`Recording.samples`.
    """
    import pyarrow as pa

    path = str(path)
    tf = unit_factor(time_unit, TIME_UNITS, "time_unit", path)
    pf = unit_factor(position_unit, POSITION_UNITS, "position_unit", path)
    t = np.asarray(t, dtype=float)
    if tf != 1.0:
        t = t * tf
    n = len(t)
    if n == 0:
        raise ReaderError("no samples in file", path=path)
    if not sensors:
        raise ReaderError("no sensor data found", path=path)
    finite_t = np.isfinite(t)
    t0 = float(np.min(t[finite_t])) if finite_t.any() else 0.0
    eff_rate = effective_rate(t)
    trial = trial if trial is not None else _stem(path)

    counts = Counts()
    provides = set()
    names = [str(k) for k in sensors]
    keys = list(sensors)
    # cached per axes string (a non-string goes to axes_matrix, which names the problem)
    terms = _axes_terms if isinstance(axes, str) else _axes_terms.__wrapped__
    _, q_identity, pmap, qmat = terms(axes)
    ts = t - t0
    dt = np.diff(ts)
    ctx = {
        "n": n,
        "ts": ts,
        "tbad": ~finite_t,
        "pf": pf,
        "axes": axes,
        "max_abs": max_abs_position_m,
        "pmap": pmap,
        "q_identity": q_identity,
        "qmat": qmat,
        # t_s and the timestamp checks of a sensor that keeps every row, shared by all such
        "ts_all": (pa.array(ts), np.flatnonzero(dt == 0) + 1, np.flatnonzero(dt < 0) + 1),
        "sensor_dict": pa.array(names, pa.string()),
        "trial_dict": pa.array([str(trial)], pa.string()),
        "zeros": np.zeros(n, np.int32),
        "nulls": pa.nulls(n, pa.float64()),  # sliced for every absent column (no copies)
    }
    del dt
    jobs = []
    for code, key in enumerate(keys):
        name = names[code]
        d = sensors.pop(key) if consume else sensors[key]
        pcols = _as_columns(
            d.get("position"),
            len(axes),
            n,
            name,
            "position",
            path,
            f"({n}, {len(axes)}) for axes {axes!r}",
        )
        qcols = _as_columns(d.get("quaternion"), 4, n, name, "quaternion", path, f"({n}, 4)")
        del d
        if pcols is None and qcols is None:
            continue
        provides.update(["position"] if pcols else [])
        provides.update(["orientation"] if qcols else [])
        jobs.append((code, pcols, qcols))
    del pcols, qcols
    if not jobs:
        raise ReaderError("no position or orientation data found", path=path)
    # sensors are independent: on large inputs two threads share them (numpy and pyarrow
    # release the GIL); results are gathered in sensor order, so the output is the same.
    # There, each sensor's temporaries are also handed back to the system when it is done,
    # or the heap keeps them all and the peak grows by about the input's size again.
    large = n * len(jobs) >= PARALLEL_ROWS
    workers = min(2, stage_threads()) if large else 1
    build = (
        (lambda job: _sensor_chunks(job, ctx, release=True))
        if large
        else (lambda job: _sensor_chunks(job, ctx))
    )
    out = {c: [] for c in SAMPLE_COLUMNS}
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(build, jobs))
    else:
        results = [build(job) for job in jobs]
    del jobs
    for chunks, c in results:
        counts = counts.add(c)
        for col, v in chunks.items():
            out[col].append(v)
    del results

    types = {
        "trial": pa.dictionary(pa.int32(), pa.string()),
        "sensor": pa.dictionary(pa.int32(), pa.string()),
        "flags": pa.uint16(),
    }
    arrays = []
    for c in SAMPLE_COLUMNS:
        chunks = []
        for v in out[c]:
            chunks.extend(v.chunks if isinstance(v, pa.ChunkedArray) else [v])
        arrays.append(pa.chunked_array(chunks, type=types.get(c, pa.float64())))
    table = pa.Table.from_arrays(arrays, names=SAMPLE_COLUMNS)
    meta = {
        "reader": reader,
        "source": path,
        "options": dict(options or {}),
        "nominal_rate_hz": None if nominal_rate_hz is None else float(nominal_rate_hz),
        "effective_rate_hz": eff_rate,
        "provides": sorted(provides),
        "sensors": names,
        "source_axes": axes,
        "source_position_unit": position_unit,
        "source_time_unit": time_unit,
        "t0_source_s": t0,
        "frames": n,
    }
    meta.update(extra_meta or {})
    counts.truncated = int(truncated)
    return Recording(table=table, meta=meta, counts=counts)


@functools.lru_cache(maxsize=64)
def _axes_terms(axes: str) -> tuple:
    """``(M, quaternions unchanged, [(world axis, sign) per source axis], M')`` of source
    axes ``axes`` (once per axes string; every file of a study has the same); ``M' = det(M)
    M``, the rotation :func:`~pipeline.geometry.frames.remap_quaternions` turns quaternion
    axes by, as nested tuples (None for planar axes)."""
    amat = axes_matrix(axes)
    amat.flags.writeable = False
    qmat = amat * np.linalg.det(amat) if len(axes) == 3 else None
    pmap = [(int(np.flatnonzero(amat[:, j])[0]), float(amat[:, j].sum())) for j in range(len(axes))]
    same = qmat is None or bool(np.allclose(qmat, np.eye(3)))
    rows = None if qmat is None else tuple(tuple(float(v) for v in r) for r in qmat)
    return amat, same, pmap, rows


#: sample rows (frames x sensors) from which build_samples shares the sensors among threads
#: and releases each sensor's temporaries
PARALLEL_ROWS = 1_000_000


def _sensor_chunks(job, ctx, release: bool = False) -> tuple[dict, Counts]:
    """One sensor's output columns (Arrow) and counts; see :func:`build_samples`.

    ``release``: hand the freed temporaries back to the system before returning.
    """
    import pyarrow as pa

    code, pcols, qcols = job
    n, pf = ctx["n"], ctx["pf"]
    counts = Counts()
    cols = (pcols or []) + (qcols or [])
    anynan = np.zeros(n, bool)
    zero_or_nan = np.ones(n, bool)  # every value missing or exactly 0 (covers all-missing)
    beyond = np.zeros(n, bool)  # a position farther than max_abs_position_m
    literal_nan = []  # Arrow columns holding NaN values (not nulls)
    npos = len(pcols or ())
    # the quaternion columns as converted here, kept for the quaternion block below unless
    # the input is large (then each is converted again there, one at a time: the memory of
    # one column instead of four)
    qnum: list = [None] * 4
    for j, c in enumerate(cols):
        a = _to_numpy(c)
        vn = np.isnan(a)
        anynan |= vn
        if not isinstance(c, np.ndarray) and np.count_nonzero(vn) > c.null_count:
            literal_nan.append(j)
        vn |= a == 0
        zero_or_nan &= vn
        if j < npos:
            beyond |= np.abs(a) * abs(pf) > ctx["max_abs"]
        elif not release:
            qnum[j - npos] = a
        del a, vn
    del cols
    missing = zero_or_nan | ctx["tbad"]
    partial = anynan & ~missing
    keep = ~missing
    del anynan, zero_or_nan, missing
    k = int(keep.sum())
    counts.rows_read = n
    counts.dropouts = n - k
    counts.partial = int(partial.sum())
    counts.rows_kept = k
    every = k == n
    keep_arrow = None if every else pa.array(keep)

    def pick(c):
        if every:
            return c
        return c[keep] if isinstance(c, np.ndarray) else c.filter(keep_arrow)

    if every:
        t_arrow, dup, nonmono = ctx["ts_all"]
    else:
        tk = ctx["ts"][keep]
        dt = np.diff(tk) if k > 1 else np.empty(0)
        dup = np.flatnonzero(dt == 0) + 1
        nonmono = np.flatnonzero(dt < 0) + 1
        t_arrow = pa.array(tk)
    fk = np.zeros(k, np.uint16)
    fk[pick(partial)] |= np.uint16(Flag.DROPOUT)
    fk[dup] |= np.uint16(Flag.DUPLICATE_TIME)
    fk[nonmono] |= np.uint16(Flag.NONMONOTONIC_TIME)
    counts.duplicate_timestamps = len(dup)
    counts.nonmonotonic_timestamps = len(nonmono)
    oor = pick(beyond)
    world = [None, None, None]
    if pcols is not None:
        for j, (i, sign) in enumerate(ctx["pmap"]):
            world[i] = _scaled(pick(pcols[j]), pf * sign, j in literal_nan)
    qout = [None] * 4
    if qcols is not None:
        # one component at a time into a column-major block: each output column is then a
        # contiguous view that Arrow takes without a copy (memory of one quaternion block)
        qk = np.empty((k, 4), order="F")
        # each input column, once copied, is let go by the job's list (built here, never the
        # caller's), so that a consumed input is freed now rather than with the whole sensor
        for i in range(4):
            a = qnum[i]
            if a is None:
                qk[:, i] = _to_numpy(pick(qcols[i]))
            elif every:
                qk[:, i] = a
            else:
                np.compress(keep, a, out=qk[:, i])
            qcols[i] = qnum[i] = a = None
        qn = qk[:, 0] ** 2  # the norm a column at a time: no (k, 4) temporary
        for i in range(1, 4):
            qn += qk[:, i] ** 2
        np.sqrt(qn, out=qn)
        # a norm far from 1, or an infinite component (inf, 1e999): out of range
        oor |= (np.isfinite(qn) & (np.abs(qn - 1.0) > 0.1)) | np.isinf(qn)
        del qn
        qc = [qk[:, i] for i in range(4)]
        if not ctx["q_identity"]:
            qc = [qc[0]] + _turned(qc[1:], ctx["qmat"])
        qout = [pa.array(c, from_pandas=True) for c in qc]
        del qk, qc
    fk[oor] |= np.uint16(Flag.OUT_OF_RANGE)
    counts.out_of_range = int(oor.sum())
    null_col = ctx["nulls"].slice(0, k)
    chunks = {
        "trial": pa.DictionaryArray.from_arrays(pa.array(ctx["zeros"][:k]), ctx["trial_dict"]),
        "sensor": pa.DictionaryArray.from_arrays(
            pa.array(np.full(k, code, np.int32)), ctx["sensor_dict"]
        ),
        "t_s": t_arrow,
        "flags": pa.array(fk),
    }
    for c, v in zip(POSITION_COLUMNS + QUAT_COLUMNS, world + qout):
        chunks[c] = null_col if v is None else v
    if release:
        del pcols, qcols, keep, partial, beyond, oor, fk, world, qout
        release_freed_memory()
    return chunks, counts


def _turned(v: list, mp: tuple) -> list:
    """The vector part ``v`` (three columns) of quaternions turned by ``M'``, ``v @ M'^T``
    (:func:`~pipeline.geometry.frames.remap_quaternions`) a column at a time, to the bit.

    ``M'`` is a signed permutation (entries 0 and +-1): every product is exact and at most
    one term of a sum is not a zero, so the order of the sum does not matter; a NaN in a
    row, times 0, makes the whole row NaN. The matrix product accumulates from +0, so a
    sum of zeros is +0 (never -0): adding +0 last gives that."""
    out = []
    for r in mp:
        c = v[0] * r[0]
        c += v[1] * r[1]
        c += v[2] * r[2]
        c += 0.0
        out.append(c)
    return out


def _as_columns(v, width: int, n: int, name, what: str, path, expected: str):
    """A position or quaternion input as a list of ``width`` columns of length ``n`` (or None)."""
    if v is None:
        return None
    if isinstance(v, (list, tuple)):
        cols = [c if _is_arrow(c) else np.asarray(c, dtype=float) for c in v]
        if (
            len(cols) != width
            or any(len(c) != n for c in cols)
            or any(isinstance(c, np.ndarray) and c.ndim != 1 for c in cols)
        ):
            raise ReaderError(
                f"sensor {name!r}: {what} has {len(cols)} columns of lengths "
                f"{[len(c) for c in cols]}, expected {expected}",
                path=path,
            )
        return cols
    a = np.asarray(v, dtype=float)
    if a.ndim != 2 or a.shape != (n, width):
        raise ReaderError(
            f"sensor {name!r}: {what} has shape {a.shape}, expected {expected}", path=path
        )
    return [a[:, j] for j in range(width)]


def _is_arrow(c) -> bool:
    import pyarrow as pa

    return isinstance(c, (pa.Array, pa.ChunkedArray))


def _arrow_float(c):
    """A float column as pyarrow float64 (NaN as null); input arrays are not modified."""
    import pyarrow as pa

    return pa.array(c, type=pa.float64(), from_pandas=True)


def _scaled(c, factor: float, literal_nan: bool = False):
    """``c * factor`` as a pyarrow float64 column with missing values as null."""
    if isinstance(c, np.ndarray):
        return _arrow_float(c * factor if factor != 1.0 else c)
    import pyarrow as pa
    import pyarrow.compute as pc

    if literal_nan:  # a NaN in the source is a missing value: null
        c = pc.if_else(pc.is_nan(c), pa.scalar(None, pa.float64()), c)
    return pc.multiply(c, pa.scalar(factor, pa.float64())) if factor != 1.0 else c


def _to_numpy(c) -> np.ndarray:
    """A column as a float numpy array, missing values NaN."""
    if isinstance(c, np.ndarray):
        return c
    return np.asarray(c.to_numpy(zero_copy_only=False), dtype=float)


def release_freed_memory() -> None:
    """Hand freed heap memory back to the operating system (peak memory on large files).

    Arrays of a few MB freed by numpy or pyarrow's system pool stay in the C allocator's
    heap, still counted in the process's resident memory, until they are reused; glibc's
    ``malloc_trim(0)`` returns their pages. pyarrow's default pool is asked to release what
    it keeps as well. Where neither applies (no glibc) this does nothing.
    """
    import pyarrow as pa

    try:
        pa.default_memory_pool().release_unused()
    except AttributeError:  # older pyarrow
        pass
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


_TRIM = []


def _malloc_trim():
    """glibc's ``malloc_trim`` through ctypes, or None (other C libraries)."""
    if not _TRIM:
        fn = None
        try:
            import ctypes

            fn = getattr(ctypes.CDLL(None), "malloc_trim", None)
            if fn is not None:
                fn.argtypes = [ctypes.c_size_t]
                fn.restype = ctypes.c_int
        except (OSError, TypeError):  # pragma: no cover - no handle on the C library (Windows)
            fn = None
        _TRIM.append(fn)
    return _TRIM[0]


def _stem(path: str) -> str:
    base = os.path.basename(path)
    return base.split(".")[0] if base else "trial"
