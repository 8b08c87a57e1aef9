"""Several stages at once (``run --jobs N``): the order of the graph, the same bytes as one
stage after the other, and no worker left writing after the run is killed."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from pipeline import run
from pipeline.run import parallel
from pipeline.run.hashing import clear_caches

STUDY = """\
[study]
name = "{name}"

[design]
subjects = 3
factors = {{ viewing = ["EyesOpen", "EyesClosed"] }}

[tracker]
format = "table"
files = "raw/sub-{{subject}}/{{viewing}}.csv"
columns = {{ t = "t_s", x = "x_m", y = "y_m", z = "z_m", qw = "qw", qx = "qx", qy = "qy", qz = "qz" }}

[[analysis]]
name = "sway_spectrum"

[simulate]
seed = {seed}
model = "standing-hud"
duration_s = 2.0

[simulate.conditions.EyesOpen]
spread = 1.0

[simulate.conditions.EyesClosed]
spread = 1.2
"""


def _project(root: Path) -> Path:
    for name, seed in (("one", 3), ("two", 4)):
        (root / "studies" / name).mkdir(parents=True)
        (root / "studies" / name / "study.toml").write_text(STUDY.format(name=name, seed=seed))
    return root


def _files(root: Path) -> dict[str, bytes]:
    """Every file under data/ and reports/ (apart from the caches: file hashes by file times,
    and the code scan, which a process that scanned before keeps in memory)."""
    out = {}
    for top in ("data", "reports"):
        for p in sorted((root / top).rglob("*")):
            if p.is_file() and p.name not in (".hashes.json", ".code-scan.json"):
                out[p.relative_to(root).as_posix()] = p.read_bytes()
    return out


# --------------------------------------------------------------------------- the graph


def _plan(name, stages, todo=None, declared=None):
    """A plan of fake stages: ``stages`` maps a stage to the stages it depends on."""
    declared = declared or {}
    st = {
        s: SimpleNamespace(name=s, deps=list(d), declared=tuple(declared.get(s, ())))
        for s, d in stages.items()
    }
    todo = set(stages if todo is None else todo)
    states = {s: ("never run" if s in todo else "up to date") for s in stages}
    return run.executor.Plan(
        SimpleNamespace(name=name), st, list(stages), set(), states, run.StudyRun(name)
    )


A = {
    "simulate": [],
    "ingest": ["simulate"],
    "preprocess": ["ingest"],
    "analysis:a1": ["preprocess"],
    "analysis:a2": ["preprocess"],
    "report": ["analysis:a1", "analysis:a2"],
}
B = {"ingest": [], "analysis:b1": ["ingest"], "report": ["analysis:b1"]}


def test_graph_waits_for_dependencies_reports_and_other_studies():
    plans = [_plan("A", A), _plan("B", B, declared={"analysis:b1": ["ingested", "A/a1"]})]
    deps = parallel.graph(plans)
    # the report waits for every other stage of its study; b1 for the analysis it reads
    assert deps[("A", "report")] == {("A", s) for s in A if s != "report"}
    assert deps[("B", "analysis:b1")] == {("B", "ingest"), ("A", "analysis:a1")}
    assert deps[("A", "simulate")] == set()
    # counted by hand: simulate precedes the other 5 stages of A and b1 and B's report
    prio = parallel.downstream(deps)
    assert prio[("A", "simulate")] == 7
    assert prio[("A", "analysis:a1")] == 3  # A's report, b1, B's report
    assert prio[("A", "analysis:a2")] == 1
    assert prio[("B", "report")] == 0
    # depths 0..5 hold A.simulate+B.ingest, A.ingest, A.preprocess, a1+a2, A.report+b1,
    # B.report: at most two at once
    assert parallel.width(plans, deps) == 2


def test_width_counts_only_what_will_run():
    # one stale analysis and the report: one after the other, so no worker is started
    plans = [_plan("A", A, todo=["analysis:a1", "report"])]
    assert parallel.width(plans, parallel.graph(plans)) == 1
    plans = [_plan("A", A, todo=["analysis:a1", "analysis:a2", "report"])]
    assert parallel.width(plans, parallel.graph(plans)) == 2
    assert parallel.width([_plan("A", A, todo=[])], parallel.graph([_plan("A", A)])) == 0


def test_default_jobs(monkeypatch):
    monkeypatch.setenv("BORESIGHT_JOBS", "3")
    assert parallel.default_jobs() == 3
    monkeypatch.setenv("BORESIGHT_JOBS", "three")
    with pytest.raises(Exception, match="BORESIGHT_JOBS='three': expected a whole number"):
        parallel.default_jobs()
    monkeypatch.delenv("BORESIGHT_JOBS")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert parallel.default_jobs() == max(1, min(parallel.MAX_DEFAULT_JOBS, cpus or 1))


# --------------------------------------------------------------------------- end to end


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, ...), from /proc."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError), open(task / "children") as f:
            for c in (int(x) for x in f.read().split()):
                out |= {c} | _descendants(c)
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_two_jobs_killed_and_resumed_write_the_bytes_of_one(tmp_path, monkeypatch):
    """Two studies run one stage after the other in this process (the reference). In another
    root a run with two workers is killed (SIGKILL) as soon as its workers run: they end with
    it. The next run with two workers runs the rest in worker processes and leaves every file
    under data/ and reports/ as in the reference; a third runs nothing."""
    ref, root = _project(tmp_path / "ref"), _project(tmp_path / "root")
    monkeypatch.setenv("BORESIGHT_ROOT", str(ref))
    serial = run.run_all(jobs=1)
    assert {p for r in serial for p in r.process.values()} == {os.getpid()}

    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", "--all", "--jobs", "2"],
        env=dict(os.environ, BORESIGHT_ROOT=str(root)),
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    workers: set[int] = set()
    tree: set[int] = set()
    deadline = time.monotonic() + 120
    # the workers are the processes forked by the fork server (the grandchildren)
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        kids = _descendants(proc.pid)
        workers |= {p for p in kids if any(p in _descendants(k) for k in kids)}
        tree |= kids
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(workers) == 2  # it had started its two workers
    everything = workers | tree
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in everything) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = {p: Path(f"/proc/{p}/cmdline").read_bytes()[:200] for p in everything if _alive(p)}
    assert left == {}  # workers, fork server, resource tracker

    monkeypatch.setenv("BORESIGHT_ROOT", str(root))
    clear_caches()  # this process scanned the code for the other root
    together = run.run_all(jobs=2)
    assert [list(r.status) for r in together] == [list(r.status) for r in serial]
    ran = [p for r in together for s, p in r.process.items() if r.status[s] == "ran"]
    assert len(ran) >= 4 and os.getpid() not in ran and len(set(ran)) == 2
    a, b = _files(ref), _files(root)
    assert sorted(a) == sorted(b) and len(a) > 20
    assert [k for k in a if a[k] != b[k]] == []
    # nothing changed: everything is up to date, and nothing is started for it
    again = run.run_all(jobs=2)
    assert {v for r in again for v in r.status.values()} == {"skipped"}
    assert {p for r in again for p in r.process.values()} == set()


@pytest.mark.skipif(
    "forkserver" not in __import__("multiprocessing").get_all_start_methods(),
    reason="no fork server on this platform",
)
def test_warm_up_starts_the_server_the_workers_fork_from(tmp_path, monkeypatch):
    """The fork server started before planning is the one the pool's workers come from
    (their parent process), with the preloaded modules already imported (scipy.stats: not
    imported by the worker's own code before a stage runs)."""
    from multiprocessing import forkserver

    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    assert parallel.warm_up() is True
    server = forkserver._forkserver._forkserver_pid
    assert server is not None
    pool = parallel._pool(1)
    try:
        parent = pool.submit(os.getppid).result(timeout=120)
        preloaded = pool.submit(_imported, "scipy.stats").result(timeout=120)
    finally:
        pool.shutdown()
    assert parent == server
    assert preloaded is True


def _imported(name: str) -> bool:
    return name in sys.modules


def test_first_run_is_a_report_never_built(tmp_path, monkeypatch):
    """Fork-server warm-up is decided by whether a study's report manifest exists."""
    from pipeline.run.executor import first_run
    from pipeline.run.manifest import manifest_path

    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    assert first_run("demo") is True
    p = manifest_path("demo", "report")
    p.parent.mkdir(parents=True)
    p.write_text("{}")
    assert first_run("demo") is False


def test_ready_stages_go_first_to_the_study_with_fewest_started():
    """Hand-made case: among stages with as many stages after them, a study that has had
    fewer stages started goes before the study order; a stage with more waiting for it goes
    first whatever its study."""
    a1, a2, b1, c1 = ("a", "analysis:x"), ("a", "analysis:y"), ("b", "analysis:z"), ("c", "ingest")
    prio = {a1: 1, a2: 1, b1: 1, c1: 3}
    rank = {a1: 0, a2: 1, b1: 2, c1: 3}
    started = {"a": 2, "b": 0, "c": 5}
    ready = [a1, a2, b1, c1]
    assert sorted(ready, key=parallel.dispatch_key(prio, started, rank)) == [c1, b1, a1, a2]
    started["b"] = 2  # the same count: study order
    assert sorted(ready, key=parallel.dispatch_key(prio, started, rank)) == [c1, a1, a2, b1]


def test_written_records_include_the_files_of_a_written_folder(tmp_path):
    """A stage that renames a filled temporary folder into place has "written" the folder:
    the records of the files inside it go back to the main process (which would otherwise
    hash every raw log again), and a file outside it does not."""
    from pipeline.run.hashing import HashCache
    from pipeline.store import sha256_file

    raw = tmp_path / "raw"
    (raw / "sub-01").mkdir(parents=True)
    a, b, other = raw / "a.csv", raw / "sub-01" / "b.csv", tmp_path / "rawish.csv"
    for p, text in ((a, "1,2\n"), (b, "3,4\n"), (other, "5\n")):
        p.write_text(text)
    cache = HashCache(tmp_path / "hashes.json")
    for p in (a, b, other):
        cache.sha(p)
    got = parallel.written_records(cache, [str(raw)])
    assert sorted(got) == sorted(str(p) for p in (a, b))
    assert got[str(b)][4] == sha256_file(b)  # the record's digest, as hashed afresh
    only = parallel.written_records(cache, [str(other)])
    assert list(only) == [str(other)]
