"""build_samples, the common end of every reader: units, axes, dropouts, counts, consume."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.ingest.recording import Flag, build_samples


def _sensors(rng, n, nan_rows=(), zero_rows=()):
    pos = rng.normal(size=(n, 3)) * 10  # cm
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pos[list(nan_rows)] = np.nan
    q[list(nan_rows)] = np.nan
    pos[list(zero_rows)] = 0.0
    q[list(zero_rows)] = 0.0
    marker = rng.normal(size=(n, 3))
    marker[1, 0] = np.nan  # one partial row
    return {"head": {"position": pos, "quaternion": q}, "m1": {"position": marker}}


def test_units_axes_counts_by_hand():
    rng = np.random.default_rng(4)
    n = 50
    t = np.arange(n) * 10.0  # ms
    t[20] = t[19]  # one duplicate timestamp
    s = _sensors(rng, n, nan_rows=(3,), zero_rows=(7,))
    src = {k: {kk: vv.copy() for kk, vv in v.items()} for k, v in s.items()}
    rec = build_samples(
        "x.csv", t, s, reader="test", time_unit="ms", position_unit="cm", axes="ARI"
    )
    head = rec.samples[rec.samples.sensor == "head"]
    # two dropouts of 50 head rows, none of the marker rows; hand counts
    assert rec.counts.rows_read == 100 and rec.counts.dropouts == 2
    assert rec.counts.rows_kept == 98 and rec.counts.partial == 1
    assert rec.counts.duplicate_timestamps == 2  # one per sensor
    keep = np.setdiff1d(np.arange(n), [3, 7])
    # ARI -> RAS: x = source y, y = source x, z = -source z; cm -> m (hand mapping)
    p = src["head"]["position"][keep] / 100
    np.testing.assert_allclose(
        head[["x_m", "y_m", "z_m"]].to_numpy(), np.c_[p[:, 1], p[:, 0], -p[:, 2]], rtol=1e-15
    )
    np.testing.assert_allclose(head["t_s"].to_numpy(), t[keep] / 1000)
    m1 = rec.samples[rec.samples.sensor == "m1"]
    assert (m1["flags"].to_numpy()[1] & Flag.DROPOUT) and np.isnan(m1.qw).all()
    assert abs(rec.meta["effective_rate_hz"] - 100.0) < 1e-9 and rec.meta["provides"] == [
        "orientation",
        "position",
    ]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 60))
def test_consume_gives_the_same_recording_and_takes_the_inputs(seed, n):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 10, n))
    a = _sensors(np.random.default_rng(seed), n, nan_rows=(0,))
    b = _sensors(np.random.default_rng(seed), n, nan_rows=(0,))
    r1 = build_samples("x.csv", t, a, reader="test", axes="RSP")
    r2 = build_samples("x.csv", t, b, reader="test", axes="RSP", consume=True)
    pd.testing.assert_frame_equal(r1.samples, r2.samples)
    assert r1.counts == r2.counts and r1.meta == r2.meta
    assert len(a) == 2 and b == {}  # consume takes every entry, default keeps them


def _as_arrow_columns(a, chunk):
    """Columns of ``a`` as chunked pyarrow arrays, NaN as null (what the CSV parser gives)."""
    import pyarrow as pa

    out = []
    for j in range(a.shape[1]):
        col = a[:, j]
        parts = [pa.array(col[i : i + chunk], from_pandas=True) for i in range(0, len(col), chunk)]
        out.append(pa.chunked_array(parts, type=pa.float64()))
    return out


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 60),
    chunk=st.integers(1, 25),
    axes=st.sampled_from(["RAS", "RSP", "ARI", "LPS"]),
    unit=st.sampled_from(["m", "cm", "mm"]),
)
def test_arrow_columns_give_the_same_samples_as_arrays(seed, n, chunk, axes, unit):
    """Parsed Arrow columns (nulls for missing cells, any chunking) and numpy arrays (NaN)
    are two spellings of one input: the samples, counts and flags must be equal."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 10, n))
    s = _sensors(rng, n, nan_rows=(0,), zero_rows=(n - 1,))
    s["m1"]["position"][rng.random((n, 3)) < 0.2] = np.nan
    arrow = {
        "head": {
            "position": _as_arrow_columns(s["head"]["position"], chunk),
            "quaternion": _as_arrow_columns(s["head"]["quaternion"], chunk),
        },
        "m1": {"position": _as_arrow_columns(s["m1"]["position"], chunk)},
    }
    r1 = build_samples("x.csv", t, s, reader="test", axes=axes, position_unit=unit)
    r2 = build_samples("x.csv", t, arrow, reader="test", axes=axes, position_unit=unit)
    pd.testing.assert_frame_equal(r1.samples, r2.samples)
    assert r1.counts == r2.counts
    assert r1.table.equals(r2.table)


def test_literal_nan_in_arrow_columns_is_missing():
    """A NaN value (not null) in an Arrow column counts as missing like a null, and the
    output holds it as null: hand-made three-row column."""
    import pyarrow as pa

    t = np.array([0.0, 1.0, 2.0])
    x = pa.chunked_array([pa.array([1.0, float("nan")]), pa.array([None], pa.float64())])
    cols = [
        x,
        pa.chunked_array([pa.array([1.0, 1.0, 1.0])]),
        pa.chunked_array([pa.array([1.0, 1.0, 1.0])]),
    ]
    rec = build_samples("x.csv", t, {"m": {"position": cols}}, reader="test", position_unit="cm")
    assert rec.counts.partial == 2 and rec.counts.dropouts == 0
    assert rec.table.column("x_m").null_count == 2
    np.testing.assert_array_equal(rec.samples["x_m"].to_numpy(), [0.01, np.nan, np.nan])
    assert (rec.samples["flags"].to_numpy() & Flag.DROPOUT).tolist() == [0, 4, 4]


def test_recording_table_and_samples_agree_and_follow_assignment():
    """The Arrow table and the DataFrame are two views; assigning one replaces the other."""
    import pyarrow as pa

    rng = np.random.default_rng(1)
    n = 20
    rec = build_samples("x.csv", np.arange(n) / 10, _sensors(rng, n), reader="test")
    df = rec.samples
    # missing values: null in Arrow, NaN in pandas (the marker has no quaternion)
    assert rec.table.column("qw").null_count == n and df["qw"].isna().sum() == n
    df = df.copy()
    df.loc[0, "flags"] = 99
    rec.samples = df
    assert rec.table.column("flags")[0].as_py() == 99
    tab = rec.table
    rec.table = tab.set_column(
        tab.schema.get_field_index("flags"), "flags", pa.array(np.full(len(tab), 7, np.uint16))
    )
    assert (rec.samples["flags"] == 7).all() and len(rec) == 2 * n


def test_sensors_shared_among_threads_give_the_same_table(monkeypatch):
    """Large inputs are split over threads by sensor; the result must be identical to the
    one-thread build (forced here with a threshold of 0 rows)."""
    import pipeline.ingest.recording as recording

    rng = np.random.default_rng(11)
    n = 200
    t = np.arange(n) / 100.0
    t[50] = np.nan  # a dropout row in every sensor
    sensors = {f"m{i}": {"position": rng.normal(size=(n, 3))} for i in range(7)}
    sensors["m3"]["position"][10:20] = 0.0  # all-zero rows of one sensor
    one = build_samples("x.csv", t, sensors, reader="test", axes="RSP")
    monkeypatch.setattr(recording, "PARALLEL_ROWS", 0)
    from pipeline import alongside

    with alongside.allow(1):  # a spare CPU: two threads where the machine has two
        two = build_samples("x.csv", t, sensors, reader="test", axes="RSP")
    assert one.table.equals(two.table) and one.counts == two.counts
    assert one.counts.dropouts == 7 + 10  # hand count: row 50 per sensor, 10 zero rows


def test_quaternion_axes_turned_a_column_at_a_time_match_remap_quaternions_to_the_bit():
    """The readers' quaternion remap, a column at a time, against the matrix product of
    pipeline.geometry.frames.remap_quaternions for every proper and improper axes string:
    every row of {+0, -0, NaN, +-inf, 0.5, -0.25, 1e-300}^4, the same bits (a sum of zeros
    is +0 there, not -0) and NaN in the same places (its sign and payload are not kept: a NaN
    is written as null)."""
    import itertools
    import warnings

    from pipeline.geometry.frames import remap_quaternions
    from pipeline.ingest.recording import _axes_terms, _turned

    vals = [0.0, -0.0, np.nan, np.inf, -np.inf, 0.5, -0.25, 1e-300]
    q = np.asfortranarray(np.array(list(itertools.product(vals, repeat=4))))
    turned = 0
    for perm in itertools.permutations("RAS"):
        for signs in itertools.product((0, 1), repeat=3):
            axes = "".join({"R": "RL", "A": "AP", "S": "SI"}[c][s] for c, s in zip(perm, signs))
            _, same, _, mp = _axes_terms(axes)
            if same:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # inf * 0
                ref = remap_quaternions(q, axes)
                got = np.column_stack([q[:, 0]] + _turned([q[:, i] for i in (1, 2, 3)], mp))
            nan = np.isnan(ref)
            assert (np.isnan(got) == nan).all(), axes
            assert np.where(nan, 0.0, ref).tobytes() == np.where(nan, 0.0, got).tobytes(), axes
            turned += 1
    assert turned == 46  # 48 axes strings; RAS and LPI (M = -I) leave quaternions unchanged


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 50),
    chunk=st.integers(1, 20),
    axes=st.sampled_from(["RAS", "RSP", "ARI"]),
)
def test_quaternions_converted_once_equal_converted_again_after_the_row_filter(
    seed, n, chunk, axes
):
    """Small inputs keep each Arrow quaternion column as converted for the dropout checks
    and filter it; large ones (forced with a threshold of 0 rows) convert the filtered Arrow
    column again, one at a time. Nulls, literal NaN, all-zero and all-missing rows: the
    tables and counts must be equal."""
    import pyarrow as pa

    import pipeline.ingest.recording as recording

    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[rng.random((n, 4)) < 0.15] = np.nan
    q[rng.random(n) < 0.2] = 0.0  # dropped rows (every value exactly 0)
    pos = rng.normal(size=(n, 3))
    pos[rng.random(n) < 0.2] = np.nan
    cols = []
    for j in range(4):
        a = q[:, j]
        null = rng.random(n) < 0.5  # half of the missing values as nulls, half as NaN
        parts = [
            pa.array(a[i : i + chunk], mask=(np.isnan(a) & null)[i : i + chunk])
            for i in range(0, n, chunk)
        ]
        cols.append(pa.chunked_array(parts, pa.float64()))
    sensors = {"head": {"position": pos, "quaternion": cols}}
    one = build_samples("x.csv", t, sensors, reader="test", axes=axes)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(recording, "PARALLEL_ROWS", 0)
        two = build_samples("x.csv", t, sensors, reader="test", axes=axes)
    assert one.table.equals(two.table) and one.counts == two.counts
    # hand check: the kept rows are those with a value neither missing nor 0
    kept = ~(np.all(np.isnan(q) | (q == 0), axis=1) & np.all(np.isnan(pos) | (pos == 0), axis=1))
    assert one.counts.rows_kept == int(kept.sum())
