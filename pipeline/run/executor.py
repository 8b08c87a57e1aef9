"""The executor: run the stages of a study that are not up to date, one study at a time.

A run of a study holds the study's lock (``data/<study>/.lock``, an advisory ``flock``): a
second run of the same study exits with status 2 ("study X is being run by process N") or,
with ``wait``, waits for it. Holding the lock, it first removes the temporary files a killed
run left inside ``data/<study>/`` and ``reports/<study>/`` (only the project's own temporary
names, :func:`pipeline.store.is_temp_name`). While a stage runs, the files it opens and
writes are recorded (a Python audit hook, plus what an analysis read through its
:class:`~pipeline.contract.Inputs`): the writes become the outputs of its manifest, the reads
are kept in :attr:`StudyRun.opened`. A failing stage does not stop the others; the report
stage gets the failures as its argument.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .. import paths
from ..errors import BoresightError, StudyError, in_file
from ..fileaudit import EVENTS, file_event
from ..lock import clean_temp, study_lock
from ..study import Study, all_studies, load_study
from .graph import Stage, build_stages, closure, study_order
from .hashing import SRC_ROOT, HashCache, src_rel
from .manifest import check_stage, manifest_path, write_manifest

log = logging.getLogger("boresight.run")


class RunError(BoresightError):
    """One or more stages failed (each is named in the message and in the report)."""


@dataclass
class StudyRun:
    """What happened to one study: stage name -> "ran" | "skipped" | "failed: ..."."""

    study: str
    status: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    #: stage -> project files (under data/, studies/, reports/) it read, root-relative
    opened: dict = field(default_factory=dict)
    #: stage -> project files it wrote, root-relative
    written: dict = field(default_factory=dict)
    #: stage -> id of the process that ran it (a worker's with ``jobs`` > 1)
    process: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- recording


class _Recorder:
    def __init__(self):
        self.read: set[str] = set()
        self.written: set[str] = set()


_RECORDERS: list[_Recorder] = []
_HOOKED = False


def _audit(event: str, args) -> None:
    if not _RECORDERS or event not in EVENTS:
        return
    try:
        got = file_event(event, args)
        if got is not None:
            r = _RECORDERS[-1]
            (r.written if got[1] else r.read).add(got[0])
    except Exception:  # an audit hook must never fail the code it watches
        pass


@contextlib.contextmanager
def _recording():
    global _HOOKED
    if not _HOOKED:
        sys.addaudithook(_audit)
        _HOOKED = True
    r = _Recorder()
    _RECORDERS.append(r)
    try:
        yield r
    finally:
        _RECORDERS.remove(r)


# --------------------------------------------------------------------------- running


def stage_states(st: Study, stages: dict[str, Stage], cache: HashCache) -> list[tuple[str, str]]:
    """(stage, state) for each stage; a stage after a stale one is stale too."""
    rows, stale = [], set()
    for sname, stage in stages.items():
        fresh, why, _ = check_stage(st, stage, cache)
        up = [d for d in stage.deps if d in stale]
        if fresh and up:
            fresh, why = False, f"stale after {up[0]}"
        if not fresh:
            stale.add(sname)
        rows.append((sname, why))
    return rows


def study_status(name: str, cache: HashCache | None = None) -> list[tuple[str, str]]:
    """(stage, state) for each stage of a study; a stage after a stale one is stale too."""
    cache = cache or HashCache()
    st = load_study(name)
    return stage_states(st, build_stages(st), cache)


def run_study(
    name: str,
    only: str | None = None,
    force: bool = False,
    cache: HashCache | None = None,
    overrides: dict | None = None,
    wait: bool = False,
) -> StudyRun:
    """Run the stages of one study that are not up to date.

    Parameters
    ----------
    name : str
        Study folder name under studies/ (or a folder path).
    only : str, optional
        An analysis name: re-run it (always), the stages it needs if stale, and the report.
    force : bool
        Re-run every stage.
    overrides : dict, optional
        Command-line parameter values, ``{analysis: {parameter: value}}``.
    wait : bool
        Wait for another run of the same study instead of refusing.
    """
    st = load_study(name)
    own_cache = cache is None
    cache = cache or HashCache()
    with study_lock(st.name, wait=wait):
        clean_temp(st.name)
        # a run refused before any stage (a bad parameter, an unknown --only) raises here and
        # saves nothing, not even the file hashes it computed: it leaves no file behind
        out = _run_locked(st, only, force, cache, overrides)
        if own_cache:
            cache.save()
        return out


@dataclass
class Plan:
    """What one run of one study will do, decided under its lock before any stage runs."""

    st: Study
    stages: dict[str, Stage]
    order: list[str]  #: the stages considered, dependencies first
    forced: set[str]
    states: dict[str, str]  #: stage -> state when the run started ("up to date" or why not)
    out: StudyRun
    why: dict[str, str] = field(default_factory=dict)  #: stage -> why it runs


def _plan(st: Study, only, force, cache: HashCache, overrides) -> Plan:
    """The stages of ``st`` this run considers, refused (StudyError) before anything is
    computed when ``only`` is not an analysis of the study or a parameter is wrong."""
    from ..validate import check_parameters

    stages = build_stages(st, overrides, cache)
    if only is not None:
        key = f"analysis:{only}"
        if key not in stages:
            raise StudyError(
                f"{only!r} is not an analysis of {st.name} "
                f"({', '.join(a['name'] for a in st.analyses) or 'none'})",
                path=st.toml_path,
                key="analysis",
            )
        order = closure(stages, key) + ["report"]
        forced = {key}
    else:
        order = list(stages)
        forced = set(stages) if force else set()
    # a misspelt or mistyped parameter is refused before anything is computed (only the
    # analyses that will run are checked: the others ran with this study.toml and code)
    states = dict(stage_states(st, stages, cache))
    # (with --only, the stale analyses outside its closure do not run: not checked, not
    # imported)
    todo = [s for s in order if s in forced or states[s] != "up to date"]
    problems = check_parameters(
        st, overrides, only=[s.split(":", 1)[1] for s in todo if s.startswith("analysis:")]
    )
    if problems:
        raise StudyError(
            f"{len(problems)} problem(s) in the analysis parameters:\n  " + "\n  ".join(problems)
        )
    return Plan(st, stages, order, forced, states, StudyRun(st.name))


def todo(plan: Plan) -> list[str]:
    """The stages of ``plan.order`` that will run unless an earlier one fails."""
    return [s for s in plan.order if s in plan.forced or plan.states[s] != "up to date"]


def decide(plan: Plan, sname: str, cache: HashCache, upstream_ran: bool = False) -> str | None:
    """Before ``sname`` runs (its dependencies have finished): "skipped", "not run: ..." or
    None (it runs); the status is recorded. ``upstream_ran``: a stage of another study that
    this one reads ran in this run."""
    out, stage = plan.out, plan.stages[sname]
    bad = [d for d in stage.deps if out.status.get(d, "").startswith(("failed", "not run"))]
    if bad and sname != "report":
        out.status[sname] = f"not run: {bad[0]} failed"
        out.failures[sname] = out.status[sname]
        return out.status[sname]
    if (
        sname not in plan.forced
        and plan.states[sname] == "up to date"
        and not upstream_ran
        and all(v == "skipped" for v in out.status.values())
    ):
        # checked when the run started, under this lock, and no stage has run (or failed)
        # since
        out.status[sname] = "skipped"
        return "skipped"
    fresh, why, _ = check_stage(plan.st, stage, cache)
    if fresh and sname not in plan.forced:
        out.status[sname] = "skipped"
        return "skipped"
    plan.why[sname] = "forced" if sname in plan.forced else why
    return None


@dataclass
class Outcome:
    """What running one stage gave: its status, seconds and the project files it touched."""

    status: str
    failure: str = ""
    seconds: float = 0.0
    opened: list = field(default_factory=list)  #: root-relative project files read
    written: list = field(default_factory=list)  #: root-relative project files written
    written_abs: list = field(default_factory=list)  #: every file written (absolute)
    hashes: dict = field(default_factory=dict)  #: hash-cache records of written files
    process: int = field(default_factory=os.getpid)  #: the process that ran it
    process_cpu_s: float = 0.0  #: a worker's CPU seconds since it started, at the stage's end


def execute(st: Study, stage: Stage, cache: HashCache, failures: dict) -> Outcome:
    """Run one stage, recording what it opens and writes, and write its manifest (a failed
    stage writes none; a report with failures removes its old one). Never raises for the
    stage's own errors: they are the outcome."""
    sname = stage.name
    t0 = time.perf_counter()
    try:
        with _recording() as rec, in_file(st.toml_path):
            ret = stage.action(dict(failures))
    except BoresightError as e:
        log.error(f"{st.name}: {sname} failed: {e}")
        return Outcome(f"failed: {e}", str(e))
    except Exception as e:  # an analysis bug must not hide the other results
        own = [
            f
            for f in traceback.extract_tb(e.__traceback__)
            if Path(f.filename).is_relative_to(SRC_ROOT) and ".venv" not in Path(f.filename).parts
        ]
        where = f" (at {src_rel(Path(own[-1].filename))}:{own[-1].lineno})" if own else ""
        msg = f"{type(e).__name__}: {e}{where}"
        log.error(f"{st.name}: {sname} failed: {msg}")
        log.debug(traceback.format_exc())
        return Outcome(f"failed: {msg}", msg)
    seconds = time.perf_counter() - t0
    read = set(rec.read) | set(getattr(ret, "opened_paths", ()))
    # and what a process working alongside the stage wrote for it (pipeline.alongside)
    written = set(rec.written) | {str(p) for p in getattr(ret, "written_paths", ())}
    for p in written:  # a rewritten file is hashed again
        cache.forget(Path(p))
    if sname != "report" or not failures:
        write_manifest(st, stage, cache, {Path(p) for p in written})
    elif manifest_path(st.name, "report").exists():
        manifest_path(st.name, "report").unlink()  # re-render once the failure is fixed
    return Outcome(
        "ran",
        seconds=seconds,
        opened=_project_files(read),
        written=_project_files(written),
        written_abs=sorted(written),
    )


def record(plan: Plan, sname: str, o: Outcome, cache: HashCache) -> None:
    """Enter a stage's outcome into its study's run (and forget the hashes of what it
    wrote, which a worker process may have written)."""
    out = plan.out
    out.status[sname] = o.status
    out.process[sname] = o.process
    if o.failure:
        out.failures[sname] = o.failure
        return
    out.seconds[sname] = o.seconds
    log.info(f"{plan.st.name}: {plan.stages[sname].label or sname} done in {o.seconds:.1f} s")
    out.opened[sname] = o.opened
    out.written[sname] = o.written
    for p in o.written_abs:
        cache.forget(Path(p))


def start_line(plan: Plan, sname: str) -> str:
    stage = plan.stages[sname]
    return f"{plan.st.name}: {stage.label or sname} ({plan.why[sname]})"


def summary(plan: Plan, seconds: float) -> None:
    out = plan.out
    ran = [s for s, v in out.status.items() if v == "ran"]
    log.info(
        f"{plan.st.name}: {len(ran)} stage(s) ran, "
        f"{sum(v == 'skipped' for v in out.status.values())} up to date, "
        f"{len(out.failures)} failed ({seconds:.1f} s)"
    )


def _run_locked(st: Study, only, force, cache: HashCache, overrides) -> StudyRun:
    plan = _plan(st, only, force, cache, overrides)
    t_all = time.perf_counter()
    from ..log import progress

    bar = progress(plan.order, desc=st.name, unit="stage")
    try:
        for sname in bar:
            bar.set_postfix_str(sname.replace("analysis:", ""), refresh=False)
            if decide(plan, sname, cache) is not None:
                continue
            log.info(start_line(plan, sname))
            o = execute(st, plan.stages[sname], cache, dict(plan.out.failures))
            record(plan, sname, o, cache)
    finally:
        bar.close()
    summary(plan, time.perf_counter() - t_all)
    return plan.out


def _project_files(files) -> list[str]:
    """The files of ``files`` inside the project's data/, studies/ and reports/, root-relative
    (the source tree and libraries are left out)."""
    root = paths.root()
    bases = [root / "data", root / "studies", root / "reports"]
    out = set()
    for p in files:
        p = Path(p).resolve()
        if p.is_file() and any(p.is_relative_to(b) for b in bases):
            out.add(p.relative_to(root).as_posix())
    return sorted(out)


def run_all(
    names: list[str] | None = None,
    only: str | None = None,
    force: bool = False,
    overrides: dict | None = None,
    wait: bool = False,
    jobs: int = 1,
) -> list[StudyRun]:
    """Run several studies (default: all), write reports/index.html, raise RunError at the end
    if any stage failed. With ``jobs`` > 1 the stages of all the studies are run up to
    ``jobs`` at once in worker processes (:mod:`pipeline.run.parallel`); the results are the
    same."""
    names = study_order(all_studies() if names is None else names)
    cache = HashCache()
    runs: list[StudyRun] = []
    ran = False  # a study got past its checks (otherwise nothing is saved: see run_study)
    try:
        if jobs > 1:
            runs, ran = _run_together(names, only, force, overrides, wait, cache, jobs)
        else:
            for n in names:
                try:
                    runs.append(
                        run_study(
                            n, only=only, force=force, cache=cache, overrides=overrides, wait=wait
                        )
                    )
                    ran = True
                except BoresightError as e:
                    runs.append(_refused(n, e, names))
        from ..report.html import render_index

        render_index()
    finally:
        if ran:
            cache.save()
    failed = [f"{r.study}/{s.replace('analysis:', '')}" for r in runs for s in r.failures]
    if failed:
        err = RunError(
            f"{len(failed)} stage(s) failed: {', '.join(failed)} (messages above; "
            f"also in reports/<study>/index.html)"
        )
        err.runs = runs
        raise err
    return runs


def first_run(study: str) -> bool:
    """The study's report has never been built in this project root (every stage will run)."""
    return not manifest_path(study, "report").is_file()


def _refused(name: str, e: BoresightError, names: list[str]) -> StudyRun:
    """The run of a study refused before its stages (re-raised when it is the only one)."""
    if len(names) == 1:
        raise e
    log.error(f"{name}: {e}")
    r = StudyRun(name)
    r.failures["study"] = str(e)
    return r


def _run_together(names, only, force, overrides, wait, cache: HashCache, jobs: int):
    """The studies' locks are taken in ``names`` order (two runs of ``--all --wait`` cannot
    wait for each other) and held until every stage has finished."""
    from .parallel import run_plans, warm_up

    runs: list[StudyRun] = []
    plans: list[Plan] = []
    if len(names) > 1 and (force or any(first_run(n) for n in names)):
        # stages of several studies will run in workers: their fork server imports while the
        # studies are planned here (on a re-run, planning decides whether any worker is needed)
        warm_up()
    with contextlib.ExitStack() as locks:
        for n in names:
            try:
                st = load_study(n)
                locks.enter_context(study_lock(st.name, wait=wait))
                clean_temp(st.name)
                plan = _plan(st, only, force, cache, overrides)
            except BoresightError as e:
                runs.append(_refused(n, e, names))
                continue
            plans.append(plan)
            runs.append(plan.out)
        run_plans(plans, cache, jobs, overrides)
    return runs, bool(plans)
