"""The one Parquet writer: atomic, deterministic, with provenance in the schema metadata.

Files are written with pyarrow (zstd; float columns BYTE_STREAM_SPLIT, the other columns
dictionary-encoded) to a temporary file beside the target, then renamed, so a failed run never
leaves a half-written file; the file gets the mode the umask gives (0644 by default), as a
plain ``open`` would. Provenance (inputs and their sha256, reader and
parameters, package and schema versions) is stored as JSON under the metadata key
``b"boresight"``; keys are sorted and no clock time is recorded, so the same inputs give the
same bytes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__
from .schema import SCHEMA_VERSION

if TYPE_CHECKING:  # pandas and pyarrow load where a table is read or written: a run with
    import pandas as pd  # nothing to do writes only JSON and text
    import pyarrow as pa

META_KEY = b"boresight"


#: sha256 of the files this process has hashed, by (device, inode, size, mtime_ns,
#: ctime_ns): a run hashes a stage's inputs to see whether it is up to date and the stage
#: then records the same hashes in its provenance (ingest: every raw file; preprocess: the
#: ingested tables), so each file is read once instead of twice
_SHA_MEMO: dict[tuple, str] = {}

#: a file is remembered only when its last change (ctime, mtime) is at least this old, in
#: ns: any later change then gives a later ctime, file times being kept to a clock tick (1-10
#: ms on Linux), so a remembered hash is never that of other bytes. File times in whole
#: milliseconds or coarser (FAT, some network file systems) are never remembered
SHA_MEMO_MIN_AGE_NS = 20_000_000


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes (remembered for this process, see :data:`_SHA_MEMO`)."""
    import time

    with open(path, "rb") as f:
        st = os.fstat(f.fileno())
        key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
        known = _SHA_MEMO.get(key)
        if known is not None:
            return known
        h = hashlib.sha256()
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
        digest = h.hexdigest()
        after = os.fstat(f.fileno())
    unchanged = key == (
        after.st_dev,
        after.st_ino,
        after.st_size,
        after.st_mtime_ns,
        after.st_ctime_ns,
    )
    fine = st.st_ctime_ns % 1_000_000 != 0  # file times finer than a millisecond
    age = time.time_ns() - max(st.st_ctime_ns, st.st_mtime_ns)
    if unchanged and fine and age >= SHA_MEMO_MIN_AGE_NS:
        _SHA_MEMO[key] = digest
    return digest


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return None if np.isnan(o) else float(o)
    if isinstance(o, float) and o != o:
        return None
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, Path):
        return str(o)
    return o


def dumps(obj) -> str:
    """Canonical JSON (sorted keys, NaN as null) used for provenance and manifests."""
    return json.dumps(_jsonable(obj), sort_keys=True, ensure_ascii=False, allow_nan=False)


def provenance(**entries) -> dict:
    """A provenance record with the package and schema versions filled in."""
    rec = {"package": "boresight", "version": __version__, "schema_version": SCHEMA_VERSION}
    rec.update(entries)
    return rec


def current_umask() -> int:
    """The process's umask (from /proc on Linux, which leaves it alone; else set and reset)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def temp_file(path: Path) -> tuple[int, str]:
    """``(fd, name)`` of a new temporary file ``.<name>.XXXX.tmp`` beside ``path``, with the
    mode a plain ``open`` would give (0666 less the umask; ``mkstemp`` alone gives 0600, and
    the rename would keep that)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, 0o666 & ~current_umask())
    return fd, tmp


def temp_dir(path: Path) -> Path:
    """A new temporary folder ``.<name>.XXXX.tmp`` beside ``path``, mode 0777 less the umask
    (as ``mkdir`` gives; ``mkdtemp`` alone gives 0700)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o777 & ~current_umask())
    return Path(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (mode as ``open``
    gives: 0644 under the default umask)."""
    path = Path(path)
    fd, tmp = temp_file(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj) -> None:
    """Pretty, sorted, deterministic JSON written atomically."""
    atomic_write_text(
        path,
        json.dumps(_jsonable(obj), sort_keys=True, indent=2, ensure_ascii=False, allow_nan=False)
        + "\n",
    )


#: rows per Parquet row group: pyarrow's default maximum row-group length
ROW_GROUP_ROWS = 1024 * 1024


def write_parquet(df: pd.DataFrame | pa.Table, path: str | os.PathLike, prov: dict) -> None:
    """Write a table to ``path`` (zstd) with ``prov`` in the schema metadata, atomically.

    Row groups hold :data:`ROW_GROUP_ROWS` rows. A DataFrame is converted to Arrow one row
    group at a time (the float columns are shared with pandas, not copied; only the null
    bitmaps of one row group exist at a time), so writing a large samples table adds little
    to the memory it already takes; the file is the same as from converting it whole.
    Conversion and encoding buffers come from pyarrow's system (malloc) pool (see
    :func:`system_memory_pool`).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if isinstance(df, pa.Table):
        schema = df.schema
    else:
        schema = pa.Schema.from_pandas(df, preserve_index=False)
    md = dict(schema.metadata or {})
    md[META_KEY] = dumps(prov).encode("utf-8")
    schema = schema.with_metadata(md)
    path = Path(path)
    fd, tmp = temp_file(path)
    os.close(fd)
    try:
        # dictionary pages pay for ids and flags, not for measured floats (rarely repeated);
        # floats are byte-stream split (each byte plane apart), which zstd compresses both
        # faster and about 10 % smaller than plain floats
        floats = [f.name for f in schema if pa.types.is_floating(f.type)]
        dict_cols = [f.name for f in schema if not pa.types.is_floating(f.type)]
        with (
            system_memory_pool(),
            pq.ParquetWriter(
                tmp,
                schema,
                compression="zstd",
                use_dictionary=dict_cols,
                use_byte_stream_split=floats or False,
                write_statistics=True,
                memory_pool=pa.system_memory_pool(),
            ) as writer,
        ):
            for part in _row_groups(df, schema):
                writer.write_table(part, row_group_size=ROW_GROUP_ROWS)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def system_memory_pool():
    """Within the block, pyarrow allocates from its system (malloc) pool by default.

    Conversions from pandas and the Parquet column encoders take pyarrow's *default* pool
    (mimalloc), which keeps the pages it has used committed, whatever ``memory_pool`` the
    writer is given; on large tables that is tens of MB on top of the data. Memory freed to
    the system pool can be handed back to the operating system. Every Arrow buffer frees
    itself into the pool it came from, so switching the default is safe for buffers made
    before or after the block (and in other threads meanwhile).
    """
    import pyarrow as pa

    old = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        yield
    finally:
        pa.set_memory_pool(old)


def _row_groups(df: pd.DataFrame | pa.Table, schema: pa.Schema):
    """The rows of ``df`` as Arrow tables of at most :data:`ROW_GROUP_ROWS` rows (>= 1 table)."""
    import pyarrow as pa

    n = len(df)
    for a in range(0, max(n, 1), ROW_GROUP_ROWS):
        if isinstance(df, pa.Table):
            part = df.slice(a, ROW_GROUP_ROWS)
        else:
            # one conversion thread: threads would only add their temporaries to the peak
            part = pa.Table.from_pandas(
                df.iloc[a : a + ROW_GROUP_ROWS], schema=schema, preserve_index=False, nthreads=1
            )
        yield part.replace_schema_metadata(schema.metadata)


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """Read a Boresight Parquet file; its provenance is in ``df.attrs["provenance"]``."""
    import pyarrow.parquet as pq

    table = pq.read_table(path, columns=columns)
    df = table.to_pandas()
    df.attrs["provenance"] = read_provenance(path)
    return df


def read_provenance(path: str | os.PathLike) -> dict:
    """The provenance record stored in a Parquet file's metadata ({} if none)."""
    import pyarrow.parquet as pq

    md = pq.read_schema(path).metadata or {}
    raw = md.get(META_KEY)
    return json.loads(raw) if raw else {}


def is_temp_name(name: str) -> bool:
    """A temporary name of this project: ``.<name>.<random>.tmp`` (the atomic writers),
    ``.<name>.tmp<anything>`` or ``<name>.tmp-<anything>`` (a folder written under a temporary
    name and renamed when complete). Anything else is never removed as a leftover."""
    return bool(
        re.fullmatch(r"\..+\.tmp(\.[A-Za-z0-9]+)?|\..+\.tmp[-.].+|[^.].*\.tmp-[\w-]+", name)
    )


def sha256_tree(path: str | os.PathLike, file_sha=sha256_file) -> str:
    """Hex sha256 of a file, or of a folder: the relative path and sha256 of every file under
    it, in sorted order (names starting with ``.`` and ``__pycache__`` are left out, so
    temporary files and caches do not count). ``file_sha`` hashes one file (a cache)."""
    p = Path(path)
    if not p.is_dir():
        return file_sha(p)
    h = hashlib.sha256()
    for f in sorted(p.rglob("*")):
        rel = f.relative_to(p)
        if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
            continue
        if f.is_file():
            h.update(rel.as_posix().encode() + b"\0")
            h.update(file_sha(f).encode())
    return h.hexdigest()
