"""A cache that is never stale and heals: code versions from the import closure, file hashes
keyed on (size, mtime_ns, ctime_ns, inode), output hashes in manifests, temp files of killed
runs removed, one lock per study; on real SPAAM sessions, every file an analysis reads
(raw files and folders named by a parameter) is an input."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import SHARED
from runner_fixtures import install, write_demo

from pipeline import run
from pipeline.cli import main
from pipeline.lock import StudyBusy
from pipeline.run.hashing import SRC_ROOT, HashCache, clear_caches, code_version, import_closure

ANALYSIS = run.STAGE_MODULES["analysis"]


def _closure(module: str, root: Path = SRC_ROOT) -> set[str]:
    return {f.relative_to(root).as_posix() for f in import_closure(ANALYSIS + (module,), root)}


def test_import_closure_is_read_from_the_code():
    posture = _closure("analyses.sway_conditions")
    # imported inside a function (figures) and through a relative import (_posture)
    assert {
        "pipeline/report/figures_posture.py",
        "analyses/_posture.py",
        "pipeline/measures/sway.py",
        "pipeline/__init__.py",
    } <= posture
    assert "analyses/_aiming.py" not in posture
    assert "pipeline/report/figures_posture.py" not in _closure("analyses.dlt_sensitivity")
    # the SPAAM analyses read raw logs through the ingest package's alignment reader
    assert "pipeline/ingest/alignments.py" in _closure("analyses.seated_spaam")
    # data files a module names: the report's templates, the schemas
    report = {f.relative_to(SRC_ROOT).as_posix() for f in import_closure(("pipeline.report.html",))}
    assert "pipeline/report/templates/study.html" in report
    assert "data_schema/study.schema.json" in report
    # the working folders a module names ("reports", "studies", "data") are not code
    assert not any(f.split("/")[0] in ("reports", "studies", "data", "tests") for f in report)


def test_a_run_writing_the_working_folders_changes_no_code_version(tmp_path):
    """On a copy of the source tree that is also the project root (``make all``): files
    written under reports/, data/ and studies/ leave every stage's code version as it was
    (they once counted as data folders of the modules that name them, so a report written
    by one run made the next see changed code)."""
    for d in ("pipeline", "analyses", "data_schema"):
        shutil.copytree(SRC_ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    stages = [v for v in run.STAGE_MODULES.values()]

    def versions():
        clear_caches()
        return [code_version(tuple(m), tmp_path) for m in stages]

    before = versions()
    for d in ("reports/demo", "data/demo", "studies/demo"):
        (tmp_path / d).mkdir(parents=True)
        (tmp_path / d / "index.html").write_text("written by a run")
    after = versions()
    clear_caches()
    assert after == before


def test_editing_posture_figures_reruns_posture_analyses_only(tmp_path):
    """On a copy of the source tree: editing report/figures_posture.py changes the code
    version of the four posture analyses and of none of the calibration analyses."""
    for d in ("pipeline", "analyses", "data_schema"):
        shutil.copytree(SRC_ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    posture = ["sway_conditions", "settling_trend", "weibull_precision", "eye_offset_sensitivity"]
    calibration = [
        "dlt_sensitivity",
        "pinhole_misfit",
        "spaam_patterns",
        "seated_spaam",
        "calibration_design",
    ]

    def versions():
        clear_caches()
        return {
            a: code_version(ANALYSIS + (f"analyses.{a}",), tmp_path) for a in posture + calibration
        }

    before = versions()
    f = tmp_path / "pipeline/report/figures_posture.py"
    f.write_text(f.read_text() + "\n# edited\n")
    after = versions()
    clear_caches()
    assert [a for a in before if before[a] != after[a]] == posture


def test_hash_cache_notices_an_edit_that_keeps_size_and_mtime(tmp_path):
    p = tmp_path / "a.csv"
    p.write_bytes(b"1,2,3\n")
    cache = HashCache(tmp_path / "hashes.json")
    assert cache.sha(p) == hashlib.sha256(b"1,2,3\n").hexdigest()
    st = p.stat()
    p.write_bytes(b"1,2,4\n")  # same size ...
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # ... and mtime, as cp -p leaves them
    assert p.stat().st_size == st.st_size and p.stat().st_mtime_ns == st.st_mtime_ns
    assert cache.sha(p) == hashlib.sha256(b"1,2,4\n").hexdigest()
    cache.save()
    again = HashCache(tmp_path / "hashes.json")
    assert again.sha(p) == hashlib.sha256(b"1,2,4\n").hexdigest()


@pytest.fixture
def demo(project, monkeypatch, tmp_path):
    write_demo(project)
    install(monkeypatch, tmp_path)
    return project


def _status(**kw):
    return run.run_study("demo", **kw).status


#: output -> the stage that wrote it
OUTPUTS = {
    "data/demo/ingested/samples.parquet": "ingest",
    "data/demo/ingested/trials.parquet": "ingest",
    "data/demo/results/demo_sway.parquet": "analysis:demo_sway",
    "data/demo/results/demo_sway.json": "analysis:demo_sway",
    "reports/demo/figures/demo_sway_path.png": "analysis:demo_sway",
    "reports/demo/results.json": "report",
    "reports/demo/index.html": "report",
}


@pytest.mark.parametrize("output", sorted(OUTPUTS))
def test_a_truncated_output_is_rebuilt(demo, output):
    _status()
    p = demo / output
    good = p.read_bytes()
    p.write_bytes(good[: len(good) // 2])
    rows = dict(run.study_status("demo"))
    assert rows[OUTPUTS[output]] == f"output changed: {output}"
    st = _status()
    assert st[OUTPUTS[output]] == "ran"
    assert p.read_bytes() == good  # the same bytes as the first run
    assert set(_status().values()) == {"skipped"}


def test_touching_every_file_reruns_nothing(demo):
    _status()
    later = time.time_ns() + 10_000_000_000
    for base in ("studies/demo", "data/demo", "reports/demo"):
        for f in (demo / base).rglob("*"):
            if f.is_file():
                os.utime(f, ns=(later, later))
    assert set(_status().values()) == {"skipped"}


def test_temp_files_of_a_killed_run_are_removed(demo):
    _status()
    left = [
        demo / "data/demo/ingested/.samples.parquet.k2j4h1.tmp",
        demo / "reports/demo/figures/.demo_sway_path.png.x81.tmp",
        demo / "data/demo/raw.tmp-1234/sub-01.csv",
    ]
    kept = [
        demo / "data/demo/.keep",
        demo / "studies/demo/raw/.notes.tmp",
        demo / "data/.other.json.abc.tmp",
    ]
    for f in left + kept:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("partial")
    assert set(_status().values()) == {"skipped"}
    assert not any(f.exists() for f in left)
    assert not (demo / "data/demo/raw.tmp-1234").exists()
    assert all(f.exists() for f in kept)


_HOLD = """
import sys
from pipeline.lock import study_lock
with study_lock("demo"):
    print("locked", flush=True)
    sys.stdin.readline()  # held until the test says so
"""


def test_a_second_run_of_a_study_is_refused_or_waits(demo):
    """While another process holds the lock a run is refused (exit 2, nothing touched); with
    ``wait`` it runs once the holder lets go, and not before. The holder lets go when told,
    not after a delay, so a slow machine cannot turn the refusal into a wait."""
    env = {**os.environ, "BORESIGHT_ROOT": str(demo)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLD],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        text=True,
    )
    released = []

    def release():
        time.sleep(1.0)
        released.append(time.monotonic())
        proc.stdin.write("go\n")
        proc.stdin.flush()

    try:
        assert proc.stdout.readline().strip() == "locked"
        with pytest.raises(StudyBusy, match=f"study demo is being run by process {proc.pid}"):
            run.run_study("demo")
        assert not (demo / "data/demo/ingested").exists()  # nothing was touched
        assert main(["run", "demo"]) == 2
        t = threading.Thread(target=release)
        t.start()
        st = _status(wait=True)  # waits until the other process lets go
        done = time.monotonic()
        t.join()
        assert released and done >= released[0] and st["ingest"] == "ran"
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
        proc.wait()


REAL_SPAAM = """
[study]
name = "spaam-real"
title = "Real SPAAM sessions read by seated_spaam"
kind = "calibration"

[design]

[tracker]
format = "hmd_calibration"
files = "raw/{session}"

[[analysis]]
name = "seated_spaam"
real_sessions_dir = "sessions"
"""


def _one_digit_changed(f: Path) -> None:
    """Change the last digit of the second line of a point file (one character)."""
    lines = f.read_text().splitlines()
    last = lines[1][-1]
    assert last.isdigit(), lines[1]
    lines[1] = lines[1][:-1] + str((int(last) + 1) % 10)
    f.write_text("\n".join(lines) + "\n")


@pytest.mark.slow
def test_real_spaam_logs_edited_rerun_seated_spaam_touched_do_not(project):
    """Three real SPAAM sessions (HMD-Calibration, Itoh & Klinker 2014; skipped when
    ../shared is absent) as the study's raw files and, as copies, in the folder named by
    seated_spaam's ``real_sessions_dir``. Touching every file re-runs nothing; one changed
    digit in a point file of the parameter's folder re-runs seated_spaam and not ingest (whose
    raw files did not change), and the result is that of the edited file; one changed digit
    in a raw session re-runs ingest and seated_spaam (it declares ``raw``)."""
    from analyses.seated_spaam import real_session_spread
    from pipeline import paths

    src = SHARED / "data" / "HMD-Calibration" / "dataset"
    if not (src / "1" / "MarkerSPAAM_DataSPAAM2D.txt").exists():
        pytest.skip(f"real recording not available: {src}")
    study = project / "studies" / "spaam-real"
    for s in ("Base", "1", "2"):
        shutil.copytree(src / s, study / "raw" / s)
        shutil.copytree(src / s, study / "sessions" / s)
    (study / "study.toml").write_text(REAL_SPAAM)

    def status():
        return run.run_study("spaam-real").status

    def estimates():
        import json

        with open(paths.results_dir("spaam-real") / "seated_spaam.json", encoding="utf-8") as f:
            return json.load(f)["estimates"]

    assert status() == {"ingest": "ran", "analysis:seated_spaam": "ran", "report": "ran"}
    before = estimates()
    later = time.time_ns() + 10_000_000_000
    for f in study.rglob("*"):
        if f.is_file():
            os.utime(f, ns=(later, later))
    assert set(dict(run.study_status("spaam-real")).values()) == {"up to date"}
    assert set(status().values()) == {"skipped"}

    _one_digit_changed(study / "sessions" / "1" / "MarkerSPAAM_DataSPAAM2D.txt")
    assert dict(run.study_status("spaam-real"))["analysis:seated_spaam"] != "up to date"
    st = status()
    assert st["ingest"] == "skipped" and st["analysis:seated_spaam"] == "ran", st
    after = estimates()
    # the reported spread is that of the sessions as they are now (recomputed here)
    spread = real_session_spread(study / "sessions")
    rq = 1000 * spread[spread.decomposition == "rq"]["eyepoint_x_m"]
    assert after["real_eyepoint_x_sd_mm_rq"] == pytest.approx(float(rq.std(ddof=1)), rel=1e-12)
    assert after["real_eyepoint_x_sd_mm_rq"] != before["real_eyepoint_x_sd_mm_rq"]

    _one_digit_changed(study / "raw" / "2" / "MarkerSPAAM_DataSPAAM3D.txt")
    st = status()
    assert st["ingest"] == "ran" and st["analysis:seated_spaam"] == "ran", st


BAD_TOML = """\
[study]
name = "bad"
[design]
subjects = ["01"]
[tracker]
format = "table"
files = "raw/{subject}.csv"
columns = { t = "t", x = "x", y = "y" }
axes = "RA"
"""


def _everything(root: Path) -> set[str]:
    """Every file and folder under ``root`` (relative), dot-files included."""
    return {p.relative_to(root).as_posix() for p in root.rglob("*")}


def test_a_refused_run_leaves_nothing_behind(project, capsys):
    """A refused ingest (a cell that is not a number: exit 2) and a run refused for a
    misspelt parameter leave no lock file and no empty folder; a folder with files stays; a
    lock file left by a killed run is taken over and removed."""
    d = project / "studies" / "bad"
    (d / "raw").mkdir(parents=True)
    (d / "study.toml").write_text(BAD_TOML)
    (d / "raw" / "01.csv").write_text("t,x,y\n0,1,2\n1,oops,3\n")
    before = _everything(project)
    assert main(["ingest", "bad"]) == 2
    assert "01.csv:3: x: expected a number, got 'oops'" in capsys.readouterr().err
    assert _everything(project) == before  # no data/, no data/bad/.lock
    (d / "study.toml").write_text(
        BAD_TOML + '[[analysis]]\nname = "sway_conditions"\nn_bootstrap = 10\n'
    )
    before = _everything(project)
    assert main(["run", "bad"]) == 2
    assert "n_bootstrap" in capsys.readouterr().err
    assert _everything(project) == before  # nor the file hashes it computed
    # a data/bad/ holding files stays as it was, with no lock in it
    (project / "data" / "bad").mkdir(parents=True)
    (project / "data" / "bad" / "notes.txt").write_text("mine")
    assert main(["ingest", "bad"]) == 2
    assert [p.name for p in (project / "data" / "bad").iterdir()] == ["notes.txt"]
    # a lock file left by a killed run (its process gone): taken over, then removed
    (project / "data" / "bad" / ".lock").write_text("999999\n")
    assert main(["ingest", "bad"]) == 2
    assert [p.name for p in (project / "data" / "bad").iterdir()] == ["notes.txt"]


_COUNT = """
import sys
from pathlib import Path
from pipeline.lock import study_lock
counter = Path(sys.argv[1])
for _ in range(int(sys.argv[2])):
    with study_lock("demo", wait=True):
        n = int(counter.read_text())
        counter.write_text(str(n + 1))
"""


def test_the_lock_excludes_while_its_file_comes_and_goes(project, tmp_path):
    """Five processes take the lock 150 times each, incrementing a counter under it: each
    release removes the lock file and the emptied data/<study>/ and data/, and a process that
    opened the old file, or was making the folders as they went, starts again, so no increment
    is lost (750 exactly), no process fails, and no lock file is left. (Before the folder race
    was handled, four runs in four of this lost a process to FileNotFoundError/FileExistsError.)"""
    counter = tmp_path / "counter"
    counter.write_text("0")
    env = {**os.environ, "BORESIGHT_ROOT": str(project)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _COUNT, str(counter), "150"],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(5)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 5, "\n".join(errors)
    assert counter.read_text() == "750"
    assert not (project / "data").exists()


def _tree(src: Path, b_or_c: str = "b") -> None:
    (src / "pipeline").mkdir(parents=True, exist_ok=True)
    (src / "pipeline" / "__init__.py").write_text('"""pkg"""\n')
    (src / "pipeline" / "a.py").write_text(f"from . import {b_or_c}\n")
    (src / "pipeline" / "b.py").write_text("X = 1\n")
    (src / "pipeline" / "c.py").write_text("Y = 2\n")


def _fresh_process(monkeypatch) -> list:
    """Forget what this process computed and read (as a new process would); count the
    ``ast`` parses of the code scan from now on."""
    import ast

    from pipeline.run import hashing

    clear_caches()
    hashing._STORES.clear()
    parsed: list = []
    real = ast.parse
    monkeypatch.setattr(
        hashing.ast, "parse", lambda text, *a, **k: parsed.append(text) or real(text)
    )
    return parsed


def test_code_scan_store_spares_parses_and_is_never_stale(project, monkeypatch):
    """The imports found by parsing are kept in data/.code-scan.json for the next process,
    keyed by each file's sha256: an unchanged tree is not parsed again and gives the same
    code version; an edit that keeps the file's size and mtime (``b`` -> ``c``) is parsed
    again and changes the closure and the version (the expected closures are by hand)."""
    from pipeline.run import hashing

    src = project / "src"
    _tree(src)
    names = lambda: {f.relative_to(src).as_posix() for f in import_closure(("pipeline.a",), src)}  # noqa: E731
    parsed = _fresh_process(monkeypatch)
    v1 = code_version(("pipeline.a",), src)
    assert names() == {"pipeline/__init__.py", "pipeline/a.py", "pipeline/b.py"}
    assert len(parsed) == 3  # nothing stored yet: every module of the closure parsed
    HashCache().save()  # what a run does at its end
    assert (project / "data" / ".code-scan.json").is_file()

    parsed = _fresh_process(monkeypatch)
    assert code_version(("pipeline.a",), src) == v1
    assert parsed == []  # all three from the store

    a = src / "pipeline" / "a.py"
    st = a.stat()
    a.write_text("from . import c\n")  # same size ...
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns))  # ... and mtime
    assert a.stat().st_size == st.st_size and a.stat().st_mtime_ns == st.st_mtime_ns
    parsed = _fresh_process(monkeypatch)
    v2 = code_version(("pipeline.a",), src)
    assert names() == {"pipeline/__init__.py", "pipeline/a.py", "pipeline/c.py"}
    assert v2 != v1
    assert sorted(parsed) == ["Y = 2\n", "from . import c\n"]  # the edited file, and c new
    HashCache().save()

    # a damaged store is ignored: everything parsed again, the same version
    (project / "data" / ".code-scan.json").write_text("{not json")
    parsed = _fresh_process(monkeypatch)
    assert code_version(("pipeline.a",), src) == v2 and len(parsed) == 3
    # a store entry whose digest does not match the file is not used
    store = hashing.scan_store()
    store.table["pipeline.a"] = ["0" * 64, False, ["pipeline.b"]]
    parsed = _fresh_process(monkeypatch)
    hashing._STORES[project / "data" / ".code-scan.json"] = store
    assert code_version(("pipeline.a",), src) == v2 and parsed == ["from . import c\n"]
    clear_caches()
    hashing._STORES.clear()


def test_resolved_is_path_resolve(tmp_path, monkeypatch):
    """The run's path resolution (folders remembered) gives what ``Path.resolve`` gives:
    plain files, a link to a file, files under a linked folder, ``..`` through a link, a
    missing file, a relative path."""
    from pipeline.run.hashing import resolved

    real = tmp_path / "real"
    (real / "sub").mkdir(parents=True)
    (real / "sub" / "f.csv").write_text("1\n")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "g.csv").write_text("2\n")
    (tmp_path / "dirlink").symlink_to(real / "sub")
    (tmp_path / "filelink.csv").symlink_to(tmp_path / "other" / "g.csv")
    monkeypatch.chdir(tmp_path)
    clear_caches()
    cases = [
        real / "sub" / "f.csv",
        tmp_path / "dirlink" / "f.csv",  # the folder is a link
        tmp_path / "filelink.csv",  # the file is a link
        tmp_path / "dirlink" / ".." / "f.csv",  # .. after a link: resolved in the real folder
        tmp_path / "dirlink" / "missing.csv",
        Path("dirlink/f.csv"),
    ]
    for p in cases + cases:  # the second time from the remembered folders
        assert resolved(p) == p.resolve(), p
    assert resolved(tmp_path / "dirlink" / "f.csv") == real / "sub" / "f.csv"
    clear_caches()


def test_a_file_where_the_study_data_folder_belongs_is_refused_by_name(project):
    """data/<study> as a regular file: the lock names it and expects a folder (one stat of
    the path decides; a folder that vanished meanwhile is made again instead); the file is
    left as it was."""
    from pipeline.errors import StudyError
    from pipeline.lock import study_lock

    (project / "data").mkdir(exist_ok=True)
    f = project / "data" / "demo"
    f.write_text("not a folder")
    with pytest.raises(StudyError, match="is a file; expected the study's data folder"):
        with study_lock("demo"):
            pass
    assert f.read_text() == "not a folder"
    f.unlink()
    with study_lock("demo") as path:  # gone: the folder is made and the lock taken
        assert path == project / "data" / "demo" / ".lock" and path.is_file()
    assert not (project / "data" / "demo").exists()  # emptied folders removed on release


def test_sha_if_exists_is_sha_with_one_stat(tmp_path):
    """A file's hash is its sha256 (hashlib, the reference), a folder's that of
    HashCache.sha, a missing path None; a changed file is hashed again."""
    cache = HashCache(tmp_path / ".hashes.json")
    f = tmp_path / "a.bin"
    f.write_bytes(b"boresight")
    assert cache.sha_if_exists(str(f)) == hashlib.sha256(b"boresight").hexdigest()
    assert cache.sha_if_exists(str(f)) == cache.sha(f)
    f.write_bytes(b"boresight, longer")
    assert cache.sha_if_exists(str(f)) == hashlib.sha256(b"boresight, longer").hexdigest()
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x.txt").write_text("x")
    assert cache.sha_if_exists(str(tmp_path / "d")) == cache.sha(tmp_path / "d")
    assert cache.sha_if_exists(str(tmp_path / "missing")) is None
    assert cache.sha_if_exists(str(f / "under_a_file")) is None


def test_rel_is_relative_to_the_resolved_root(tmp_path, monkeypatch):
    """rel() by string prefix equals Path.relative_to of the resolved paths (the reference),
    for a file inside, the root itself, a sibling whose name starts like the root, a path
    outside and one through a symbolic link into the root."""
    from pipeline.run.hashing import resolved
    from pipeline.run.manifest import rel

    root = tmp_path / "proj"
    (root / "data").mkdir(parents=True)
    (tmp_path / "projX").mkdir()
    (tmp_path / "link").symlink_to(root / "data")
    monkeypatch.setenv("BORESIGHT_ROOT", str(root))

    def ref(p):
        try:
            return resolved(p).relative_to(resolved(root)).as_posix()
        except ValueError:
            return str(p)

    cases = [
        root / "data" / "x.json",
        root,
        tmp_path / "projX" / "y",
        Path("/somewhere/else.txt"),
        tmp_path / "link" / "z.parquet",
    ]
    got = [rel(p) for p in cases]
    assert got == [ref(p) for p in cases]
    assert got[:2] == ["data/x.json", "."] and got[4] == "data/z.parquet"


def test_import_scan_of_statements_finds_what_ast_walk_finds():
    """Every module of the source tree: the imports found by visiting only the statements
    equal those found by visiting every node with ``ast.walk`` (the reference written here)."""
    import ast

    from pipeline.run import hashing

    def reference(tree, name, is_package):
        package = name if is_package else name.rpartition(".")[0]
        out = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")
                if node.level > 1:
                    base = base[: len(base) - (node.level - 1)]
                mod = (
                    ".".join(base + ([node.module] if node.module else []))
                    if node.level
                    else node.module or ""
                )
                out.add(mod)
                out |= {f"{mod}.{a.name}" for a in node.names if a.name != "*"}
        return out

    files = [f for d in ("pipeline", "analyses") for f in (hashing.SRC_ROOT / d).rglob("*.py")]
    assert len(files) > 50
    lazy = 0
    for f in files:
        rel = f.relative_to(hashing.SRC_ROOT).with_suffix("")
        is_package = f.name == "__init__.py"
        name = ".".join(rel.parts[:-1] if is_package else rel.parts)
        tree = ast.parse(f.read_text(encoding="utf-8"))
        got = hashing._imported(tree, name, is_package)
        assert got == reference(tree, name, is_package), f
        lazy += any(
            isinstance(n, (ast.Import, ast.ImportFrom)) and n.col_offset > 0 for n in ast.walk(tree)
        )
    assert lazy > 10  # the tree has indented imports (in functions, branches), found too


def test_a_code_version_passed_from_the_main_process_is_used_as_given():
    """A worker takes the version the main process computed for a stage's modules (the
    same sha256 a scan of its own would give, so manifests are identical either way)."""
    from pipeline.run import hashing

    roots = ("pipeline.run.hashing",)
    hashing.clear_caches()
    own = hashing.code_version(roots)
    hashing.clear_caches()
    hashing.KNOWN_CODE[roots] = own
    try:
        assert hashing.code_version(roots) == own
        assert hashing.import_closure.cache_info().currsize == 0  # not scanned
    finally:
        hashing.clear_caches()
    assert hashing.KNOWN_CODE == {}
    assert hashing.code_version(roots) == own  # scanned again, the same
