"""Confinement: every path a study names stays inside studies/<study>/ and data/<study>/.

One test per path-taking key (the files pattern, each kind of level filled into it, analysis
parameters naming a folder or a study, ``needs``), each checked three ways: ``validate``
refuses it naming the key, a stage (``simulate`` / ``ingest`` / ``run``) refuses it before
writing anything, and nothing appears outside the study's folders. Symlinks leaving the study
and ``convert`` outputs that would overwrite the input are refused too.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.confine import config_problems, design_size, relative_path_problem

SIM_TOML = """\
[study]
name = "{name}"

[design]
subjects = {subjects}
factors = {{ viewing = {levels} }}

[tracker]
format = "table"
files = {files}

{analysis}

[simulate]
seed = 7
model = "standing-hud"
duration_s = 0.5

[simulate.conditions.EyesOpen]
spread = 1.0

[simulate.conditions.EyesClosed]
spread = 1.2
"""


def _sim_study(
    root: Path,
    name="sim",
    subjects='["01", "02"]',
    levels='["EyesOpen", "EyesClosed"]',
    files='"raw/sub-{subject}/{viewing}.csv"',
    analysis="",
) -> Path:
    d = root / "studies" / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "study.toml").write_text(
        SIM_TOML.format(name=name, subjects=subjects, levels=levels, files=files, analysis=analysis)
    )
    return d


def _tree(root: Path) -> set[str]:
    """Every file under ``root`` (relative), to see that nothing was written anywhere."""
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}


def _refused(capsys, argv, key: str) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert key in err, err
    assert "Traceback" not in err
    return err


# each case: (what is set, value, the key validate names)
ESCAPES = [
    ("files", '"/tmp/boresight-pwned/{subject}/{viewing}.csv"', "tracker.files"),
    ("files", '"raw/../../../../elsewhere/{subject}_{viewing}.csv"', "tracker.files"),
    ("files", '"~/pwned/{subject}_{viewing}.csv"', "tracker.files"),
    ("files", '"logs/{subject}_{viewing}.csv"', "tracker.files"),  # simulate writes raw/ only
    ("levels", '["EyesOpen", "../../../../elsewhere/pwned"]', "design.factors.viewing.1"),
    ("levels", '["EyesOpen", ".."]', "design.factors.viewing.1"),
    ("subjects", '["01", "../../x"]', "design.subjects.1"),
]


@pytest.mark.parametrize("what,value,key", ESCAPES)
def test_escaping_paths_refused_by_validate_and_simulate(project, capsys, what, value, key):
    kw = {"files": {"files": value}, "levels": {"levels": value}, "subjects": {"subjects": value}}[
        what
    ]
    _sim_study(project, **kw)
    before = _tree(project)
    _refused(capsys, ["validate", "sim"], key)
    _refused(capsys, ["simulate", "sim"], key)
    _refused(capsys, ["run", "sim"], key)
    # nothing written: not in the project (no data/ at all), not at the absolute target
    assert _tree(project) == before
    assert not Path("/tmp/boresight-pwned").exists()


def test_cells_level_refused(project, capsys):
    d = _sim_study(project)
    text = (
        (d / "study.toml")
        .read_text()
        .replace(
            "[tracker]",
            'cells = [{ viewing = "EyesOpen" }, { viewing = "a/../../b" }]\n\n[tracker]',
        )
    )
    (d / "study.toml").write_text(text)
    _refused(capsys, ["validate", "sim"], "design.cells.1.viewing")


def test_needs_and_parameters_refused(project, capsys):
    # analysis needs: <study>/<analysis> plain names; parameters naming a folder or study
    for analysis, key in [
        ('[[analysis]]\nname = "sway_conditions"\nneeds = ["../x"]', "analysis.0.needs.0"),
        ('[[analysis]]\nname = "sway_conditions"\nneeds = ["a/.."]', "analysis.0.needs.0"),
        (
            '[[analysis]]\nname = "seated_spaam"\nreal_sessions_dir = "/etc"',
            "analysis.0.real_sessions_dir",
        ),
        (
            '[[analysis]]\nname = "seated_spaam"\nreal_sessions_dir = "raw/../../.."',
            "analysis.0.real_sessions_dir",
        ),
        ('[[analysis]]\nname = "aiming_precision"\nhud_study = ".."', "analysis.0.hud_study"),
    ]:
        _sim_study(project, analysis=analysis)
        _refused(capsys, ["validate", "sim"], key)
        _refused(capsys, ["run", "sim"], key)
        assert not (project / "data").exists()


def test_symlink_leaving_the_study_refused_by_validate_and_ingest(
    project, tmp_path_factory, capsys
):
    outside = tmp_path_factory.mktemp("outside")
    secret = outside / "secret.csv"
    secret.write_text("t,x,y\n0,1,2\n")
    d = project / "studies" / "real"
    (d / "raw").mkdir(parents=True)
    (d / "study.toml").write_text(
        '[study]\nname = "real"\n[design]\nsubjects = ["01"]\n'
        '[tracker]\nformat = "table"\nfiles = "raw/{subject}.csv"\n'
        'columns = { t = "t", x = "x", y = "y" }\naxes = "RA"\n'
    )
    (d / "raw" / "01.csv").symlink_to(secret)
    err = _refused(capsys, ["validate", "real"], "tracker.files")
    assert "symlink" in err and str(secret) in err
    _refused(capsys, ["ingest", "real"], "tracker.files")
    # nothing written, not even the study's lock file (pipeline.lock) or its folder
    assert not (project / "data").exists()
    # a symlinked folder that leaves the study, too
    (d / "raw" / "01.csv").unlink()
    (outside / "sub").mkdir()
    (outside / "sub" / "01.csv").write_text("t,x,y\n0,1,2\n")
    (d / "raw").rmdir()
    (d / "raw").symlink_to(outside / "sub")
    _refused(capsys, ["ingest", "real"], "tracker.files")
    # a symlink inside the study is fine: the file is read (1 row, x = 1 m)
    (d / "raw").unlink()
    (d / "raw").mkdir()
    (d / "copy.csv").write_text("t,x,y\n0,1,2\n")
    (d / "raw" / "01.csv").symlink_to(d / "copy.csv")
    assert main(["ingest", "real"]) == 0
    from pipeline.store import read_parquet

    s = read_parquet(project / "data" / "real" / "ingested" / "samples.parquet")
    assert s["x_m"].tolist() == [1.0]


def test_simulate_inside_is_written_and_readable(project, capsys):
    _sim_study(project)
    assert main(["validate", "sim"]) == 0
    old = os.umask(0o022)
    try:
        assert main(["simulate", "sim"]) == 0
    finally:
        os.umask(old)
    raw = project / "data" / "sim" / "raw"
    files = sorted(p.relative_to(raw).as_posix() for p in raw.rglob("*.csv"))
    assert files == [
        "sub-01/EyesClosed.csv",
        "sub-01/EyesOpen.csv",
        "sub-02/EyesClosed.csv",
        "sub-02/EyesOpen.csv",
    ]
    # no temporary folder left beside raw/, and no lock file (pipeline.lock)
    assert sorted(p.name for p in (project / "data" / "sim").iterdir()) == ["raw"]


def test_static_rules():
    # hand-checked: each rule's verdict
    assert relative_path_problem("raw/{subject}.csv") == ""
    assert "absolute" in relative_path_problem("/etc/passwd")
    assert "absolute" in relative_path_problem("C:/x")
    assert "'..'" in relative_path_problem("raw/../x")
    assert "backslash" in relative_path_problem("raw\\x")
    # 7 factors x 10 levels x 3 subjects = 30,000,000 cells, counted without enumerating
    design = {"subjects": 3, "factors": {f"f{i}": list(range(10)) for i in range(7)}}
    fields = [f"f{i}" for i in range(7)] + ["subject"]
    n, desc = design_size(design, fields)
    assert n == 3 * 10**7
    assert desc.startswith("3 subjects x 10 f0")
    cfg = {"design": design, "tracker": {"files": "raw/" + "_".join(f"{{{f}}}" for f in fields)}}
    (p,) = config_problems(cfg, "x/study.toml")
    assert p.key == "design" and "30,000,000 cells" in p.message


def test_too_large_design_refused_with_its_size(project, capsys):
    d = project / "studies" / "big"
    d.mkdir(parents=True)
    facs = ", ".join(f"f{i} = [{', '.join(map(str, range(10)))}]" for i in range(7))
    pat = "_".join(f"{{f{i}}}" for i in range(7))
    (d / "study.toml").write_text(
        f'[study]\nname = "big"\n[design]\nsubjects = 2\nfactors = {{ {facs} }}\n'
        f'[tracker]\nformat = "table"\nfiles = "raw/{{subject}}/{pat}.csv"\n'
    )
    err = _refused(capsys, ["validate", "big"], "design")
    assert "20,000,000 cells" in err


# --------------------------------------------------------------------------- convert


def _table_csv(p: Path) -> Path:
    p.write_text("Time,X,Y\n0.0,0.1,0.2\n0.01,0.11,0.21\n")
    return p


CONVERT = [
    "--format",
    "table",
    "--option",
    "columns.t=Time",
    "--option",
    "columns.x=X",
    "--option",
    "columns.y=Y",
    "--option",
    "axes=RA",
]


def test_convert_refuses_its_input_as_output(tmp_path, capsys):
    src = _table_csv(tmp_path / "raw.csv")
    data = src.read_bytes()
    os.link(src, tmp_path / "hard.csv")
    (tmp_path / "soft.csv").symlink_to(src)
    for out in (src, tmp_path / "hard.csv", tmp_path / "soft.csv", tmp_path / "." / "raw.csv"):
        err = _refused(capsys, ["convert", str(src), *CONVERT, "--out", str(out)], "--out")
        assert "input" in err
        assert src.read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hard.csv", "raw.csv", "soft.csv"]


def test_convert_refuses_folder_and_unwritable_output(tmp_path, capsys):
    src = _table_csv(tmp_path / "raw.csv")
    (tmp_path / "outdir").mkdir()
    err = _refused(
        capsys, ["convert", str(src), *CONVERT, "--out", str(tmp_path / "outdir")], "--out"
    )
    assert "is a folder" in err
    # under a file: no folder can be made there
    err = _refused(
        capsys, ["convert", str(src), *CONVERT, "--out", str(src / "x.parquet")], "--out"
    )
    assert "not a folder" in err
    # a folder the process cannot write (as root every folder is writable: /proc refuses)
    ro = Path("/proc/boresight-test.parquet")
    _refused(capsys, ["convert", str(src), *CONVERT, "--out", str(ro)], "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outdir", "raw.csv"]
    assert list((tmp_path / "outdir").iterdir()) == []


def test_convert_output_mode_follows_umask(tmp_path):
    src = _table_csv(tmp_path / "raw.csv")
    for mask, mode in ((0o022, 0o644), (0o077, 0o600), (0o002, 0o664)):
        out = tmp_path / f"o{mask:o}.parquet"
        old = os.umask(mask)
        try:
            assert main(["convert", str(src), *CONVERT, "--out", str(out)]) == 0
        finally:
            os.umask(old)
        # what open() would give: 0666 & ~umask
        assert stat.S_IMODE(out.stat().st_mode) == mode


# --------------------------------------------------------------------------- broken study.toml

BROKEN = {
    "utf16": lambda p: p.write_bytes('[study]\nname = "utf16"\n'.encode("utf-16")),
    "utf16nobom": lambda p: p.write_bytes('[study]\nname = "x"\n'.encode("utf-16-le")),
    "binary": lambda p: p.write_bytes(bytes(range(256)) * 4),
    "latin1": lambda p: p.write_bytes('[study]\nname = "caf\xe9"\n'.encode("latin-1")),
    "folder": lambda p: p.mkdir(),
    "badtoml": lambda p: p.write_text("[study\n"),
}


def test_one_broken_study_toml_does_not_stop_the_others(project, capsys):
    _sim_study(project, name="good")
    for name, make in BROKEN.items():
        (project / "studies" / name).mkdir()
        make(project / "studies" / name / "study.toml")
    # a UTF-8 byte-order mark is accepted (editors write one)
    bom = _sim_study(project, name="bom") / "study.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + bom.read_bytes())

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "good (simulated)" in out and "bom (simulated)" in out
    for name in BROKEN:
        assert f"{name}: invalid:" in out
    assert "UTF-16 encoded" in out and "is a folder" in out and "NUL bytes" in out
    assert "not UTF-8" in out and "not valid TOML" in out

    rc = main(["validate", "--all"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert "good: study.toml valid" in err and "bom: study.toml valid" in err
    for name in BROKEN:
        assert f"studies/{name}/study.toml" in err
    # the line of the first byte that is not UTF-8 (line 2)
    assert "latin1/study.toml:2" in err

    rc = main(["run", "--all"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    # the good studies ran (their raw logs exist) although broken ones sort before them
    assert (project / "data" / "good" / "raw" / "sub-01" / "EyesOpen.csv").is_file()
    assert (project / "data" / "bom" / "raw" / "sub-01" / "EyesOpen.csv").is_file()


def test_simulate_target_with_checked_folders_gives_the_verdicts_of_a_full_resolve(tmp_path):
    """simulate's raw-file targets with the folders already found inside raw/ remembered:
    the same paths and refusals as resolving every target in full (the earlier check), for a
    plain file, a symlink leaving raw/ in a checked folder, and a '..' that leaves it."""
    from pipeline.errors import StudyError
    from pipeline.simulate.study import _target

    raw = tmp_path / "raw"
    (raw / "sub-01").mkdir(parents=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    (raw / "sub-01" / "b.csv").symlink_to(outside / "b.csv")
    checked: set = set()
    for rel, ok in (
        ("raw/sub-01/a.csv", True),
        ("raw/sub-01/c.csv", True),
        ("raw/sub-01/b.csv", False),  # a symlink out of raw/, in a folder already checked
        ("raw/sub-01/../../x.csv", False),
        ("raw/sub-01/d.csv", True),
    ):
        for memo in (None, checked):
            if ok:
                assert _target(raw, rel, memo) == raw / rel[4:]
            else:
                with pytest.raises(StudyError):
                    _target(raw, rel, memo)
    assert checked == {raw / "sub-01"}


def test_inside_known_gives_the_verdicts_and_real_paths_of_inside(tmp_path):
    """match_files' confinement check with the folders found inside remembered: for each path
    the same real path (``Path.resolve``) or the same refusal as :func:`inside`, with a
    symlinked folder leading out, a symlinked file leading out of a remembered folder, a
    symlink back in, and a folder whose real path is the base's parent."""
    from pipeline.confine import inside, inside_known
    from pipeline.errors import StudyError

    base = tmp_path / "study"
    (base / "raw" / "sub-01").mkdir(parents=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("a.csv", "c.csv"):
        (base / "raw" / "sub-01" / name).write_text("x")
    (outside / "o.csv").write_text("x")
    (base / "raw" / "sub-01" / "b.csv").symlink_to(outside / "o.csv")  # out, from a known folder
    (base / "raw" / "away").symlink_to(outside)  # a folder leading out
    (base / "raw" / "back.csv").symlink_to(base / "raw" / "sub-01" / "a.csv")  # a link back in
    (base / "raw" / "link-to-raw").symlink_to(base / "raw")  # a folder leading to raw/ itself
    (base / "raw" / "up").symlink_to(tmp_path)  # a folder whose real path is the base's parent
    known: dict = {}
    cases = [
        (base / "raw" / "sub-01" / "a.csv", True),
        (base / "raw" / "sub-01" / "b.csv", False),
        (base / "raw" / "sub-01" / "c.csv", True),
        (base / "raw" / "away" / "o.csv", False),
        (base / "raw" / "away" / "o.csv", False),  # again, nothing remembered for it
        (base / "raw" / "back.csv", True),
        (base / "raw" / "link-to-raw" / "sub-01" / "c.csv", True),
        (base / "raw" / "up" / "study", True),  # the base itself, by a plain name...
        (base / "raw" / "up" / "outside", False),  # ...its folder is not remembered
        (base / "raw" / "sub-01" / ".." / ".." / ".." / "outside" / "o.csv", False),
        (base / "raw" / "sub-01" / "a.csv", True),
    ]
    for p, ok in cases:
        if ok:
            got = inside_known(p, [base], known, key="k")
            assert got == p.resolve() == inside(p, [base], key="k")
        else:
            for memo in (known, {}):
                with pytest.raises(StudyError):
                    inside_known(p, [base], memo, key="k")
    # remembered: the real folders of the plain files found inside (not of a symlink such as
    # back.csv), never a folder leading out
    assert known == {
        base / "raw" / "sub-01": (base / "raw" / "sub-01").resolve(),
        base / "raw" / "link-to-raw" / "sub-01": (base / "raw" / "sub-01").resolve(),
    }
