"""The analysis contract: PARAMETERS resolved and checked, INPUTS declared, docs from the table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as hs

import analyses
from pipeline.contract import Param, check, describe, expand, resolve, type_name
from pipeline.errors import StudyError
from pipeline.study import Study

ROOT = Path(__file__).resolve().parent.parent


def _study(config=None, factors=None):
    cfg = {
        "study": {"name": "s"},
        "design": {"subjects": 2, "factors": factors or {"viewing": ["EO", "EC"]}},
    }
    cfg.update(config or {})
    return Study(
        name="s",
        folder=Path("/nonexistent/s"),
        config=cfg,
        toml_path=Path("/nonexistent/s/study.toml"),
    )


TABLE = (
    Param("n_boot", int, 2000, "resamples", min=1),
    Param("alpha", float, 0.05, "level", min=0.0, max=1.0),
    Param("viewing", str, "viewing", "factor", factor=True),
    Param("eyes_closed", str, "EC", "level", level_of="viewing"),
    Param("seed", int, 0, "seed", default_from="simulate.seed"),
    Param("points", int | list[int], [9, 16], "points"),
    Param("folder", Path, None, "a folder"),
    Param("method", str, "rq", "method", choices=("rq", "closed-form")),
)


def test_defaults_then_study_then_table_then_command_line():
    st = _study({"simulate": {"seed": 7}})
    v = resolve(TABLE, st, {"name": "x", "alpha": 1})
    # the int 1 is accepted for a float and converted; the seed comes from [simulate].seed
    assert v["alpha"] == 1.0 and isinstance(v["alpha"], float)
    assert v["seed"] == 7 and v["n_boot"] == 2000 and v["folder"] is None
    v = resolve(TABLE, st, {"seed": 3}, {"seed": 4, "points": 25})
    assert v["seed"] == 4 and v["points"] == 25


def test_each_mistake_is_named_with_its_key():
    st = _study()
    _, problems = check(
        TABLE,
        st,
        {
            "n_boott": 5,
            "alpha": "many",
            "eyes_closed": "ECC",
            "viewing": "veiwing",
            "method": "qr",
            "points": [9, "a"],
            "n_boot": 0,
        },
        key="analysis.0",
    )
    keys = dict(problems)
    assert "did you mean 'n_boot'?" in keys["analysis.0.n_boott"]
    assert keys["analysis.0.alpha"] == "expected float, got str 'many'"
    assert "did you mean 'viewing'?" in keys["analysis.0.viewing"]
    assert keys["analysis.0.method"] == "expected one of 'rq', 'closed-form', got 'qr'"
    assert keys["analysis.0.points"].startswith("expected int or list of int")
    assert keys["analysis.0.n_boot"] == "expected at least 1, got 0"
    # the level is checked against the factor the (mistyped) viewing parameter names: absent
    assert "analysis.0.eyes_closed" not in keys
    assert len(problems) == 6


def test_level_of_the_named_factor():
    st = _study(factors={"cond": ["EO", "EC"]})
    _, problems = check(TABLE, st, {"viewing": "cond", "eyes_closed": "ec"})
    assert problems == [
        (
            "analysis.eyes_closed",
            "expected a level of factor 'cond' (EO, EC), got 'ec'; did you mean 'EC'?",
        )
    ]
    assert check(TABLE, st, {"viewing": "cond", "eyes_closed": "EO"})[1] == []


def test_resolve_raises_the_first_problem():
    with pytest.raises(StudyError, match=r"analysis.n_boot.*expected int, got str 'many'"):
        resolve(TABLE, _study(), {"n_boot": "many"})


@given(hs.integers(-(10**12), 10**12))
def test_ints_are_floats_but_not_bools(x):
    ok, v = check((Param("a", float, 0.0), Param("b", bool, False)), None, {"a": x, "b": x})
    assert ok["a"] == float(x) and isinstance(ok["a"], float)
    assert [k for k, _ in v] == ["analysis.b"]


@given(hs.text(min_size=1))
def test_strings_are_never_numbers(s):
    _, problems = check(
        (Param("n", int, 1), Param("x", float | list[float], 1.0)), None, {"n": s, "x": s}
    )
    assert [k for k, _ in problems] == ["analysis.n", "analysis.x"]


def test_type_names():
    assert type_name(float | list[float]) == "float or list of float"
    assert type_name(str | None) == "str"
    assert type_name(Path) == "path"


def test_every_analysis_declares_a_consistent_contract():
    """Each registered analysis: INPUTS a literal list of known kinds, PARAMETERS with unique
    names and a doc line, and its defaults valid by its own table (an empty table passes)."""
    for name in sorted(analyses.REGISTRY):
        mod = analyses.get(name)
        inputs = analyses.declared_inputs(name)
        assert inputs == list(mod.INPUTS), name
        defaults = {p.name: p.default for p in mod.PARAMETERS}
        for x in inputs:
            for k in re.findall(r"\{(\w+)\}", x):  # placeholders name literal defaults
                assert isinstance(defaults.get(k), str), (name, x)
            x = expand(x, defaults)
            assert (
                x in ("ingested", "preprocessed", "raw")
                or x.startswith("param:")
                or x in analyses.REGISTRY
                or (x.endswith("?") and x[:-1] in analyses.REGISTRY)  # optional analysis
                or re.fullmatch(r"[\w.-]+/\w+", x)
            ), (name, x)
        names = [p.name for p in mod.PARAMETERS]
        assert len(names) == len(set(names)), name
        assert all(p.doc for p in mod.PARAMETERS), name
        for x in inputs:
            if x.startswith("param:"):
                assert (
                    x[6:] in names
                    and next(p for p in mod.PARAMETERS if p.name == x[6:]).type is Path
                )
        values, problems = check(mod.PARAMETERS, _study(), {"name": name}, analysis=name)
        assert problems == [], (name, problems)
        assert set(values) == set(names)


def test_describe_lists_the_table():
    rows = describe(TABLE)
    assert [r["name"] for r in rows] == [p.name for p in TABLE]
    assert rows[4]["default"] == "[simulate].seed, else 0"
    assert "(one of 'rq', 'closed-form')" in rows[7]["doc"]


def test_readme_lists_every_analysis_parameter():
    """The README's parameter tables are `boresight describe --markdown`, so they cannot
    drift from the PARAMETERS tables."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- parameters: begin.*?-->\n(.*?)\n<!-- parameters: end -->", readme, re.S)
    assert m, "README.md lacks the generated parameter section"
    want = "\n\n".join(analyses.describe(n, markdown=True) for n in sorted(analyses.REGISTRY))
    assert m.group(1).strip() == want.strip(), (
        "README parameter tables are stale: regenerate with `boresight describe --markdown`"
    )


def test_table_cache_shares_reads_by_path_sha_and_columns(project):
    """Two analyses reading the same table share one read; other columns or a rewritten file
    (another sha256) are read again; a caller's edits never reach the cache or the next
    caller (the values are compared with the written frame)."""
    import pandas as pd

    from pipeline import paths
    from pipeline.contract import Inputs, TableCache
    from pipeline.store import write_parquet

    st = Study.__new__(Study)
    st.name = "s"
    pre = paths.preprocessed_dir("s")
    df = pd.DataFrame({"trial": ["a", "a", "b"], "t_s": [0.0, 0.1, 0.0], "x_m": [1.0, 2.0, 3.0]})
    write_parquet(df, pre / "eye.parquet", {})
    cache = TableCache()

    def read(columns=None):
        return Inputs(st, ["preprocessed"], tables=cache).table("preprocessed/eye.parquet", columns)

    first = read()
    first["x_m"] = first["x_m"] * 10  # an analysis changing its copy
    first.loc[0, "t_s"] = 99.0
    second = read()
    assert (cache.reads, cache.hits) == (1, 1)
    pd.testing.assert_frame_equal(second, df, check_dtype=False)
    assert list(read(["trial", "x_m"]).columns) == ["trial", "x_m"]
    assert cache.reads == 2
    write_parquet(df.assign(x_m=[4.0, 5.0, 6.0]), pre / "eye.parquet", {})
    assert list(read()["x_m"]) == [4.0, 5.0, 6.0] and cache.reads == 3
    # without a cache every call reads the file
    assert list(Inputs(st, ["preprocessed"]).table("preprocessed/eye.parquet")["x_m"]) == [
        4.0,
        5.0,
        6.0,
    ]


def test_raw_reads_are_checked_against_one_listing(tmp_path, monkeypatch):
    """Reading many raw logs lists the raw folder once; a log written after that listing is
    still allowed (listed again before refusing), a file outside the raw folder is refused."""
    from types import SimpleNamespace

    from pipeline import contract
    from pipeline.contract import Inputs

    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    raw = tmp_path / "raw"
    raw.mkdir()
    for i in range(5):
        (raw / f"s{i}.csv").write_text("t\n0\n")
    st = SimpleNamespace(name="s", tracker={"files": "raw/*.csv"}, raw_base=tmp_path)
    walks = []
    real = contract.raw_inputs
    monkeypatch.setattr(contract, "raw_inputs", lambda s: walks.append(1) or real(s))
    inp = Inputs(st, ["raw"])
    for i in range(5):
        inp.record(raw / f"s{i}.csv")
    assert len(walks) == 1 and len(inp.opened) == 5
    (raw / "late.csv").write_text("t\n0\n")
    inp.record(raw / "late.csv")
    assert len(walks) == 2 and len(inp.opened) == 6
    (tmp_path / "other.csv").write_text("t\n0\n")
    with pytest.raises(StudyError, match="not among its INPUTS"):
        inp.record(tmp_path / "other.csv")


def test_literal_defaults_read_from_source_equal_the_imported_parameters():
    """``literal_default`` (read from the source, unimported) against the module's own
    PARAMETERS after import: every literal default a module writes is the value it runs with."""
    seen = 0
    for name in sorted(analyses.REGISTRY):
        mod = analyses.get(name)
        own = {p.name: p.default for p in mod.PARAMETERS}
        for pname, default in own.items():
            got = analyses.literal_default(name, pname)
            # (None: absent from this module's source, or not a literal there)
            if got is not None:
                assert got == default, (name, pname, got, default)
                seen += 1
    assert seen > 20  # the check covered the literal defaults of many analyses


def test_source_facts_follow_the_text_not_the_file_times(tmp_path):
    """An analysis source edited in place (its mtime put back) is read again: the memo is
    keyed by the text. Literal defaults come back as copies a caller may change."""
    import os

    src = tmp_path / "probe.py"
    src.write_text(
        'INPUTS = ["preprocessed"]\n'
        'PARAMETERS = (Param("bins", int, [1, 2], "bins"), Param("late", int, doc="x"),\n'
        '              Param("late", int, default=7), Param("odd", int, f(3), "not literal"))\n',
        encoding="utf-8",
    )
    st = src.stat()
    assert analyses.declared_inputs("probe", src) == ["preprocessed"]
    first = analyses.literal_default("probe", "bins", src)
    assert first == [1, 2]
    first.append(3)  # the caller's copy
    assert analyses.literal_default("probe", "bins", src) == [1, 2]
    # the first call that gives a default decides; a default that is not a literal is None
    assert analyses.literal_default("probe", "late", src) == 7
    assert analyses.literal_default("probe", "odd", src) is None
    assert analyses.literal_default("probe", "absent", src) is None
    src.write_text('INPUTS = ["raw", "ingested"]\n', encoding="utf-8")
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert analyses.declared_inputs("probe", src) == ["raw", "ingested"]
    assert analyses.literal_default("probe", "bins", src) is None
