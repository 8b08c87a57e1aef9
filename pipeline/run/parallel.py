"""Running the stages of several studies at once, in worker processes (``run --jobs N``).

The studies' stages form one graph: a stage waits for the stages it depends on
(:attr:`~pipeline.run.graph.Stage.deps`), a report for every other stage of its study, and an
analysis that reads another study's results (an ``INPUTS`` entry ``"<study>/<analysis>"``)
for that analysis. Every decision is taken in the main process, under the studies' locks, in
the same way as a run of one stage after the other (:func:`pipeline.run.executor.decide`):
whether a stage is up to date is checked when the stages it depends on have finished. Only
the stages that run go to a worker; the one with the most stages after it first, so the
simulation and preprocessing of a large study start early, and among equals the one of the
study that has had the fewest stages started (so that no study's long analysis waits for
every short one of the studies before it: how long a stage takes is not known before it
runs), then in study and stage order.

A worker builds the study's stages once and runs the stage as the main process would
(:func:`pipeline.run.executor.execute`: the same recording of what it reads and writes, the
same manifest). The results do not depend on the number of workers: each stage draws from
its own recorded seed, and a stage's outputs are written only by that stage (a test compares
the bytes of ``--jobs 1`` and ``--jobs 2``). A worker dies with the main process (Linux:
``PR_SET_PDEATHSIG``), so a killed run leaves no process writing into a study; the next run
removes the temporary files it left (:func:`pipeline.lock.clean_temp`).

A run whose stages must run one after the other (one stale stage, ``--only`` an analysis)
runs them in the main process and starts no worker; a stage may then use the CPUs the run
was given for a part of its work computed alongside (:mod:`pipeline.alongside`).
"""

from __future__ import annotations

import logging
import os
import resource
import select
import signal
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from .. import alongside
from .executor import Outcome, Plan, decide, execute, record, start_line, summary, todo
from .hashing import HashCache, code_version, resolved

log = logging.getLogger("boresight.run")

Node = tuple[str, str]  #: (study, stage)

#: the most workers the default picks (each holds one study's tables)
MAX_DEFAULT_JOBS = 4


def default_jobs() -> int:
    """``$BORESIGHT_JOBS`` if set, otherwise the CPUs this process may use, at most
    :data:`MAX_DEFAULT_JOBS`."""
    env = os.environ.get("BORESIGHT_JOBS", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            from ..errors import StudyError

            raise StudyError(
                f"BORESIGHT_JOBS={env!r}: expected a whole number of worker processes",
                key="BORESIGHT_JOBS",
            ) from None
        return max(1, n)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_DEFAULT_JOBS, cpus))


# --------------------------------------------------------------------------- the graph


def graph(plans: list[Plan]) -> dict[Node, set[Node]]:
    """(study, stage) -> the (study, stage) it waits for, over the stages the plans consider."""
    considered = {p.st.name: set(p.order) for p in plans}
    out: dict[Node, set[Node]] = {}
    for p in plans:
        name = p.st.name
        for s in p.order:
            stage = p.stages[s]
            d = {(name, x) for x in stage.deps if x in considered[name]}
            if s == "report":
                d |= {(name, x) for x in p.order if x != "report"}
            for n in stage.declared:
                if "/" in n and not n.startswith("param:"):
                    other, other_an = n.split("/", 1)
                    if f"analysis:{other_an}" in considered.get(other, ()) and other != name:
                        d.add((other, f"analysis:{other_an}"))
            out[(name, s)] = d
    return out


def downstream(deps: dict[Node, set[Node]]) -> dict[Node, int]:
    """Number of nodes that wait, directly or not, for each node (the scheduling priority)."""
    after: dict[Node, set[Node]] = {n: set() for n in deps}
    for n, ds in deps.items():
        for d in ds:
            after[d].add(n)
    memo: dict[Node, set[Node]] = {}

    def reach(n: Node) -> set[Node]:
        if n not in memo:
            memo[n] = set()  # a cycle (never built) ends here
            r: set[Node] = set()
            for m in after[n]:
                r |= {m} | reach(m)
            memo[n] = r
        return memo[n]

    return {n: len(reach(n)) for n in deps}


def width(plans: list[Plan], deps: dict[Node, set[Node]]) -> int:
    """The most stages that could run at once among those that will run (0 if none): the
    largest number of them at one depth of the graph restricted to them."""
    will = {(p.st.name, s) for p in plans for s in todo(p)}
    depth: dict[Node, int] = {}

    def level(n: Node, stack: frozenset = frozenset()) -> int:
        if n not in depth:
            ups = [d for d in deps[n] if d in will and d not in stack]
            depth[n] = 1 + max((level(d, stack | {n}) for d in ups), default=-1)
        return depth[n]

    counts: dict[int, int] = {}
    for n in will:
        counts[level(n)] = counts.get(level(n), 0) + 1
    return max(counts.values(), default=0)


# --------------------------------------------------------------------------- the workers

_WORKER: dict = {}


#: imported once by the fork server, so every worker starts with them (not each its own)
PRELOAD = [
    "numpy",
    "pandas",
    "pyarrow.parquet",
    "scipy.stats",
    "pipeline.report.style",
    "pipeline.run.executor",
    "analyses",
]


def _init_worker(root: str, level: int, run_pid: int) -> None:
    """A worker dies with the run that started it, logs like it and ignores Ctrl-C (the main
    process stops the run)."""
    threading.Thread(target=_end_with, args=(run_pid,), daemon=True).start()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["BORESIGHT_ROOT"] = root
    from ..log import setup_logging

    setup_logging(quiet=level > logging.INFO)
    logging.getLogger("boresight").setLevel(level)


def _end_with(run_pid: int) -> None:
    """End this process as soon as ``run_pid`` has ended (however it ended: killed too), so no
    worker goes on writing into a study whose lock its run no longer holds. The worker's
    parent is the fork server, which outlives the run while a worker holds its pipe."""
    try:
        fd = os.pidfd_open(run_pid)  # Linux 5.3: readable once the process has ended
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])
        os._exit(3)
    while True:  # no pidfd: look every 0.2 s
        try:
            os.kill(run_pid, 0)
        except ProcessLookupError:
            os._exit(3)
        except OSError:
            pass
        time.sleep(0.2)


def _run_in_worker(
    study: str,
    sname: str,
    overrides: dict,
    failures: dict,
    known: dict | None = None,
    code: dict | None = None,
) -> Outcome:
    """Run one stage in this worker; the study's stages are built once per worker (and with
    them the tables its analyses share), for the last two studies it ran. ``known``: file
    hash records of the main process (each is used only while the file's size, times and
    inode are those recorded, so an older one is never taken for a file written since);
    ``code``: the code versions the main process decided the stage's state with."""
    from ..study import load_study
    from .graph import build_stages
    from .hashing import KNOWN_CODE

    cache = _WORKER.get("cache")
    if cache is None:
        cache = _WORKER["cache"] = HashCache()
    if known:
        cache.table.update(known)
    if code:
        KNOWN_CODE.update(code)
    studies = _WORKER.setdefault("studies", {})
    key = (study, repr(sorted(overrides.items())))
    if key not in studies:
        st = load_study(study)
        studies[key] = (st, build_stages(st, overrides, cache))
        while len(studies) > 2:
            studies.pop(next(iter(studies)))
    st, stages = studies[key]
    out = execute(st, stages[sname], cache, failures)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    out.process_cpu_s = ru.ru_utime + ru.ru_stime  # this worker's, since it started
    # the hashes of what it wrote, so the main process need not read those files again
    out.hashes = written_records(cache, out.written_abs)
    return out


def written_records(cache: HashCache, written: list[str]) -> dict:
    """The hash records ``cache`` holds for the files ``written``, and for the files inside
    each written folder (a stage that fills a temporary folder and renames it, as the
    simulation does, has written the folder)."""
    out = {k: cache.table[k] for k in written if k in cache.table}
    folders = [str(resolved(Path(k))).rstrip(os.sep) + os.sep for k in written if os.path.isdir(k)]
    if folders:
        inside = tuple(folders)
        out.update({k: r for k, r in cache.table.items() if k.startswith(inside)})
    return out


# --------------------------------------------------------------------------- the scheduler


def run_plans(
    plans: list[Plan], cache: HashCache, jobs: int, overrides: dict | None = None
) -> None:
    """Run the plans' stages, up to ``jobs`` at once; each plan's :class:`StudyRun` is filled
    in as in a run of one stage after the other."""
    overrides = overrides or {}
    deps = graph(plans)
    spare = 0  # CPUs a stage run here may use alongside (pipeline.alongside)
    if jobs > 1 and width(plans, deps) < 2:
        spare, jobs = jobs - 1, 1
    by_name = {p.st.name: p for p in plans}
    prio = downstream(deps)
    rank = {n: i for i, n in enumerate(deps)}  # study order, then stage order
    started = {p.st.name: 0 for p in plans}  # stages given to a worker, per study
    pending = set(deps)
    finished: set[Node] = set()
    ready: list[Node] = []  # decided to run, waiting for a worker
    running: dict = {}  # future -> node
    t0 = {p.st.name: time.perf_counter() for p in plans}
    left = {p.st.name: len(p.order) for p in plans}
    from ..log import progress

    bar = progress(total=len(deps), desc="studies", unit="stage")
    pool = None
    worker_cpu: dict[int, float] = {}  # worker -> its CPU seconds at its last stage's end

    def finish(n: Node) -> None:
        finished.add(n)
        bar.update(1)
        left[n[0]] -= 1
        if left[n[0]] == 0:
            summary(by_name[n[0]], time.perf_counter() - t0[n[0]])

    def decide_ready() -> None:
        for n in sorted(
            (n for n in pending if deps[n] <= finished), key=lambda n: (-prio[n], rank[n])
        ):
            pending.discard(n)
            plan = by_name[n[0]]
            upstream = any(
                d[0] != n[0] and by_name[d[0]].out.status.get(d[1]) == "ran" for d in deps[n]
            )
            if decide(plan, n[1], cache, upstream_ran=upstream) is None:
                ready.append(n)
            else:
                finish(n)

    try:
        while pending or ready or running:
            decide_ready()
            if jobs == 1:
                while ready:
                    n = ready.pop(0)
                    plan = by_name[n[0]]
                    log.info(start_line(plan, n[1]))
                    with alongside.allow(spare):
                        o = execute(plan.st, plan.stages[n[1]], cache, dict(plan.out.failures))
                    record(plan, n[1], o, cache)
                    finish(n)
                    decide_ready()
                continue
            ready.sort(key=dispatch_key(prio, started, rank))
            while ready and len(running) < jobs:
                if pool is None:
                    pool = _pool(jobs)
                n = ready.pop(0)
                started[n[0]] += 1
                plan = by_name[n[0]]
                log.info(start_line(plan, n[1]))
                roots = plan.stages[n[1]].code
                fut = pool.submit(
                    _run_in_worker,
                    n[0],
                    n[1],
                    overrides,
                    dict(plan.out.failures),
                    cache.table,
                    {roots: code_version(roots)},
                )
                running[fut] = n
            if not running:
                if pending and not ready:  # only a cycle of studies reading each other
                    _break_cycle(pending, deps, finished, rank)
                continue
            _wait_any(running, cache, by_name, finish, worker_cpu)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    if worker_cpu:
        log.info(
            f"{len(worker_cpu)} worker process(es) ran stages: "
            f"{sum(worker_cpu.values()):.1f} CPU s (user + system)"
        )


def dispatch_key(prio: dict[Node, int], started: dict[str, int], rank: dict[Node, int]):
    """The order in which ready stages go to the workers: the most stages waiting for it
    first (``prio``), then the study with the fewest stages started so far, then study and
    stage order (``rank``)."""
    return lambda n: (-prio[n], started[n[0]], rank[n])


def _break_cycle(pending: set, deps: dict, finished: set, rank: dict) -> None:
    """Studies that read each other's results: the first waiting stage stops waiting for the
    other studies (a run one study after the other would run it first, too)."""
    n = min(pending, key=rank.__getitem__)
    deps[n] = {d for d in deps[n] if d in finished or d[0] == n[0]}
    if not deps[n] <= finished:
        deps[n] = {d for d in deps[n] if d in finished}


def warm_up() -> bool:
    """Start the fork server now, so that it imports :data:`PRELOAD` while the main process
    is still planning (the first worker then forks at once instead of waiting for those
    imports); False where there is no fork server. The server is the one :func:`_pool` uses
    later; it ends with the main process."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():
        return False
    from multiprocessing import forkserver

    mp.get_context("forkserver").set_forkserver_preload(PRELOAD)
    forkserver.ensure_running()
    return True


def _pool(jobs: int):
    import concurrent.futures as cf
    import multiprocessing as mp

    from .. import paths

    level = logging.getLogger("boresight").getEffectiveLevel()
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)  # (no effect once warm_up started the server)
    else:  # no fork server (Windows, macOS without it): fresh interpreters
        ctx = mp.get_context("spawn")
    return cf.ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(str(paths.root()), level, os.getpid()),
    )


def _wait_any(running: dict, cache: HashCache, by_name: dict, finish, worker_cpu: dict) -> None:
    """Wait for at least one running stage and record what it gave."""
    import concurrent.futures as cf

    done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
    for fut in _in_order(done, running):
        n = running.pop(fut)
        plan = by_name[n[0]]
        try:
            o = fut.result()
        except Exception as e:  # the worker died (killed, out of memory) or could not start
            msg = f"{type(e).__name__} in the worker process: {e}"
            log.error(f"{n[0]}: {n[1]} failed: {msg}")
            o = Outcome(f"failed: {msg}", msg)
        if o.process_cpu_s:
            worker_cpu[o.process] = max(worker_cpu.get(o.process, 0.0), o.process_cpu_s)
        for k, rec in o.hashes.items():
            cache.table[k] = rec
            cache.dirty = True
        o.written_abs = [p for p in o.written_abs if p not in o.hashes]
        record(plan, n[1], o, cache)
        finish(n)


def _in_order(done: Iterable, running: dict) -> list:
    """The finished futures in the order they were started (a deterministic log)."""
    order = list(running)
    return sorted(done, key=order.index)
