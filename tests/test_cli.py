"""The command line: exit status 2 and one clear line for bad input, nothing half-written."""

import subprocess
import sys
import textwrap

import pandas as pd
import pytest

from pipeline.cli import main, nest_options, parse_option
from pipeline.store import read_provenance


def test_parse_and_nest_options():
    pairs = [
        parse_option("columns.t=Time"),
        parse_option("columns.x=CoPx"),
        parse_option("rate_hz=100"),
        parse_option("items=['position','euler']"),
    ]
    assert nest_options(pairs) == {
        "columns": {"t": "Time", "x": "CoPx"},
        "rate_hz": 100,
        "items": ["position", "euler"],
    }


def test_help_lists_commands():
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for cmd in ("validate", "ingest", "convert", "run", "list"):
        assert cmd in out


def test_unknown_study_exit_2(project, capsys):
    assert main(["validate", "nope"]) == 2
    # validate lists each problem on its own line (file and what is wrong), then a count
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].endswith("studies/nope/study.toml: no study.toml; known studies: none")
    assert "1 problem" in err[-1]


def _csv(tmp_path, text):
    p = tmp_path / "cop.csv"
    p.write_text(textwrap.dedent(text))
    return p


def test_convert_table_roundtrip(tmp_path, capsys):
    src = _csv(
        tmp_path,
        """\
        Time,CoPx,CoPy
        0.000,0.010,0.020
        0.001,0.011,0.021
        0.002,0.012,0.019
        """,
    )
    out = tmp_path / "cop.parquet"
    rc = main(
        [
            "convert",
            str(src),
            "--format",
            "table",
            "--option",
            "columns.t=Time",
            "--option",
            "columns.x=CoPx",
            "--option",
            "columns.y=CoPy",
            "--option",
            "axes=RA",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    df = pd.read_parquet(out)
    # values equal the source numbers (hand check of the three rows above)
    assert df["x_m"].tolist() == [0.010, 0.011, 0.012]
    assert df["y_m"].tolist() == [0.020, 0.021, 0.019]
    prov = read_provenance(out)
    assert prov["reader"] == "table" and len(prov["inputs"][0]["sha256"]) == 64


def test_convert_bad_cell_names_line_and_writes_nothing(tmp_path, capsys):
    src = _csv(
        tmp_path,
        """\
        Time,CoPx,CoPy
        0.000,0.010,0.020
        0.001,abc,0.021
        """,
    )
    out = tmp_path / "cop.parquet"
    rc = main(
        [
            "convert",
            str(src),
            "--format",
            "table",
            "--option",
            "columns.t=Time",
            "--option",
            "columns.x=CoPx",
            "--option",
            "columns.y=CoPy",
            "--out",
            str(out),
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "cop.csv" in err and "abc" in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cop.csv"]


def test_convert_unknown_format(tmp_path, capsys):
    src = _csv(tmp_path, "a\n1\n")
    assert (
        main(["convert", str(src), "--format", "excel", "--out", str(tmp_path / "o.parquet")]) == 2
    )
    assert "known formats" in capsys.readouterr().err


def test_command_table_matches_the_modules_and_run_loads_no_scipy(project):
    """COMMANDS names, for each command, the module whose register() adds it (so a command
    line builds a parser with its own module only); a no-op ``run --all`` then imports
    neither scipy.optimize (the calibration commands) nor scipy.stats (the statistics the
    report's number formatting sits beside) nor pandas (it writes no table)."""
    import argparse
    import importlib
    import os

    from pipeline import cli

    found = {}
    for m in cli.COMMAND_MODULES:
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(m).register(sub)
        found.update({c: m for c in sub.choices})
    assert found == cli.COMMANDS
    assert cli.command_of(["-q", "run", "--all"]) == "run"
    assert cli.command_of(["--help"]) is None and cli.command_of([]) is None
    code = (
        "import sys; from pipeline.cli import main; rc = main(['run', '--all']); "
        "print(rc, 'scipy.optimize' in sys.modules, 'scipy.stats' in sys.modules, "
        "'pandas' in sys.modules)"
    )
    env = dict(os.environ, BORESIGHT_ROOT=str(project))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    ).stdout
    assert out.split() == ["0", "False", "False", "False"]


def test_the_boresight_command_is_the_console_entry():
    """The installed ``boresight`` script calls :func:`pipeline.cli.console` (which ends
    without the teardown, as ``python -m pipeline`` does), not ``main``."""
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "boresight"]
    assert ep.value == "pipeline.cli:console"


@pytest.mark.parametrize(
    "command",
    [["-m", "pipeline"], ["-c", "import sys; from pipeline.cli import console; console()"]],
    ids=["python -m pipeline", "console entry"],
)
def test_python_m_pipeline_flushes_its_output_and_keeps_the_exit_status(tmp_path, command):
    """``python -m pipeline`` and the ``boresight`` script end without the interpreter's
    teardown: what they printed to a pipe (block-buffered) still arrives whole, and the
    status is the command's (0, or 2 for a refused command)."""
    import os
    from pathlib import Path

    (tmp_path / "studies").mkdir()
    env = {
        **os.environ,
        "BORESIGHT_ROOT": str(tmp_path),
        "PYTHONPATH": str(Path(__file__).resolve().parent.parent),
    }
    ok = subprocess.run([sys.executable, *command, "list"], capture_output=True, text=True, env=env)
    assert ok.returncode == 0
    assert "no studies under studies/" in ok.stdout
    assert ok.stdout.rstrip().endswith("(* = will run on the next `boresight run`)")
    bad = subprocess.run(
        [sys.executable, *command, "run", "nope"], capture_output=True, text=True, env=env
    )
    assert bad.returncode == 2 and "boresight: error:" in bad.stderr
