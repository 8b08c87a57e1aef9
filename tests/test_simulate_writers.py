"""Writers: layout of the real files in ../shared/data, and write -> pipeline.read round trips.

The expected values are the poses given to the writer; the tolerance is the format's
quantisation (half a unit of the last decimal written), a hand calculation per format.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from conftest import shared_file
from hypothesis import given, settings
from hypothesis import strategies as st

import pipeline as bs
from pipeline.geometry.quaternion import quat_angle_between
from pipeline.simulate import writers


def _poses(n=240, seed=0, nan_rows=()):
    rng = np.random.default_rng(seed)
    pos = np.array([0.1, 0.2, 1.6]) + 0.02 * np.cumsum(rng.standard_normal((n, 3)), 0) / 10
    rv = 0.2 * rng.standard_normal((n, 3))
    from scipy.spatial.transform import Rotation

    q = Rotation.from_rotvec(rv).as_quat()[:, [3, 0, 1, 2]]
    pos[list(nan_rows)] = np.nan
    q[list(nan_rows)] = np.nan
    return pos, q


def _angle_deg(a, b):
    return np.degrees(quat_angle_between(a, b))


@pytest.mark.parametrize("axes", ["ARI", "RAS", "PLS"])
def test_polhemus_round_trip(tmp_path, axes):
    pos, q = _poses()
    origin = (0.0, -0.4, 1.8)
    p = tmp_path / "t.txt"
    writers.write_polhemus(
        p,
        {1: {"position": pos, "quat": q}},
        axes=axes,
        position_unit="cm",
        items=["position", "euler"],
        origin_m=origin,
    )
    rec = bs.read(
        p,
        format="polhemus",
        items=["position", "euler"],
        axes=axes,
        position_unit="cm",
        sensors={1: "head"},
        rate_hz=120.0,
    )
    s = rec.samples
    # Sxxx.xx in cm: quantised to 0.01 cm -> |error| <= 0.005 cm = 5e-5 m
    got = s[["x_m", "y_m", "z_m"]].to_numpy() + np.asarray(origin)
    assert np.abs(got - pos).max() <= 5e-5 + 1e-12
    # angles quantised to 0.01 deg: rotation error <= sqrt(3) * 0.005 deg
    assert _angle_deg(s[["qw", "qx", "qy", "qz"]].to_numpy(), q).max() <= np.sqrt(3) * 0.005 + 1e-9
    np.testing.assert_allclose(s["t_s"].to_numpy(), np.arange(len(pos)) / 120.0, atol=1e-12)


def test_polhemus_record_layout(tmp_path):
    # FASTRAK manual rev. G p. 59: "0", station, error code, then 3(Sxxx.xx) 3(Sxxx.xx), CR LF
    pos = np.array([[0.1234, -0.05678, 0.20012]])
    q = np.array([[1.0, 0.0, 0.0, 0.0]])
    p = tmp_path / "r.txt"
    writers.write_polhemus(p, {2: {"position": pos, "quat": q}}, axes="RAS")
    raw = p.read_bytes()
    assert raw == b"02   12.34  -5.68  20.01   0.00   0.00   0.00\r\n"


def test_polhemus_quaternion_item(tmp_path):
    pos, q = _poses(60, seed=2)
    p = tmp_path / "q.txt"
    writers.write_polhemus(
        p,
        {1: {"position": pos, "quat": q}, 2: {"position": pos + 0.1, "quat": q}},
        items=["position", "quaternion"],
    )
    rec = bs.read(p, format="polhemus", items=["position", "quaternion"], sensors={1: "a", 2: "b"})
    b = rec.samples[rec.samples.sensor == "b"]
    assert np.abs(b[["x_m", "y_m", "z_m"]].to_numpy() - (pos + 0.1)).max() <= 5e-5 + 1e-12
    # Sx.xxxx: 4 decimals per component -> angle error below 2 * 4 * 5e-5 rad
    assert np.radians(_angle_deg(b[["qw", "qx", "qy", "qz"]].to_numpy(), q)).max() < 4e-4


def test_motive_round_trip_with_lost_frames(tmp_path):
    lost = (5, 6, 7, 100)
    pos, q = _poses(300, seed=1, nan_rows=lost)
    p = tmp_path / "take.csv"
    writers.write_motive(
        p, {"HMD": {"position": pos, "quat": q, "id": 1}}, rate_hz=120.0, axes="RSP"
    )
    rec = bs.read(p, format="motive", sensors={"HMD": "head"})
    assert rec.counts.dropouts == len(lost)
    keep = np.setdiff1d(np.arange(300), lost)
    s = rec.samples
    np.testing.assert_allclose(s["t_s"].to_numpy(), keep / 120.0, atol=5e-7)
    # 6 decimals in metres: |error| <= 5e-7 m
    assert np.abs(s[["x_m", "y_m", "z_m"]].to_numpy() - pos[keep]).max() <= 5e-7 + 1e-12
    assert _angle_deg(s[["qw", "qx", "qy", "qz"]].to_numpy(), q[keep]).max() < 1e-3


def test_motive_header_layout(tmp_path):
    pos, q = _poses(3)
    p = tmp_path / "take.csv"
    writers.write_motive(p, {"Head": {"position": pos, "quat": q, "id": 7}}, rate_hz=120.0)
    lines = p.read_text().splitlines()
    # Motive 1.2x rigid-body export (docs.optitrack.com "Data Export: CSV")
    assert lines[0].startswith("Format Version,1.23,Take Name,")
    assert "Export Frame Rate,120.000000" in lines[0] and "Length Units,Meters" in lines[0]
    assert lines[1] == ""
    assert lines[2].split(",")[:3] == ["", "Type", "Rigid Body"]
    assert lines[3].split(",")[:3] == ["", "Name", "Head"]
    assert lines[4].split(",")[:3] == ["", "ID", "7"]
    assert lines[5].split(",")[2:] == ["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"]
    assert lines[6] == "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,"
    assert len(lines) == 7 + 3


def test_motive_metadata_style_matches_real_export(shared):
    # the real Motive export (a device export) starts with the same key,value metadata
    real = shared_file("code_descriptors_postural_control/test.csv").read_text().splitlines()
    assert real[0].startswith("Format Version,")


def test_vicon_layout_matches_real_export(tmp_path, shared):
    real = shared_file("pyomeca/tests/data/markers.csv").read_text().splitlines()
    pos, q = _poses(50)
    mk = writers.head_markers(pos, q)
    p = tmp_path / "trial.csv"
    writers.write_vicon(p, mk, rate_hz=100.0, subject="sub01")
    ours = p.read_text().splitlines()
    for i in range(5):
        r, o = real[i].split(","), ours[i].split(",")
        # same cells in the label columns, every row padded to 2 + 3 * markers
        assert o[:2] == r[:2] if i != 1 else o[0] == r[0] == "100"
        assert len(o) == 2 + 3 * len(mk)
    assert ours[2].split(",")[2] == "sub01:LFHD" and ":" in real[2].split(",")[2]
    assert set(ours[4].split(",")[2:]) == {"mm"} and set(real[4].split(",")[2:]) == {"mm"}
    assert ours[5].split(",")[:2] == ["1", "0"] and real[5].split(",")[:2] == ["1", "0"]


def test_vicon_round_trip(tmp_path):
    pos, q = _poses(80, nan_rows=(3,))
    mk = writers.head_markers(pos, q)
    p = tmp_path / "trial.csv"
    writers.write_vicon(p, mk, rate_hz=100.0, subject="s")
    rec = bs.read(p, format="vicon")
    for name, v in mk.items():
        s = rec.samples[rec.samples.sensor == name]
        keep = ~np.isnan(v).any(1)
        got = s[["x_m", "y_m", "z_m"]].to_numpy()
        # 6 significant digits of mm values up to ~2000 mm: relative error <= 5e-6
        np.testing.assert_allclose(got, v[keep], rtol=5e-6, atol=1e-6)


def test_c3d_round_trip_and_determinism(tmp_path, shared):
    pos, q = _poses(60)
    mk = writers.head_markers(pos, q)
    a, b = tmp_path / "a.c3d", tmp_path / "b.c3d"
    writers.write_c3d(a, mk, rate_hz=50.0)
    writers.write_c3d(b, mk, rate_hz=50.0)
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    rec = bs.read(a, format="c3d")
    for name, v in mk.items():
        s = rec.samples[rec.samples.sensor == name]
        np.testing.assert_allclose(s[["x_m", "y_m", "z_m"]].to_numpy(), v, atol=1e-6)
    # the real Motive C3D has the same POINT parameters
    import ezc3d

    real = ezc3d.c3d(str(shared_file("kineticstoolkit/data/kinematics_tennis_serve.c3d")))
    ours = ezc3d.c3d(str(a))
    for k in ("RATE", "LABELS", "UNITS"):
        assert k in real["parameters"]["POINT"] and k in ours["parameters"]["POINT"]
    assert ours["parameters"]["POINT"]["RATE"]["value"][0] == 50.0


def test_bids_round_trip(tmp_path):
    pos, q = _poses(90, nan_rows=(10,))
    t = np.arange(90) / 100.0 + 0.0003
    p = tmp_path / "sub-01_task-EyesOpen_tracksys-sim_motion.tsv"
    writers.write_bids(
        p,
        {"head": {"position": pos, "quat": q, "t_s": t}},
        rate_hz=100.0,
        task="EyesOpen",
        axes="RAS",
    )
    assert (tmp_path / "sub-01_task-EyesOpen_tracksys-sim_channels.tsv").exists()
    # the frame is given in BIDS letters in channels.json (RAS = right, forward, up: "RFU")
    import json

    ch = json.loads((tmp_path / "sub-01_task-EyesOpen_tracksys-sim_channels.json").read_text())
    assert ch["reference_frame"]["Levels"]["global"]["SpatialAxes"] == "RFU"
    rec = bs.read(p, format="bids")
    keep = np.setdiff1d(np.arange(90), [10])
    s = rec.samples
    assert rec.counts.dropouts == 1
    np.testing.assert_allclose(s[["x_m", "y_m", "z_m"]].to_numpy(), pos[keep], atol=5e-7)
    assert _angle_deg(s[["qw", "qx", "qy", "qz"]].to_numpy(), q[keep]).max() < 1e-3
    np.testing.assert_allclose(s["t_s"].to_numpy(), t[keep] - t[0], atol=1e-6)


def test_table_round_trip(tmp_path):
    pos, q = _poses(50)
    t = np.arange(50) / 60.0
    p = tmp_path / "t.csv"
    writers.write_table(p, t, pos, q)
    rec = bs.read(
        p,
        format="table",
        columns={
            "t": "t_s",
            "x": "x_m",
            "y": "y_m",
            "z": "z_m",
            "qw": "qw",
            "qx": "qx",
            "qy": "qy",
            "qz": "qz",
        },
    )
    np.testing.assert_allclose(rec.samples[["x_m", "y_m", "z_m"]].to_numpy(), pos, atol=5e-7)


@settings(max_examples=60, deadline=None)
@given(
    axes=st.sampled_from(["ARI", "RSP", "RAS", "LPS", "SRA", "PIR"]), seed=st.integers(0, 10_000)
)
def test_to_source_frame_inverts_the_reader_mapping(axes, seed):
    from pipeline.geometry.frames import remap_positions, remap_quaternions

    pos, q = _poses(5, seed=seed)
    p_src, q_src = writers.to_source_frame(pos, q, axes)
    np.testing.assert_allclose(remap_positions(p_src, axes), pos, atol=1e-12)
    back = remap_quaternions(q_src, axes)
    assert _angle_deg(back, q).max() < 1e-6


_NUMTEXT_FORMATS = ["%.6f", "%7.2f", "%7.4f", "%d", "%5d", "%.0f", "%.3f", "%12.3f", "%f"]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(min_value=-1e9, max_value=1e9) | st.just(float("nan")),
            # exact ties of the last decimal (k / 128 is exact in binary): printf rounds
            # them half to even
            st.integers(-(10**6), 10**6).map(lambda k: k / 128.0),
            st.sampled_from([0.0, -0.0, 5e-7, -5e-7, 0.0078125, 9.995, 999999.9999995]),
        ),
        min_size=1,
        max_size=60,
    ),
    st.lists(st.sampled_from(_NUMTEXT_FORMATS), min_size=1, max_size=4),
    st.sampled_from(["", "n/a"]),
)
def test_numeric_text_equals_printf(values, fmts, nan):
    """The numpy formatter against Python's ``%`` (C printf semantics), cell by cell."""
    from pipeline.simulate import _numtext

    m = len(fmts)
    v = np.array((values * m)[: (len(values) // m or 1) * m], float).reshape(-1, m)
    mat = _numtext.format_rows(v, fmts, ",", "\r\n", nan=nan, lead="01 ")
    ref = "".join(
        "01 " + ",".join(nan if x != x else f % x for f, x in zip(fmts, row)) + "\r\n"
        for row in v.tolist()
    )
    assert mat is not None
    assert _numtext.matrix_bytes(mat).decode("ascii") == ref


def test_numeric_text_declines_what_it_does_not_reproduce():
    from pipeline.simulate import _numtext

    assert _numtext.format_rows(np.ones((2, 1)), ["%.6g"], ",", "\n") is None
    assert _numtext.format_rows(np.array([[np.inf]]), ["%.6f"], ",", "\n") is None
    assert _numtext.format_rows(np.array([[1e300]]), ["%.6f"], ",", "\n") is None


def test_to_source_frame_quaternions_are_the_two_hamilton_products_to_the_bit():
    """The writers' source-frame quaternions, a component at a time with m' computed once per
    axes string, against the earlier ``m'^* ⊗ q ⊗ m'`` through quat_multiply and SciPy's
    matrix_to_quat of ``det(M) M`` (the reference), for proper and improper axes, with NaN
    rows, zeros of both signs and non-unit quaternions."""
    from pipeline.geometry.frames import axes_matrix
    from pipeline.geometry.quaternion import matrix_to_quat, quat_conjugate, quat_multiply
    from pipeline.simulate.writers import to_source_frame

    rng = np.random.default_rng(11)
    q = rng.normal(size=(500, 4))
    q[3] = np.nan
    q[4, 1] = np.nan
    q[5] = [0.0, -0.0, 0.0, -0.0]
    q[6, 2:] = -0.0
    p = rng.normal(size=(500, 3))
    for axes in ("RSP", "RAS", "ARI", "LPS", "SRA", "LPI"):
        m = axes_matrix(axes)
        qm = matrix_to_quat(m * np.linalg.det(m))
        ref = quat_multiply(quat_multiply(quat_conjugate(qm), q), qm)
        p_src, q_src = to_source_frame(p, q, axes)
        assert q_src.tobytes() == ref.tobytes(), axes
        assert p_src.tobytes() == (p @ m).tobytes(), axes
        assert not np.array_equal(q_src[7:], q[7:]) or axes in ("RAS", "LPI")


def test_lost_rows_a_column_at_a_time_equal_numpy_any():
    """The lost-row mask of the writers (a column at a time) against numpy's reduction over
    each row: random NaN cells, a row lost in both arrays, none lost."""
    rng = np.random.default_rng(4)
    p = rng.normal(size=(500, 3))
    q = rng.normal(size=(500, 4))
    p[rng.random(p.shape) < 0.02] = np.nan
    q[rng.random(q.shape) < 0.02] = np.nan
    p[7], q[7] = np.nan, np.nan
    ref = np.isnan(p).any(axis=1) | np.isnan(q).any(axis=1)
    got = writers._lost(p, q)
    np.testing.assert_array_equal(got, ref)
    assert got[7] and 0 < got.sum() < 500
    assert not writers._lost(np.ones((3, 3))).any()


@pytest.mark.parametrize(
    "fmts,nan",
    [(["%d", "%.6f", "%.6f"], ""), (["%.6f", "%7.2f", "%.6f"], "n/a"), (["%.6g"] * 3, "")],
)
def test_rows_as_bytes_equal_the_text_encoded(fmts, nan):
    """The Motive body written as bytes (the numpy formatter's, or the Python path's for a
    format it declines) equals the text of ``_format_rows`` encoded; lost rows and no rows."""
    rng = np.random.default_rng(2)
    v = rng.normal(size=(50, 3)) * [100.0, 1.0, 0.001]
    v[5] = np.nan
    v[9, 1] = np.nan
    for arr in (v, v[:0]):
        got = writers._format_rows_bytes(arr, fmts, ",", "\r\n", nan=nan)
        assert got == writers._format_rows(arr, fmts, ",", "\r\n", nan=nan).encode("utf-8")
    # hand check of one row: %d truncates, %.6f rounds to 6 decimals
    one = writers._format_rows_bytes(np.array([[2.9, -0.0000004, 1.5]]), fmts, ",", "\r\n")
    if fmts[0] == "%d":
        assert one == b"2,-0.000000,1.500000\r\n"


def test_repeated_columns_remembered_give_the_text_of_printf():
    """Columns marked as repeating (cells remembered by content) give the same rows as
    Python's ``%``, on the first call and on later calls that share them, with NaN, -0.0 and
    a width in the remembered columns; a column of one value and NaN (the value's cell
    reused), also 0.0 mixed with -0.0 (two values); more distinct columns than the memo
    holds."""
    from pipeline.simulate import _numtext

    rng = np.random.default_rng(9)
    fmts = ["%d", "%8.3f", "%.6f", "%.6f", "%9.4f", "%.6f"]
    base = np.column_stack([np.arange(40.0), np.arange(40) / 7.0 - 2.0])
    base[3, 1], base[4, 1] = np.nan, -0.0
    for k in range(_numtext._REPEAT_MEMO_SIZE + 4):
        const = np.full((40, 2), [0.0002, 0.0])
        const[rng.random((40, 2)) < 0.2] = np.nan
        const[5, 1] = -0.0 if k % 2 else 0.0
        v = np.column_stack([base + (k // 2), rng.normal(size=(40, 2)) * 10 ** (k % 5), const])
        v[k % 40, 3] = np.nan
        for nan in ("", "n/a"):
            ref = "".join(
                ",".join(nan if x != x else f % x for f, x in zip(fmts, row)) + "\r\n"
                for row in v.tolist()
            )
            mat = _numtext.format_rows(v, fmts, ",", "\r\n", nan=nan, repeat=(0, 1, 4, 5))
            assert mat is not None
            assert _numtext.matrix_bytes(mat).decode("ascii") == ref
    assert len(_numtext._REPEAT_MEMO) <= _numtext._REPEAT_MEMO_SIZE
