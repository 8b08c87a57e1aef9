"""Work computed alongside a stage (pipeline/alongside.py): a forked child gives the values
the same function gives in this process, messages arrive whole and in order, the child's
errors and death reach the parent, and the files it writes reach the stage's manifest."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from pipeline import alongside


def _draws(receive, n):
    """Seeded draws plus what was sent: the same numbers wherever this runs."""
    extra = receive()
    rng = np.random.default_rng(extra["seed"])
    return rng.normal(size=n) * extra["scale"], os.getpid()


def test_forked_and_here_give_the_same_values():
    out = {}
    for fork in (True, False):
        job = alongside.start(_draws, 1000, fork=fork)
        assert job.forked is fork
        job.send({"seed": 7, "scale": 2.5})
        out[fork] = job.result()
    # the reference: the same draws made directly here
    ref = np.random.default_rng(7).normal(size=1000) * 2.5
    assert np.array_equal(out[True][0], ref) and np.array_equal(out[False][0], ref)
    assert out[True][1] != os.getpid() and out[False][1] == os.getpid()


def _collect(receive, k, wait_s):
    time.sleep(wait_s)  # the parent sends before this reads: send must not wait for it
    return [receive() for _ in range(k)]


def test_messages_arrive_whole_and_in_order_without_blocking_the_sender():
    big = np.arange(600_000, dtype=float)  # 4.8 MB, far more than a pipe holds
    job = alongside.start(_collect, 3, 1.0, fork=True)
    t = time.perf_counter()
    job.send("first")
    job.send(big)
    job.send({"last": 3})
    sent_in = time.perf_counter() - t
    got = job.result()
    assert got[0] == "first" and got[2] == {"last": 3}
    assert np.array_equal(got[1], big)
    # the child slept 1 s before reading 4.8 MB: a blocking send would have taken that long
    assert sent_in < 0.9


def _fails(receive, value):
    raise ValueError(f"bad value {value}")


def test_an_error_in_the_child_is_raised_here_with_its_type():
    job = alongside.start(_fails, 7, fork=True)
    with pytest.raises(ValueError, match="bad value 7") as e:
        job.result()
    assert any("raised in the process computing _fails" in n for n in e.value.__notes__)


class _Unpicklable(Exception):
    def __init__(self, a, b):  # rebuilt from args=(message,) it fails
        super().__init__(f"{a}-{b}")
        # and it holds a lock, which no pickler takes: it cannot travel even where a library
        # (tblib, as dask's distributed installs it) pickles exceptions by their state
        self.lock = threading.Lock()


def _fails_oddly(receive):
    raise _Unpicklable(1, 2)


def test_an_error_that_cannot_travel_comes_as_its_traceback():
    job = alongside.start(_fails_oddly, fork=True)
    with pytest.raises(alongside.SideError, match="_Unpicklable: 1-2"):
        job.result()


def _dies(receive):
    os._exit(9)


def test_a_child_that_dies_without_a_result_is_an_error():
    job = alongside.start(_dies, fork=True)
    with pytest.raises(alongside.SideError, match="ended without a result"):
        job.result()


def _writes(receive, path):
    with open(path, "w", encoding="utf-8") as f:
        f.write("made in the child")
    return path


def test_files_written_in_the_child_are_handed_back(tmp_path):
    p = str(tmp_path / "out.txt")
    job = alongside.start(_writes, p, fork=True)
    assert job.result() == p
    assert open(p, encoding="utf-8").read() == "made in the child"
    assert p in job.written


def test_a_child_forks_only_while_the_runner_spares_a_cpu():
    assert alongside.spare_cpus() == 0  # the default: tests, --jobs 1, worker processes
    assert not alongside.start(_draws, 3).forked
    with alongside.allow(1):
        job = alongside.start(_draws, 3)
        assert job.forked
        job.send({"seed": 1, "scale": 1.0})
        job.result()
    assert alongside.spare_cpus() == 0


def test_stage_threads_follow_the_spare_cpus(monkeypatch):
    # one thread unless the runner spares CPUs, and never more than the machine has (hand)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert alongside.stage_threads() == 1
    with alongside.allow(1):
        assert alongside.stage_threads() == 2
    with alongside.allow(5):
        assert alongside.stage_threads() == 2
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    with alongside.allow(3):
        assert alongside.stage_threads() == 1
    assert alongside.stage_threads() == 1


def test_a_cancelled_child_is_ended():
    job = alongside.start(_collect, 1, 30.0, fork=True)
    pid = job._pid
    job.cancel()
    with pytest.raises(ChildProcessError):  # ended and reaped: no such child any more
        os.waitpid(pid, os.WNOHANG)


def test_the_runner_records_what_the_child_wrote(project):
    """An analysis stage whose child writes a file: the manifest lists it as an output."""
    from pipeline.run.executor import execute
    from pipeline.run.graph import Stage
    from pipeline.run.hashing import HashCache
    from pipeline.run.manifest import read_manifest
    from pipeline.study import load_study, new_study

    new_study("tiny")
    st = load_study("tiny")
    out = project / "reports" / "tiny" / "figures" / "from_child.txt"
    out.parent.mkdir(parents=True)

    class Ran:
        written_paths: set = set()
        opened_paths: set = set()

    def action(failures):
        with alongside.allow(1):
            job = alongside.start(_writes, str(out))
        assert job.forked
        job.result()
        r = Ran()
        r.written_paths = {out for p in job.written if p == str(out)}
        return r

    stage = Stage("analysis:x", [], {}, ("pipeline.contract",), lambda: [], lambda: [], action, "x")
    o = execute(st, stage, HashCache(), {})
    assert o.status == "ran"
    assert "reports/tiny/figures/from_child.txt" in o.written
    man = read_manifest("tiny", "analysis:x")
    assert "reports/tiny/figures/from_child.txt" in man["outputs"]


def _has_module(receive, name):
    import sys

    return name in sys.modules


def test_preloaded_modules_are_imported_before_the_fork_only_when_it_forks():
    import sys

    sys.modules.pop("colorsys", None)
    job = alongside.start(_has_module, "colorsys", fork=False, preload=("colorsys",))
    assert "colorsys" not in sys.modules  # not forking: nothing imported ahead
    assert job.result() is False
    job = alongside.start(_has_module, "colorsys", fork=True, preload=("colorsys",))
    assert "colorsys" in sys.modules  # imported here, before the fork
    assert job.result() is True  # and so the child has it without importing it again
