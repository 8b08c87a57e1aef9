"""Native Polhemus FASTRAK / LIBERTY / PATRIOT ASCII output records.

A Polhemus tracker in ASCII mode sends one *data record* per station and frame: a short
header naming the station, then the items of the station's *output data list* (set with the
``O`` command) in the order configured, then a carriage return / line feed. Because the
record layout depends on that list, the list is a reader option (``items``).

Record header
-------------
FASTRAK (3SPACE FASTRAK User Manual OPM00PI002 Rev. G, June 2012, "System Data Record: ASCII
Format"): byte 1 record type ``"0"``, byte 2 station number (``"1"``-``"4"``), byte 3 system
error code (a space when there is none), then the items. Example with the factory output list
``2,4,1`` (position, Euler angles, CR LF)::

    01   12.34  -5.67  20.01  10.00   2.00  -3.00

LIBERTY and PATRIOT (LIBERTY User Manual URM03PH156 Rev. H, Aug. 2012, Table 2-1 "ASCII
Response Format"; PATRIOT User Manual URM03PH170 Rev. J, Nov. 2013): bytes 1-2 station
number (``"01"``-``"16"``), byte 3 the initiating command letter (``P`` for a single record,
a letter or space in continuous mode), byte 4 the error indicator (space when none), then the
items::

    01P   12.345  -5.678  20.012  10.000   2.000  -3.000

Output items (``items`` option; FASTRAK / LIBERTY-PATRIOT ``O`` command item numbers)
----------------------------------------------------------------------------------------
======================  ========  =========  ======================================
item                    FASTRAK   LIB/PAT    values
======================  ========  =========  ======================================
``space``               0, 50     0          none (a blank)
``crlf``                1, 51     1          none; in the middle of the list the record
                                             continues on the next line
``position``            2, 52     2, 3       x, y, z (``position_unit``, default cm)
``euler``               4, 54     4, 5       azimuth, elevation, roll, degrees
``direction_cosines``   5, 6, 7   6          9 values: rows X, Y, Z of the attitude matrix
                                             (x, y, z components of the sensor axes)
``quaternion``          11, 61    7          q0 q1 q2 q3 = w, x, y, z
``timestamp``           --        8          milliseconds (``time_unit``)
``frame_count``         --        9          frame number
``stylus``              16, 66    10         switch state (read, not used)
======================  ========  =========  ======================================

Original (``Sxxx.xx``) and extended (``Sx.xxxxxESxx``) precision are both read: numbers are
taken by pattern, so fields that touch (``-100.00-200.00``) still separate.

The position unit is whatever the logging software selected with the tracker's unit command
(FASTRAK ``u`` centimetres / ``U`` inches; LIBERTY and PATRIOT ``U0``/``U1``); the reader
defaults to centimetres, pass ``position_unit="in"`` for a log in inches. The LIBERTY and
PATRIOT item numbers above (2 position, 7 quaternion, 8 timestamp in ms, 10 stylus) agree
with what open drivers for these trackers request; their ASCII header is read leniently
(station in bytes 1-2; bytes 3 and 4 a letter or a space).

Orientation
-----------
Azimuth, elevation and roll are the Polhemus Euler angles: rotate by azimuth about z, then by
elevation about the new y, then by roll about the new x (intrinsic ZYX) in the source frame,
whose axes are x forward, y right, z down; hence the default ``axes="ARI"`` (source x
anterior, y right, z inferior) for a source mounted in its standard orientation with the
subject facing its +x. The quaternion and the direction cosines describe the same
sensor-to-source rotation (FASTRAK manual, glossary "Quaternion").

Time
----
From the ``timestamp`` item if configured (ms); otherwise ``frame_count / rate_hz``;
otherwise ``record index / rate_hz`` per station. ``meta["time_source"]`` says which. The
nominal ``rate_hz`` defaults to 120 Hz divided by the number of stations for FASTRAK (it
multiplexes its receivers), 240 Hz for LIBERTY and 60 Hz for PATRIOT.

Stations are interleaved; frames are aligned on ``frame_count`` where present, else on the
station's record index. A station missing from a frame is a dropout row (counted).
"""

from __future__ import annotations

import os
import re

import numpy as np

from ..errors import InputError, ReaderError
from ..geometry.quaternion import matrix_to_quat, quat_from_euler
from ._text import check_options, drop_cut_line, read_text
from .recording import POSITION_UNITS, TIME_UNITS, Recording, build_samples, unit_factor

__all__ = ["read_polhemus"]

OPTIONS = {"model", "items", "sensors", "axes", "position_unit", "time_unit", "rate_hz"}
MODELS = {"fastrak": 120.0, "liberty": 240.0, "patriot": 60.0}
ITEM_WIDTH = {
    "space": 0,
    "crlf": 0,
    "position": 3,
    "euler": 3,
    "direction_cosines": 9,
    "quaternion": 4,
    "timestamp": 1,
    "frame_count": 1,
    "stylus": 1,
}
FASTRAK_ONLY_MISSING = {"timestamp", "frame_count"}
_NUM = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def read_polhemus(
    path,
    model: str = "fastrak",
    items=("position", "euler"),
    sensors: dict | None = None,
    axes: str = "ARI",
    position_unit: str = "cm",
    time_unit: str = "ms",
    rate_hz: float | None = None,
    **unknown,
) -> Recording:
    """Read a Polhemus ASCII record log into canonical samples.

    Parameters
    ----------
    path : path-like
        Text file of ASCII data records, one record per line (see module docstring).
    model : {"fastrak", "liberty", "patriot"}
        Fixes the header layout and the default rate.
    items : list of str
        The station's output data list, in order (module docstring table).
    sensors : dict, optional
        Station number -> role, e.g. ``{1: "head"}``; only these stations are kept. Default:
        every station, named ``station<N>``.
    axes : str
        Source axis letters (default ``"ARI"``: x forward, y right, z down).
    position_unit : {"cm", "in", "mm", "m"}
        Unit of the position item (the ``U`` command setting).
    time_unit : {"ms", "s", "us"}
        Unit of the ``timestamp`` item.
    rate_hz : float, optional
        Nominal update rate per station (defaults in the module docstring).

    Returns
    -------
    Recording

    Raises
    ------
    InputError
        Unknown option, model, item or unit; a line that is not a data record of the
        configured layout (naming the line and what was expected).
    """
    path = os.fspath(path)
    check_options(unknown, OPTIONS, path)
    options = dict(
        model=model,
        items=list(items) if isinstance(items, (list, tuple)) else items,
        sensors=sensors,
        axes=axes,
        position_unit=position_unit,
        time_unit=time_unit,
        rate_hz=rate_hz,
    )
    options = {k: v for k, v in options.items() if v is not None}
    if not isinstance(model, str) or model.lower() not in MODELS:
        raise InputError(
            f"unknown Polhemus model {model!r}; expected one of {', '.join(MODELS)}",
            path=path,
            key="model",
        )
    model = model.lower()
    items = _check_items(items, model, path)
    unit_factor(position_unit, POSITION_UNITS, "position_unit", path)
    unit_factor(time_unit, TIME_UNITS, "time_unit", path)
    if rate_hz is not None:
        try:
            rate_hz = float(rate_hz)
        except (TypeError, ValueError):
            rate_hz = float("nan")
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise InputError(
                f"expected a positive number, got {options['rate_hz']!r}", path=path, key="rate_hz"
            )
    keep = _check_sensors(sensors, path)

    segments = _segments(items)
    text, cut = drop_cut_line(read_text(path), None)
    stations, values, errors = _parse_records(text, model, segments, path)
    if not stations:
        raise ReaderError("no data records found", path=path)

    # ------------------------------------------------------------- frames per station
    st_arr = np.asarray(stations)
    vals = np.asarray(values, dtype=float)
    layout = _layout(items)
    present = sorted(set(stations))
    if keep is not None:
        missing = [s for s in keep if s not in present]
        if missing:
            raise InputError(
                f"station {missing[0]} has no records; stations present: "
                f"{', '.join(map(str, present))}",
                path=path,
                key="sensors",
            )
    if "frame_count" in layout:
        key = vals[:, layout["frame_count"].start]
    else:
        key = np.zeros(len(st_arr))
        for s in present:
            m = st_arr == s
            key[m] = np.arange(m.sum())
    repeated = sum(int((st_arr == s).sum() - len(np.unique(key[st_arr == s]))) for s in present)
    if repeated:
        raise ReaderError(
            f"{repeated} records repeat a frame count already seen for their station", path=path
        )
    frames, frame_idx = np.unique(key, return_inverse=True)
    n = len(frames)

    def per_frame(col_slice, station):
        out = np.full((n, col_slice.stop - col_slice.start), np.nan)
        m = st_arr == station
        out[frame_idx[m]] = vals[m, col_slice]
        return out

    nominal = (
        rate_hz
        if rate_hz is not None
        else (MODELS[model] / len(present) if model == "fastrak" else MODELS[model])
    )
    if "timestamp" in layout:
        c = layout["timestamp"].start
        t = np.full(n, np.nan)
        # the lowest-numbered station present in a frame gives that frame's time
        for s in sorted(present, reverse=True):
            m = st_arr == s
            t[frame_idx[m]] = vals[m, c]
        tsrc, tunit = "timestamp", time_unit
    elif "frame_count" in layout:
        t = (frames - frames[0]) / nominal
        tsrc, tunit = "frame_count", "s"
    else:
        t = frames / nominal
        tsrc, tunit = "record_index", "s"

    names = {
        s: (keep[s] if keep is not None else f"station{s}")
        for s in present
        if keep is None or s in keep
    }
    arrays = {}
    for s, name in names.items():
        d = {"position": None, "quaternion": None}
        if "position" in layout:
            d["position"] = per_frame(layout["position"], s)
        if "quaternion" in layout:
            d["quaternion"] = per_frame(layout["quaternion"], s)
        elif "euler" in layout:
            d["quaternion"] = quat_from_euler("ZYX", per_frame(layout["euler"], s))
        elif "direction_cosines" in layout:
            d["quaternion"] = _dcm_to_quat(per_frame(layout["direction_cosines"], s))
        if d["position"] is None and d["quaternion"] is None:
            raise InputError("items hold neither position nor orientation", path=path, key="items")
        arrays[name] = d
    extra = {
        "model": model,
        "items": items,
        "time_source": tsrc,
        "stations": present,
        "stations_ignored": [s for s in present if s not in names],
        "records": len(stations),
        "records_with_error_code": errors,
    }
    return build_samples(
        path,
        t,
        arrays,
        reader="polhemus",
        options=options,
        time_unit=tunit,
        position_unit=position_unit,
        axes=axes,
        nominal_rate_hz=nominal,
        extra_meta=extra,
        truncated=cut,
    )


# --------------------------------------------------------------------------- helpers


def _check_items(items, model, path) -> list[str]:
    if isinstance(items, str) or not isinstance(items, (list, tuple)) or not items:
        raise InputError(
            f'expected a list of output items, e.g. ["position", "euler"], got {items!r}',
            path=path,
            key="items",
        )
    out = []
    for it in items:
        if not isinstance(it, str) or it.lower() not in ITEM_WIDTH:
            raise InputError(
                f"unknown output item {it!r}; expected one of {', '.join(ITEM_WIDTH)}",
                path=path,
                key="items",
            )
        it = it.lower()
        if model == "fastrak" and it in FASTRAK_ONLY_MISSING:
            raise InputError(
                f"FASTRAK records have no {it!r} item (LIBERTY and PATRIOT do)",
                path=path,
                key="items",
            )
        if it not in ("space", "crlf") and it in out:
            raise InputError(f"output item {it!r} listed twice", path=path, key="items")
        out.append(it)
    return out


def _check_sensors(sensors, path):
    if sensors is None:
        return None
    if not isinstance(sensors, dict) or not sensors:
        raise InputError(
            'expected a table of station number -> role, e.g. {1 = "head"}',
            path=path,
            key="sensors",
        )
    out = {}
    for k, v in sensors.items():
        try:
            s = int(str(k).strip().lower().removeprefix("station"))
        except ValueError:
            raise InputError(
                f"expected a station number, got {k!r}", path=path, key="sensors"
            ) from None
        if not isinstance(v, str) or not v:
            raise InputError(
                f"expected a role name for station {k!r}, got {v!r}", path=path, key=f"sensors.{k}"
            )
        out[s] = v
    return out


def _segments(items) -> list[int]:
    """Number of values on each physical line of one record (``crlf`` splits lines)."""
    segs = [0]
    for i, it in enumerate(items):
        if it == "crlf":
            if i != len(items) - 1:
                segs.append(0)
        else:
            segs[-1] += ITEM_WIDTH[it]
    return segs


def _layout(items) -> dict[str, slice]:
    out, k = {}, 0
    for it in items:
        w = ITEM_WIDTH[it]
        if w:
            out[it] = slice(k, k + w)
            k += w
    return out


def _header(line: str, model: str, ln: int, path):
    """Station number, error flag and the data part of a record's first line."""
    if model == "fastrak":
        if len(line) < 3 or line[0] != "0" or line[1] not in "123456789":
            raise ReaderError(
                f"expected a FASTRAK data record starting with '0', the station "
                f"digit and the error code (e.g. '01 '), got {line[:12]!r}",
                path=path,
                line=ln,
            )
        return int(line[1]), line[2] not in " \t", line[3:]
    head = line[:2]
    if (
        len(line) < 4
        or not (head.strip().isascii() and head.strip().isdigit())
        or not (1 <= int(head) <= 16)
        or not (line[2].isalpha() or line[2] == " ")
        or not (line[3].isalpha() or line[3] == " ")
    ):
        raise ReaderError(
            f"expected a {model.upper()} data record starting with the station "
            f"number (01-16), the command letter and the error indicator "
            f"(e.g. '01P '), got {line[:12]!r}",
            path=path,
            line=ln,
        )
    return int(head), line[3] != " ", line[4:]


def _numbers(s: str, want: int, ln: int, path, what: str) -> list[float]:
    nums = _NUM.findall(s)
    rest = _NUM.sub(" ", s).strip()
    if rest:
        raise ReaderError(
            f"unexpected text {rest[:20]!r} in a data record; expected {want} numbers ({what})",
            path=path,
            line=ln,
        )
    if len(nums) != want:
        raise ReaderError(f"expected {want} numbers ({what}), got {len(nums)}", path=path, line=ln)
    return [float(x) for x in nums]


#: a line holding something other than whitespace (the records; blank lines are skipped)
_NONBLANK = re.compile(r"^[^\S\n]*\S", re.M)
_NUM_ATOMIC = "(?>" + _NUM.pattern + ")"
#: the record header of each model: station digits, then the error-code character(s)
_HEADER_RE = {
    "fastrak": r"0([1-9])([^\n])",
    "other": r"([0-9][0-9]| [0-9]|[0-9] )[A-Za-z ]([A-Za-z ])",
}


def _parse_records_fast(text: str, model: str, want: int):
    """The records of a log whose every record is one line of the configured layout, parsed
    with one regular expression over the whole text; None when any non-blank line does not
    match it (then :func:`_parse_records` parses line by line and names the line).

    A line matches when it is the model's header followed by exactly ``want`` numbers, each
    what ``_NUM`` finds scanning from the left (an atomic group: the same split of touching
    fields), separated and followed only by whitespace: the lines the line-by-line parser
    accepts, with the same numbers."""
    head = _HEADER_RE["fastrak" if model == "fastrak" else "other"]
    line = re.compile(rf"^{head}((?:[^\S\n]*+{_NUM_ATOMIC}){{{want}}}[^\S\n]*+)$", re.M)
    recs = line.findall(text)
    if not recs or len(recs) != len(_NONBLANK.findall(text)):
        return None
    stations = [int(r[0]) for r in recs]
    if model != "fastrak" and not all(1 <= st <= 16 for st in stations):
        return None
    errors = (
        sum(1 for r in recs if r[1] not in " \t")
        if model == "fastrak"
        else sum(1 for r in recs if r[1] != " ")
    )
    nums = _NUM.findall("\n".join(r[2] for r in recs))
    if len(nums) != want * len(recs):
        return None
    values = np.array(list(map(float, nums)), dtype=float).reshape(len(recs), want)
    return stations, values, errors


_DIGIT0, _DOT, _SPACE, _MINUS, _PLUS = (ord(c) for c in "0. -+")


def _parse_fixed_width(text: str, want: int):
    """FASTRAK records in fixed columns (what the tracker writes: ``Sxxx.xx`` fields), parsed
    on a byte matrix; None unless every line has the layout of the first.

    The layout is read from the first record: each of the ``want`` fields ends where its
    number ends, its decimal point is in a fixed column. Every line must then have the same
    length, the header ``0``, a station digit and any error-code character, and in each
    field spaces, an optional sign, digits, the point and the same number of decimals (a
    field after the first starts with a space or a sign, so no two numbers touch). Such a
    line is one the line-by-line parser accepts, and its numbers are the same: a field's
    value is its digits as an integer divided by ``10^decimals``, the correctly rounded
    quotient of two exact doubles, which is what ``float`` gives for the decimal text."""
    raw = text.encode("utf-8")
    if len(raw) != len(text) or not raw:
        return None  # not ASCII
    if not raw.endswith(b"\n"):
        raw += b"\n"
    b = np.frombuffer(raw, np.uint8)
    ends = np.flatnonzero(b == 10)
    width = int(ends[0]) + 1
    if len(b) % width or not (np.diff(ends) == width).all() or ends[0] != width - 1:
        return None
    m = b.reshape(-1, width)
    first = raw[:width].decode("ascii").rstrip("\r\n")
    spans = [x.span() for x in _NUM.finditer(first, 3)]
    if len(spans) != want or any("e" in first[a:e].lower() for a, e in spans):
        return None
    if first[spans[-1][1] :].strip():
        return None
    digit = (m >= _DIGIT0) & (m <= _DIGIT0 + 9)
    if not ((m[:, 0] == _DIGIT0) & (m[:, 1] >= _DIGIT0 + 1) & (m[:, 1] <= _DIGIT0 + 9)).all():
        return None
    tail = m[:, spans[-1][1] : width - 1]
    if not ((tail == _SPACE) | (tail == 13)).all():
        return None
    values = np.empty((len(m), want))
    start = 3
    for k, (_, end) in enumerate(spans):
        dot = first.find(".", start, end)
        if dot < 0 or dot == end - 1:
            return None
        f = m[:, start:end]
        lead = f[:, : dot - start]  # spaces, sign, integer digits
        if not (m[:, dot] == _DOT).all() or not digit[:, dot + 1 : end].all():
            return None
        if not digit[:, dot - 1].all():
            return None
        nonspace = lead != _SPACE
        # spaces only before the first other character, then a sign or digits
        if lead.shape[1] > 1 and not (np.diff(nonspace.view(np.int8), axis=1) >= 0).all():
            return None
        sign = (lead == _MINUS) | (lead == _PLUS)
        ok = digit[:, start:dot] | ~nonspace | sign
        if not ok.all():
            return None
        # a sign only right before the first digit, at most one
        if (sign[:, 1:] & nonspace[:, :-1]).any():
            return None
        if k > 0 and digit[:, start].any():
            return None  # would touch the previous number
        dig = np.where(digit[:, start:end], m[:, start:end] - _DIGIT0, 0).astype(np.int64)
        dig = np.delete(dig, dot - start, axis=1)
        if dig.shape[1] > 15:
            return None
        weights = 10 ** np.arange(dig.shape[1] - 1, -1, -1, dtype=np.int64)
        mag = (dig @ weights).astype(float) / float(10 ** (end - dot - 1))
        values[:, k] = np.where(sign.any(axis=1) & (lead == _MINUS).any(axis=1), -mag, mag)
        start = end
    stations = (m[:, 1] - _DIGIT0).astype(int).tolist()
    errors = int((~np.isin(m[:, 2], [_SPACE, 9])).sum())
    return stations, values, errors


def _parse_records(text: str, model: str, segments: list[int], path):
    if len(segments) == 1 and segments[0] > 0:
        fast = _parse_fixed_width(text, segments[0]) if model == "fastrak" else None
        if fast is None:
            fast = _parse_records_fast(text, model, segments[0])
        if fast is not None:
            return fast
    return _parse_lines(text, model, segments, path)


def _parse_lines(text: str, model: str, segments: list[int], path):
    """Records line by line: any layout, and the error names the offending line."""
    stations, values, errors = [], [], 0
    lines = [(i + 1, s.rstrip("\r")) for i, s in enumerate(text.split("\n"))]
    lines = [(i, s) for i, s in lines if s.strip()]
    per = len(segments)
    if len(lines) % per:
        ln = lines[-(len(lines) % per)][0]
        raise ReaderError(f"truncated record: each record spans {per} lines", path=path, line=ln)
    what = f"{sum(segments)} values per record"
    for r in range(0, len(lines), per):
        ln, first = lines[r]
        st, err, rest = _header(first, model, ln, path)
        vals = _numbers(rest, segments[0], ln, path, what)
        for k in range(1, per):
            ln2, cont = lines[r + k]
            vals += _numbers(cont, segments[k], ln2, path, what)
        stations.append(st)
        values.append(vals)
        errors += bool(err)
    return stations, values, errors


def _dcm_to_quat(rows: np.ndarray) -> np.ndarray:
    """Nine direction cosines (rows X, Y, Z of the attitude matrix) to quaternions."""
    q = np.full((len(rows), 4), np.nan)
    ok = np.isfinite(rows).all(axis=1)
    if ok.any():
        m = rows[ok].reshape(-1, 3, 3)
        u, _, vt = np.linalg.svd(m)  # nearest rotation to the printed matrix
        r = u @ vt
        r[np.linalg.det(r) < 0] *= -1.0
        q[ok] = matrix_to_quat(r)
    return q
