"""Polhemus ASCII records: synthetic logs in the layouts of the FASTRAK and LIBERTY manuals,
with values checked by hand (unit and axis conversions, the meaning of azimuth and elevation)
and against SciPy for the Euler convention."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import pipeline as bs
from pipeline.errors import InputError, ReaderError
from pipeline.geometry.quaternion import quat_angle_between, quat_rotate


def fastrak_line(station, pos, aer, err=" "):
    """A FASTRAK record with the factory list 2,4,1 in original precision (Sxxx.xx)."""
    f = "".join(f"{v:7.2f}" for v in (*pos, *aer))
    return f"0{station}{err}{f}\n"


def test_fastrak_position_units_and_axes(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text(fastrak_line(1, (10, 20, -5), (0, 0, 0)) * 3)
    rec = bs.read(p, format="polhemus", sensors={1: "head"})
    s = rec.samples
    assert len(s) == 3 and list(s["sensor"].unique()) == ["head"]
    # ARI -> RAS by hand: x_R = y_src, y_A = x_src, z_S = -z_src; cm -> m
    np.testing.assert_allclose(s[["x_m", "y_m", "z_m"]].to_numpy()[0], [0.20, 0.10, 0.05])
    # 120 Hz / 1 station, record index / rate
    np.testing.assert_allclose(s["t_s"], [0, 1 / 120, 2 / 120])
    assert rec.meta["time_source"] == "record_index" and rec.meta["nominal_rate_hz"] == 120


def test_fastrak_azimuth_turns_right_elevation_up(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text(
        fastrak_line(1, (0, 0, 0.01), (90, 0, 0)) + fastrak_line(1, (0, 0, 0.01), (0, 30, 0))
    )
    q = bs.read(p, format="polhemus").samples[["qw", "qx", "qy", "qz"]].to_numpy()
    nose = np.array([0.0, 1.0, 0.0])  # sensor x (forward) in RAS letters
    # azimuth +90 deg about z-down: clockwise seen from above, the nose turns to the right
    np.testing.assert_allclose(quat_rotate(q[0], nose), [1, 0, 0], atol=1e-12)
    # elevation +30 deg about y-right: the nose rises: (0, cos 30, sin 30) by hand
    np.testing.assert_allclose(quat_rotate(q[1], nose), [0, np.cos(np.pi / 6), 0.5], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(-179, 179), st.floats(-89, 89), st.floats(-179, 179))
def test_euler_is_intrinsic_zyx_like_scipy(tmp_path_factory, az, el, ro):
    p = tmp_path_factory.mktemp("e") / "f.txt"
    p.write_text(fastrak_line(1, (1, 2, 3), (az, el, ro)))
    rec = bs.read(p, format="polhemus", axes="RAS")  # identity axes: source frame kept
    got = rec.samples[["qw", "qx", "qy", "qz"]].to_numpy()
    aer = [round(az, 2), round(el, 2), round(ro, 2)]  # what the 2-decimal record holds
    want = Rotation.from_euler("ZYX", aer, degrees=True).as_quat()[[3, 0, 1, 2]]
    assert quat_angle_between(got[0], want) < 1e-9


def test_fastrak_interleaved_stations_touching_fields(tmp_path):
    lines = []
    for k in range(4):
        lines.append(fastrak_line(1, (k, 0, 0), (0, 0, 0)))
        lines.append(fastrak_line(2, (-100.0, -200.0 - k, -300.0), (0, 0, 0)))
    p = tmp_path / "f.txt"
    p.write_text("".join(lines))
    assert "-100.00-200.00" in lines[1].replace(" ", "")  # fields touch
    rec = bs.read(p, format="polhemus", sensors={"1": "head", "2": "torso"})
    s = rec.samples
    torso = s[s["sensor"] == "torso"]
    assert len(torso) == 4
    np.testing.assert_allclose(torso["x_m"], -(200.0 + np.arange(4)) / 100)  # y_src -> x_R
    # two stations share the 120 Hz FASTRAK update: 60 Hz each
    assert rec.meta["nominal_rate_hz"] == 60
    np.testing.assert_allclose(torso["t_s"], np.arange(4) / 60)
    assert rec.counts.rows_read == 8


def test_liberty_timestamp_frame_count_quaternion_extended(tmp_path):
    rows = []
    for k in range(3):
        for st_ in (1, 2):
            q = Rotation.from_euler("z", 10 * k, degrees=True).as_quat()[[3, 0, 1, 2]]
            vals = [1.5, -2.25, 3.0 * st_, *q]
            body = " ".join(f"{v: .5E}" for v in vals)
            rows.append(f"{st_:02d}P  {body} {1000 + 4 * k} {50 + k}\n")
    p = tmp_path / "l.txt"
    p.write_text("".join(rows))
    rec = bs.read(
        p,
        format="polhemus",
        model="liberty",
        axes="RAS",
        position_unit="in",
        items=["position", "quaternion", "timestamp", "frame_count", "crlf"],
    )
    s = rec.samples
    assert rec.meta["time_source"] == "timestamp" and rec.meta["nominal_rate_hz"] == 240
    s2 = s[s["sensor"] == "station2"]
    np.testing.assert_allclose(s2["t_s"], [0, 0.004, 0.008])  # ms -> s from start
    np.testing.assert_allclose(s2["z_m"], 6.0 * 0.0254)  # 6 in, RAS kept
    yaw = Rotation.from_quat(s2[["qx", "qy", "qz", "qw"]].to_numpy()).as_euler("ZYX", degrees=True)
    np.testing.assert_allclose(yaw[:, 0], [0, 10, 20], atol=1e-4)  # 5-digit mantissa


def test_liberty_frame_count_time_and_missing_station(tmp_path):
    rows = [
        "01P  1.0 2.0 3.0 0 0 0 10\n",
        "02P  1.0 2.0 3.0 0 0 0 10\n",
        "01P  1.0 2.0 3.0 0 0 0 11\n",  # station 2 missed frame 11
        "01P  1.0 2.0 3.0 0 0 0 13\n",
        "02P  1.0 2.0 3.0 0 0 0 13\n",
    ]
    p = tmp_path / "l.txt"
    p.write_text("".join(rows))
    rec = bs.read(p, format="polhemus", model="patriot", items=["position", "euler", "frame_count"])
    assert rec.meta["time_source"] == "frame_count" and rec.meta["nominal_rate_hz"] == 60
    s1 = rec.samples[rec.samples["sensor"] == "station1"]
    np.testing.assert_allclose(s1["t_s"], [0, 1 / 60, 3 / 60])  # (frame - 10) / 60 Hz
    assert rec.counts.dropouts == 1  # station 2, frame 11


def test_record_split_over_lines_by_crlf_item(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text(
        "01   1.00   2.00   3.00\n  10.00  20.00  30.00\n"
        "01   4.00   5.00   6.00\n  10.00  20.00  30.00\n"
    )
    rec = bs.read(
        p,
        format="polhemus",
        items=["position", "crlf", "euler", "crlf"],
        axes="RAS",
        position_unit="m",
    )
    np.testing.assert_allclose(rec.samples["x_m"], [1.0, 4.0])
    assert len(rec.samples) == 2


def test_error_code_records_counted(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text(
        fastrak_line(1, (1, 1, 1), (0, 0, 0)) + fastrak_line(1, (1, 1, 1), (0, 0, 0), err="E")
    )
    rec = bs.read(p, format="polhemus")
    assert rec.meta["records_with_error_code"] == 1 and len(rec.samples) == 2


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "text,line,match",
    [
        ("01   1.00   2.00   3.00   0.00   0.00   0.00\nhello\n", 2, "FASTRAK data record"),
        ("01   1.00   2.00   3.00   0.00   0.00\n", 1, "expected 6 numbers"),
        ("01   1.00   2.00   3.00   0.00   0.00   x.00\n", 1, "unexpected text"),
        ("\n\n01   1.00   2.00   3.00   0.00   0.00   0.00   7.00\n", 3, "expected 6 numbers"),
    ],
)
def test_bad_lines_name_the_line(tmp_path, text, line, match):
    p = tmp_path / "f.txt"
    p.write_text(text)
    with pytest.raises(ReaderError, match=match) as e:
        bs.read(p, format="polhemus")
    assert e.value.line == line and str(p) in str(e.value)


@pytest.mark.parametrize(
    "opts,key",
    [
        ({"model": "isotrak"}, "model"),
        ({"items": ["position", "speed"]}, "items"),
        ({"items": ["position", "timestamp"]}, "items"),  # FASTRAK has no timestamp item
        ({"position_unit": "ft"}, "position_unit"),
        ({"rate_hz": -3}, "rate_hz"),
        ({"sensors": {3: "head"}}, "sensors"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_options(tmp_path, opts, key):
    p = tmp_path / "f.txt"
    p.write_text(fastrak_line(1, (1, 2, 3), (0, 0, 0)))
    with pytest.raises(InputError) as e:
        bs.read(p, format="polhemus", **opts)
    assert e.value.key == key


def test_truncated_multiline_record(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("01   1.00   2.00   3.00\n  10.00  20.00  30.00\n01   4.00   5.00   6.00\n")
    with pytest.raises(ReaderError, match="truncated") as e:
        bs.read(p, format="polhemus", items=["position", "crlf", "euler"])
    assert e.value.line == 3


def test_reads_the_simulator_fastrak_writer(tmp_path):
    """Cross-check with the independent FASTRAK writer of pipeline.simulate: poses come back
    within the record's quantisation (0.01 cm -> 5e-5 m, 0.01 deg per angle)."""
    w = pytest.importorskip("pipeline.simulate.writers")
    rng = np.random.default_rng(np.random.SeedSequence(11))
    n = 30
    pos = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0) + [0.1, 0.3, 1.5]
    q = np.array([1.0, 0, 0, 0]) + rng.normal(scale=0.2, size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = tmp_path / "sim.txt"
    w.write_polhemus(p, {1: {"position": pos, "quat": q}, 2: {"position": pos, "quat": q}})
    rec = bs.read(p, format="polhemus", sensors={1: "head"})
    s = rec.samples
    assert len(s) == n and rec.meta["nominal_rate_hz"] == 60  # 120 Hz / 2 stations
    assert np.abs(s[["x_m", "y_m", "z_m"]].to_numpy() - pos).max() <= 5e-5 + 1e-12
    # three angles each off by <= 0.005 deg: the rotation is off by < 0.015 deg
    ang = np.degrees(quat_angle_between(s[["qw", "qx", "qy", "qz"]].to_numpy(), q))
    assert ang.max() < 0.015


def _field(draw_value, decimals, width):
    return f"%{width}.{decimals}f" % draw_value


@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(1, 4),
            st.sampled_from([" ", "A", "x"]),
            st.lists(
                st.one_of(
                    st.floats(-999.0, 999.0),
                    st.sampled_from([0.0, -0.0, -0.001, 999.994, -999.994, 5e-3]),
                ),
                min_size=6,
                max_size=6,
            ),
        ),
        min_size=1,
        max_size=40,
    ),
    st.sampled_from([(2, 7), (2, 8), (4, 9), (3, 6)]),
    st.sampled_from(["\r\n", "\n"]),
    st.booleans(),
)
def test_whole_text_parsers_equal_the_line_parser(records, fmt, eol, final_eol):
    """The fixed-column and whole-text fast paths give the stations, numbers (signed zeros
    included) and error count of the line-by-line parser, the reference: fields of random
    widths, some touching through their sign ('12.34-100.00')."""
    from pipeline.ingest import polhemus as P

    decimals, width = fmt
    lines = [
        f"0{s}{e}" + "".join(_field(v, decimals, width) for v in vals) for s, e, vals in records
    ]
    text = eol.join(lines) + (eol if final_eol else "")
    ref = P._parse_lines(text, "fastrak", [6], "t.txt")
    for fast in (P._parse_fixed_width(text, 6), P._parse_records_fast(text, "fastrak", 6)):
        if fast is None:  # a layout the fast path declines (the line parser then runs)
            continue
        assert fast[0] == ref[0] and fast[2] == ref[2]
        got, want = np.asarray(fast[1]), np.asarray(ref[1], float)
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    assert P._parse_records(text, "fastrak", [6], "t.txt")[0] == ref[0]


def test_fixed_column_parser_declines_other_layouts():
    from pipeline.ingest import polhemus as P

    ok = "01   12.34  -5.68\r\n02   12.34  -5.68\r\n"
    assert P._parse_fixed_width(ok, 2) is not None
    assert P._parse_fixed_width(ok.replace("-5.68", "-5.6e"), 2) is None
    assert P._parse_fixed_width(ok + "\r\n", 2) is None  # a blank line
    assert P._parse_fixed_width(ok.replace("02   12.34  -5.68", "02   12.34  -5.678"), 2) is None
    assert P._parse_fixed_width(ok.replace("02   12.34", "02  1 2.34"), 2) is None
    assert P._parse_fixed_width("01   12.34 -15.68\r\n", 2) is not None
