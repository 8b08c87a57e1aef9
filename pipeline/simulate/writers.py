"""Writers for the raw formats the readers know, in the manufacturers' layouts.

Every writer takes world-frame (RAS, metres) poses, maps them into the format's source axes
(``v_src = M^T v_world``, ``R_src = M'^T R_world M'`` with ``M`` from
:func:`pipeline.geometry.frames.axes_matrix`, the inverse of what ``build_samples`` does on
reading), converts units, formats numbers with the format's decimals (the quantisation real
files have) and writes the file atomically through :mod:`pipeline.store`. No clock time is
written: the same inputs give the same bytes.

=================  ========================================================================
format             layout written
=================  ========================================================================
polhemus           FASTRAK ASCII system data records (FASTRAK manual rev. G, "System Data
                   Record: ASCII Format"): ``0``, station number, error code (space), then the
                   output list items: position ``3(Sxxx.xx)``, Euler azimuth-elevation-roll
                   ``3(Sxxx.xx)`` degrees, quaternion ``4(Sx.xxxx)``; CR LF; one record per
                   station per frame, no timestamp (the rate is fixed by the hardware).
motive             OptiTrack Motive CSV export, Format Version 1.23, rigid bodies: metadata
                   line, blank line, ``,Type`` / ``,Name`` / ``,ID`` rows, ``,,Rotation...``
                   row, ``Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,`` then frames; quaternion x y z
                   w; lost frames have empty fields; 6 decimals.
vicon              Vicon Nexus "Trajectories" CSV: section name, rate, marker names with the
                   subject prefix, ``Frame,Sub Frame,X,Y,Z,...``, units row (mm), frames from
                   1, 6 significant digits, gaps empty; every row padded to the same width.
c3d                C3D through ezc3d: POINT markers in mm, POINT:RATE, labels.
bids               BIDS-Motion: ``*_motion.tsv`` (no header), ``*_channels.tsv`` and
                   ``*_motion.json`` sidecars; positions in m, orientation quat_x..quat_w.
table              plain CSV with a header ``t_s,x_m,y_m,z_m,qw,qx,qy,qz``.
=================  ========================================================================
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np

from ..geometry.frames import axes_matrix
from ..geometry.quaternion import (
    hamilton_components,
    matrix_to_quat,
    quat_rotate,
    quat_to_rotation,
)
from ..ingest.recording import POSITION_UNITS
from ..store import atomic_write_bytes, atomic_write_text
from . import _numtext

__all__ = [
    "to_source_frame",
    "write_polhemus",
    "write_motive",
    "write_vicon",
    "write_c3d",
    "write_bids",
    "write_table",
    "head_markers",
    "HEAD_MARKERS",
]

#: head marker positions in the head frame (RAS, m) for marker-based formats (Vicon, C3D):
#: the Plug-in Gait head markers, roughly at the temples front and back
HEAD_MARKERS = {
    "LFHD": (-0.075, 0.060, 0.060),
    "RFHD": (0.075, 0.060, 0.060),
    "LBHD": (-0.070, -0.080, 0.070),
    "RBHD": (0.070, -0.080, 0.070),
}


def to_source_frame(pos_m: np.ndarray | None, quat: np.ndarray | None, axes: str):
    """World (RAS) positions / sensor-to-world quaternions into a source frame ``axes``.

    Inverse of ``remap_positions`` / ``remap_quaternions``: ``p_src = M^T p`` and
    ``q_src = m'^* ⊗ q ⊗ m'`` with ``m'`` the quaternion of ``M' = det(M) M``.
    """
    m, qm = _source_terms(axes) if isinstance(axes, str) else _source_terms.__wrapped__(axes)
    p = None if pos_m is None else np.asarray(pos_m, float) @ m
    q = None
    if quat is not None:
        q = _conjugated(np.asarray(quat, float), qm)
    return p, q


@functools.lru_cache(maxsize=16)
def _source_terms(axes: str) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """``(M, m')`` of source axes ``axes``, once per axes string (every file of a study has
    the same): ``M`` from :func:`axes_matrix` (read-only) and the quaternion ``m'`` of
    ``det(M) M`` as four floats."""
    m = axes_matrix(axes)
    m.flags.writeable = False
    qm = matrix_to_quat(m * np.linalg.det(m))
    return m, (float(qm[0]), float(qm[1]), float(qm[2]), float(qm[3]))


def _conjugated(q: np.ndarray, qm: tuple) -> np.ndarray:
    """``m'^* ⊗ q ⊗ m'`` of ``(N, 4)`` quaternions, a component at a time: the products and
    sums of two :func:`quat_multiply` calls, in their order, without their ``(N, 4)`` stacks
    (the same bits)."""
    b = (q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    a = (qm[0] * 1.0, qm[1] * -1.0, qm[2] * -1.0, qm[3] * -1.0)  # m'^*, as quat_conjugate gives it
    return np.stack(hamilton_components(hamilton_components(a, b), qm), axis=-1)


def _lost(*arrays: np.ndarray) -> np.ndarray:
    """Rows of ``(N, k)`` arrays with a NaN in any of them, a column at a time (the rows of
    ``np.isnan(a).any(axis=1)`` ORed, without the reduction over each short row)."""
    lost = np.zeros(len(arrays[0]), bool)
    for a in arrays:
        for j in range(a.shape[1]):
            lost |= np.isnan(a[:, j])
    return lost


def head_markers(pos_m: np.ndarray, quat: np.ndarray, markers: dict | None = None) -> dict:
    """World positions (N, 3) of markers fixed in the head frame: ``p + R(q) m``."""
    markers = HEAD_MARKERS if markers is None else markers
    return {
        name: pos_m + quat_rotate(quat, np.broadcast_to(np.asarray(off, float), pos_m.shape))
        for name, off in markers.items()
    }


def _format_rows_bytes(
    values: np.ndarray, fmts: list[str], sep: str, eol: str, nan: str = "", repeat=()
) -> bytes:
    """:func:`_format_rows` encoded as UTF-8 (what :func:`atomic_write_text` writes), without
    decoding and encoding again the text the numpy formatter gives as bytes. ``repeat``:
    columns that recur from file to file (see :func:`_numtext.format_rows`)."""
    v = np.asarray(values, float)
    if len(v):
        mat = _numtext.format_rows(v, fmts, sep, eol, nan=nan, repeat=repeat)
        if mat is not None:
            return _numtext.matrix_bytes(mat)
    return _format_rows(v, fmts, sep, eol, nan=nan).encode("utf-8")


def _format_rows(
    values: np.ndarray, fmts: list[str], sep: str, eol: str, prefix=None, nan: str = ""
) -> str:
    """Lines ``prefix[i] + sep.join(fmt % v)`` for a 2-D float array, one ``%`` per row.

    Rows holding a NaN are formatted cell by cell with NaN written as ``nan`` (a lost sample).
    """
    v = np.asarray(values, float)
    if prefix is None and len(v):
        # the formats the writers use, on whole columns (same bytes as ``%``; see _numtext)
        mat = _numtext.format_rows(v, fmts, sep, eol, nan=nan)
        if mat is not None:
            return _numtext.matrix_bytes(mat).decode("ascii")
    row_fmt = sep.join(fmts)
    bad = np.isnan(v).any(axis=1)
    if prefix is None and not bad.any() and v.ndim == 2 and v.shape[1] == len(fmts):
        # one ``%`` per block of rows (a format string repeated per row): the same text as
        # one ``%`` per row, without a Python tuple and string per row
        k = max(1, 8192 // max(1, v.shape[1]))
        flat = v.ravel().tolist()
        width = v.shape[1]
        block = (row_fmt + eol) * k
        parts = []
        for a in range(0, len(v), k):
            b = min(a + k, len(v))
            fmt = block if b - a == k else (row_fmt + eol) * (b - a)
            parts.append(fmt % tuple(flat[a * width : b * width]))
        return "".join(parts) if parts else eol
    rows = v.tolist()
    out = (
        [row_fmt % tuple(r) for r in rows]
        if not bad.any()
        else [
            sep.join(nan if x != x else f % x for f, x in zip(fmts, r)) if b else row_fmt % tuple(r)
            for r, b in zip(rows, bad.tolist())
        ]
    )
    if prefix is not None:
        out = [p + o for p, o in zip(prefix, out)]
    return eol.join(out) + eol


# --------------------------------------------------------------------------- Polhemus
POLHEMUS_ITEMS = {"position": 3, "euler": 3, "quaternion": 4}


def write_polhemus(
    path,
    stations: dict,
    *,
    axes: str = "ARI",
    position_unit: str = "cm",
    items=("position", "euler"),
    origin_m=(0.0, 0.0, 0.0),
) -> None:
    """FASTRAK ASCII records, one per station and frame.

    Parameters
    ----------
    stations : ``station number (1-4) -> {"position": (N, 3) m world, "quat": (N, 4)}``;
        all stations have N frames. NaN samples (lost) are written as all-zero records, which
        the readers count as dropouts.
    axes : the source (transmitter) frame letters; FASTRAK's default frame is x forward,
        y right, z down when the transmitter is mounted facing the subject's forward
        direction: ``"ARI"``.
    items : output list, in order (``position``, ``euler``, ``quaternion``).
    origin_m : the transmitter's position in the world (RAS, m): positions are reported
        relative to it, as a magnetic tracker does.

    Notes
    -----
    Record: ``"0" + station + " "`` (error code: none) + items; ``Sxxx.xx`` is a sign and a
    6-character fixed-point number with 2 decimals, ``Sx.xxxx`` one with 4 decimals
    (FASTRAK manual rev. G, p. 59), so the position is quantised to 0.01 ``position_unit``
    and angles to 0.01 deg. Euler angles are azimuth, elevation, roll:
    ``R = Rz(az) Ry(el) Rx(roll)`` in the source frame.
    """
    for it in items:
        if it not in POLHEMUS_ITEMS:
            from ..errors import InputError

            raise InputError(
                f"unknown Polhemus output item {it!r}; expected one of {', '.join(POLHEMUS_ITEMS)}",
                key="items",
            )
    scale = 1.0 / POSITION_UNITS[position_unit]
    origin = np.asarray(origin_m, float)
    per_station = []
    for st in sorted(stations):
        d = stations[st]
        p_src, q_src = to_source_frame(np.asarray(d["position"], float) - origin, d["quat"], axes)
        lost = _lost(p_src, q_src)
        vals, fmts = [], []
        for it in items:
            if it == "position":
                vals.append(np.where(lost[:, None], 0.0, p_src * scale))
                fmts += ["%7.2f"] * 3
            elif it == "euler":
                qq = np.where(lost[:, None], [1.0, 0, 0, 0], q_src)
                e = quat_to_rotation(qq).as_euler("ZYX", degrees=True)
                vals.append(np.where(lost[:, None], 0.0, e))
                fmts += ["%7.2f"] * 3
            else:
                vals.append(np.where(lost[:, None], 0.0, q_src))
                fmts += ["%7.4f"] * 4
        v = np.concatenate(vals, axis=1)
        head = f"0{int(st)} "
        mat = _numtext.format_rows(v, fmts, "", "\r\n", lead=head) if len(v) else None
        if mat is None:
            txt = _format_rows(v, fmts, "", "\n", prefix=None)
            mat = [head + ln + "\r\n" for ln in txt.split("\n")[:-1]]
        per_station.append(mat)
    if all(isinstance(m, np.ndarray) for m in per_station):
        # one record per station per frame: the stations' rows interleaved frame by frame
        # (rows padded on the left with the filler byte to one width)
        w = max(m.shape[1] for m in per_station)
        stacked = np.stack([np.pad(m, ((0, 0), (w - m.shape[1], 0))) for m in per_station], 1)
        atomic_write_bytes(path, _numtext.matrix_bytes(stacked))
        return
    lines = [
        _numtext.matrix_bytes(m).decode("ascii").splitlines(keepends=True)
        if isinstance(m, np.ndarray)
        else m
        for m in per_station
    ]
    atomic_write_text(path, "".join(rec for frame in zip(*lines) for rec in frame) or "\r\n")


# --------------------------------------------------------------------------- Motive
def write_motive(
    path,
    bodies: dict,
    *,
    rate_hz: float,
    axes: str = "RSP",
    take_name: str = "Take",
    start_time: str = "2011-04-12 10.00.00.000 AM",
    marker_error_m: float = 0.0002,
) -> None:
    """Motive CSV (Format Version 1.23) with one rigid body per entry of ``bodies``.

    ``bodies``: ``name -> {"position": (N, 3) m world, "quat": (N, 4), "id": int}``. Motive's
    default frame is y up; with the subject facing -z and x to the right it is ``"RSP"``.
    Lost frames (NaN) are written with empty fields, as Motive does. ``Mean Marker Error``
    is a constant nominal value (not simulated).
    """
    names = list(bodies)
    n = len(next(iter(bodies.values()))["position"])
    meta = [
        "Format Version",
        "1.23",
        "Take Name",
        take_name,
        "Take Notes",
        "",
        "Capture Frame Rate",
        f"{rate_hz:.6f}",
        "Export Frame Rate",
        f"{rate_hz:.6f}",
        "Capture Start Time",
        start_time,
        "Capture Start Frame",
        "0",
        "Total Frames in Take",
        str(n),
        "Total Exported Frames",
        str(n),
        "Rotation Type",
        "Quaternion",
        "Length Units",
        "Meters",
        "Coordinate Space",
        "Global",
    ]
    ncol = 8 * len(names)
    typ = ["", "Type"] + ["Rigid Body"] * ncol
    nam = ["", "Name"] + [nm for nm in names for _ in range(8)]
    ids = ["", "ID"] + [
        str(bodies[nm].get("id", i + 1)) for i, nm in enumerate(names) for _ in range(8)
    ]
    comp = ["", ""] + (["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"]) * len(names)
    axs = ["Frame", "Time (Seconds)"] + (["X", "Y", "Z", "W", "X", "Y", "Z", ""]) * len(names)
    head = (
        "\r\n".join(
            [
                ",".join(meta),
                "",
                ",".join(typ),
                ",".join(nam),
                ",".join(ids),
                ",".join(comp),
                ",".join(axs),
            ]
        )
        + "\r\n"
    )
    frame = np.arange(n)
    # the table's columns as the rows of one block: the formatter reads each column, and
    # each run of columns sharing a format, without gathering copies
    block = np.empty((2 + 8 * len(names), n))
    block[0] = frame
    block[1] = frame / rate_hz
    fmts = ["%d", "%.6f"]
    for b, nm in enumerate(names):
        p_src, q_src = to_source_frame(bodies[nm]["position"], bodies[nm]["quat"], axes)
        lost = _lost(p_src, q_src)
        r = 2 + 8 * b
        for i, k in enumerate((1, 2, 3, 0)):  # quaternion x y z w
            block[r + i] = q_src[:, k]
        for i in range(3):
            block[r + 4 + i] = p_src[:, i]
        block[r + 7] = np.where(lost, np.nan, marker_error_m)
        fmts += ["%.6f"] * 8
    # the frame and time columns are the same in every export of a study's trials, the
    # marker error is one value where not lost
    repeat = (0, 1, *range(9, len(fmts), 8))
    body = _format_rows_bytes(block.T, fmts, ",", "\r\n", repeat=repeat)
    atomic_write_bytes(path, head.encode("utf-8") + body)


# --------------------------------------------------------------------------- Vicon
def write_vicon(
    path, markers: dict, *, rate_hz: float, subject: str = "sub", axes: str = "RAS"
) -> None:
    """Vicon Nexus Trajectories CSV of marker positions (mm, 6 significant digits).

    ``markers``: ``name -> (N, 3) m world``; names are written ``subject:name``. Frames start
    at 1, Sub Frame 0; gaps (NaN) are empty fields. Vicon's lab frame is z up; ``axes``
    names it (default ``"RAS"``: x right, y forward, z up).
    """
    names = list(markers)
    n = len(markers[names[0]])
    width = 2 + 3 * len(names)

    def pad(cells):
        return ",".join(cells + [""] * (width - len(cells)))

    rows = [
        pad(["Trajectories"]),
        pad([f"{rate_hz:g}"]),
        pad(["", ""] + [c for nm in names for c in (f"{subject}:{nm}", "", "")]),
        pad(["Frame", "Sub Frame"] + ["X", "Y", "Z"] * len(names)),
        pad(["", ""] + ["mm"] * (3 * len(names))),
    ]
    vals = [np.arange(1, n + 1)[:, None].astype(float), np.zeros((n, 1))]
    for nm in names:
        p_src, _ = to_source_frame(markers[nm], None, axes)
        vals.append(p_src * 1000.0)
    body = _format_rows(
        np.concatenate(vals, axis=1), ["%d", "%d"] + ["%.6g"] * (3 * len(names)), ",", "\n"
    )
    atomic_write_text(path, "\n".join(rows) + "\n" + body)


# --------------------------------------------------------------------------- C3D
def write_c3d(path, markers: dict, *, rate_hz: float, axes: str = "RAS") -> None:
    """C3D file (via ezc3d) with the markers as POINTs in mm; gaps are NaN (residual -1)."""
    import ezc3d

    names = list(markers)
    n = len(markers[names[0]])
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = names
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, len(names), n))
    for j, nm in enumerate(names):
        p_src, _ = to_source_frame(markers[nm], None, axes)
        pts[:3, j, :] = (p_src * 1000.0).T
    c3d["data"]["points"] = pts
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.c3d")
    try:
        c3d.write(str(tmp))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# --------------------------------------------------------------------------- BIDS
def write_bids(
    path,
    sensors: dict,
    *,
    rate_hz: float,
    task: str,
    tracksys: str = "tracker",
    axes: str = "RAS",
    manufacturer: str = "Simulated",
) -> None:
    """BIDS-Motion recording: ``path`` is the ``*_motion.tsv``; sidecars are written beside it.

    ``sensors``: ``tracked point -> {"position": (N, 3) m, "quat": (N, 4)}``. Columns per
    tracked point: ``<p>_x, <p>_y, <p>_z`` (POS, m), ``<p>_quat_x .. _quat_w`` (ORNT, n/a
    units), plus a ``latency`` column (LATENCY, s) holding the timestamps; the motion file has
    no header (BIDS-Motion, BEP029). ``n/a`` marks lost samples.
    """
    path = Path(path)
    if not path.name.endswith("_motion.tsv"):
        from ..errors import InputError

        raise InputError("a BIDS-Motion file name must end in _motion.tsv", path=path)
    stem = path.name[: -len("_motion.tsv")]
    chan_rows = []
    vals = []
    t = None
    for name, d in sensors.items():
        p_src, q_src = to_source_frame(d["position"], d["quat"], axes)
        t = d.get("t_s", t)
        for c in "xyz":
            chan_rows.append((f"{name}_{c}", c, "POS", name, "m", "global"))
        for c in ["x", "y", "z", "w"]:
            chan_rows.append((f"{name}_quat_{c}", f"quat_{c}", "ORNT", name, "n/a", "global"))
        vals += [p_src, q_src[:, [1, 2, 3, 0]]]
    n = len(vals[0])
    if t is None:
        t = np.arange(n) / rate_hz
    chan_rows.append(("latency", "n/a", "LATENCY", "n/a", "s", "n/a"))
    vals.append(np.asarray(t, float)[:, None])
    v = np.concatenate(vals, axis=1)
    atomic_write_text(path, _format_rows(v, ["%.6f"] * v.shape[1], "\t", "\n", nan="n/a"))
    ch = "name\tcomponent\ttype\ttracked_point\tunits\treference_frame\n" + "".join(
        "\t".join(r) + "\n" for r in chan_rows
    )
    atomic_write_text(path.with_name(stem + "_channels.tsv"), ch)
    # the frame lives in the reference_frame levels of channels.json, in BIDS letters
    # (F/B, L/R, U/D); quaternions carry no rotation order
    from ..ingest.bids import RAS_TO_BIDS

    frame = {
        "reference_frame": {
            "Description": "tracker frame",
            "Levels": {
                "global": {
                    "Description": f"tracker axes {axes.upper()} (R L A P S I letters)",
                    "SpatialAxes": "".join(RAS_TO_BIDS[c] for c in axes.upper()),
                    "RotationRule": "right-hand",
                    "RotationOrder": "n/a",
                }
            },
        }
    }
    atomic_write_text(
        path.with_name(stem + "_channels.json"), json.dumps(frame, sort_keys=True, indent=2) + "\n"
    )
    side = {
        "TaskName": task,
        "SamplingFrequency": float(rate_hz),
        "TrackingSystemName": tracksys,
        "Manufacturer": manufacturer,
        "MotionChannelCount": len(chan_rows),
        "POSChannelCount": 3 * len(sensors),
        "ORNTChannelCount": 4 * len(sensors),
        "LATENCYChannelCount": 1,
        "RecordingDuration": float(n / rate_hz),
    }
    atomic_write_text(
        path.with_name(stem + "_motion.json"), json.dumps(side, sort_keys=True, indent=2) + "\n"
    )


# --------------------------------------------------------------------------- table
def write_table(
    path, t_s: np.ndarray, position_m: np.ndarray, quat: np.ndarray, decimals: int = 6
) -> None:
    """Plain CSV ``t_s,x_m,y_m,z_m,qw,qx,qy,qz`` (world frame, metres); NaN written empty."""
    f = f"%.{int(decimals)}f"
    v = np.concatenate([np.asarray(t_s, float)[:, None], position_m, quat], axis=1)
    atomic_write_text(path, "t_s,x_m,y_m,z_m,qw,qx,qy,qz\n" + _format_rows(v, [f] * 8, ",", "\n"))
