"""The Parquet store: provenance round trip, byte-identical output, atomic writes."""

import hashlib
import os

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from pipeline.store import (
    atomic_write_text,
    provenance,
    read_parquet,
    read_provenance,
    sha256_file,
    write_json,
    write_parquet,
)


def _df():
    rng = np.random.default_rng(0)
    return pd.DataFrame(
        {
            "trial": pd.Categorical(["a"] * 5 + ["b"] * 5),
            "t_s": np.arange(10) / 10,
            "x_m": rng.normal(size=10),
        }
    )


def test_provenance_roundtrip_and_values(tmp_path):
    p = tmp_path / "s.parquet"
    prov = provenance(
        stage="test", inputs=[{"path": "raw/a.csv", "sha256": "00"}], nan=float("nan")
    )
    write_parquet(_df(), p, prov)
    back = read_parquet(p)
    pd.testing.assert_frame_equal(back, _df())
    got = read_provenance(p)
    assert got["stage"] == "test" and got["inputs"][0]["path"] == "raw/a.csv"
    assert got["nan"] is None  # NaN stored as JSON null, not as invalid JSON
    assert got["schema_version"] and got["version"]
    assert back.attrs["provenance"] == got


def test_same_input_same_bytes(tmp_path):
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    write_parquet(_df(), a, provenance(x=1, y=[2, 3]))
    write_parquet(_df(), b, provenance(y=[2, 3], x=1))  # key order must not matter
    assert a.read_bytes() == b.read_bytes()


def test_failed_write_leaves_nothing(tmp_path):
    p = tmp_path / "out.parquet"
    bad = pd.DataFrame({"x": [object()]})  # pyarrow cannot convert this
    with pytest.raises(pa.ArrowInvalid):
        write_parquet(bad, p, {})
    assert os.listdir(tmp_path) == []


def test_sha256_matches_hashlib(tmp_path):
    p = tmp_path / "f.bin"
    data = os.urandom(3_000_001)
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()  # reference: hashlib directly


class _CountingHashlib:
    """hashlib with its sha256 constructions counted (how many times a file is read)."""

    def __init__(self):
        self.made = 0

    def sha256(self, *a):
        self.made += 1
        return hashlib.sha256(*a)


def test_sha256_remembered_for_an_unchanged_file_and_read_again_once_it_changes(
    tmp_path, monkeypatch
):
    import time

    import pipeline.store as store

    counting = _CountingHashlib()
    monkeypatch.setattr(store, "hashlib", counting)
    monkeypatch.setattr(store, "_SHA_MEMO", {})
    monkeypatch.setattr(store, "SHA_MEMO_MIN_AGE_NS", 50_000_000)
    p = tmp_path / "f.bin"
    old, new = os.urandom(200_000), os.urandom(200_000)
    p.write_bytes(old)
    time.sleep(0.1)  # older than the minimum age: remembered
    assert sha256_file(p) == hashlib.sha256(old).hexdigest()  # reference: hashlib directly
    assert sha256_file(p) == hashlib.sha256(old).hexdigest()
    assert counting.made == 1  # the second answer came without reading the file
    with open(p, "r+b") as f:  # the same size, other bytes, in place (same inode)
        f.write(new)
    assert sha256_file(p) == hashlib.sha256(new).hexdigest()
    assert counting.made == 2
    os.replace(tmp_path / "f.bin", tmp_path / "g.bin")  # a rename changes ctime, not content
    assert sha256_file(tmp_path / "g.bin") == hashlib.sha256(new).hexdigest()


def test_sha256_of_a_file_rewritten_in_place_at_once_is_its_new_bytes(tmp_path, monkeypatch):
    """A file rewritten in place with the same size right after it was hashed (within one tick
    of the file clock it may keep its stamp): every hash is that of its bytes at the time."""
    import pipeline.store as store

    monkeypatch.setattr(store, "_SHA_MEMO", {})
    p = tmp_path / "f.bin"
    for k in range(20):
        data = bytes([k]) * 100_000
        with open(p, "wb") as f:
            f.write(data)
        assert sha256_file(p) == hashlib.sha256(data).hexdigest()  # reference: hashlib


def test_json_and_text_atomic(tmp_path):
    write_json(tmp_path / "r.json", {"b": 1.5, "a": float("nan")})
    assert (tmp_path / "r.json").read_text() == '{\n  "a": null,\n  "b": 1.5\n}\n'
    atomic_write_text(tmp_path / "d" / "t.txt", "hello")
    assert (tmp_path / "d" / "t.txt").read_text() == "hello"
    assert [f for f in os.listdir(tmp_path / "d")] == ["t.txt"]


def test_floats_are_byte_stream_split_and_read_back_bit_exact(tmp_path):
    """Float columns are stored BYTE_STREAM_SPLIT (ids dictionary-encoded); the values read
    back are the same bits, NaN included (compared with the frame written)."""
    import pyarrow.parquet as pq

    rng = np.random.default_rng(3)
    df = _df()
    df["x_m"] = rng.normal(size=10) * 1e-300  # subnormal-range values survive too
    df.loc[3, "x_m"] = np.nan
    p = tmp_path / "s.parquet"
    write_parquet(df, p, provenance(stage="test"))
    meta = pq.ParquetFile(p).metadata.row_group(0)
    enc = {meta.column(i).path_in_schema: meta.column(i).encodings for i in range(meta.num_columns)}
    assert "BYTE_STREAM_SPLIT" in enc["x_m"] and "BYTE_STREAM_SPLIT" in enc["t_s"]
    assert "BYTE_STREAM_SPLIT" not in enc["trial"]
    back = read_parquet(p)
    assert back["x_m"].to_numpy().tobytes() == df["x_m"].to_numpy().tobytes()
