"""The stage graph of a study: which stages it has, what each reads, runs and writes.

Stages of one study, in order::

    simulate    simulated studies only: pipeline.simulate.study.simulate_study -> data/<study>/raw/
    ingest      pipeline.ingest.stage.ingest_study -> data/<study>/ingested/{samples,trials}.parquet
    preprocess  only when an analysis's INPUTS list "preprocessed":
                pipeline.preprocess.stage.preprocess_study -> data/<study>/preprocessed/
    <analysis>  every [[analysis]] of study.toml: analyses.run_analysis(study, name, table)
                (parameters resolved and checked, inputs read through pipeline.contract.Inputs)
                -> data/<study>/results/<analysis>.{parquet,json} + figures
    report      pipeline.report.html.render_study -> reports/<study>/index.html, results.json,
                tables/*.csv

A stage's code version is the hash of the import closure of the modules it runs
(:data:`STAGE_MODULES`, plus the analysis's own module; :mod:`pipeline.run.hashing`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .. import paths
from ..errors import BoresightError, StudyError
from ..study import Study, load_study

#: sections of study.toml that do not change data (only the report shows them)
_REPORT_ONLY = ("analysis", "report")

#: the modules each stage runs; its code version is the hash of their import closure
#: (an analysis adds its own module; a path stands for a module file outside the tree)
STAGE_MODULES: dict[str, tuple[str, ...]] = {
    "simulate": ("pipeline.simulate.study",),
    "ingest": ("pipeline.ingest.stage",),
    "preprocess": ("pipeline.preprocess.stage",),
    "analysis": ("analyses", "pipeline.contract", "pipeline.results"),
    "report": ("pipeline.report.html",),
}


@dataclass
class Stage:
    """One step of a study: what it reads, its parameters, its code, what it writes.

    ``action(failures)`` runs it; ``failures`` are the stages that failed before it in this
    run (the report shows them; the other stages ignore them).
    """

    name: str
    deps: list[str]
    params: dict
    code: tuple[str, ...]
    inputs: Callable[[], list[Path]]  #: files to hash (evaluated when the stage is checked)
    outputs: Callable[[], list[Path]]  #: what it must have written (besides what it did)
    action: Callable[[dict], object]
    label: str = ""
    problem: str = ""  #: why the stage cannot run (unknown analysis, missing stage)
    optional: tuple = ()  #: inputs that may be absent (another study's results)
    declared: tuple = ()  #: an analysis's INPUTS, expanded (what it may read)


def _data_config(st: Study) -> dict:
    """study.toml without the sections that only change the report (analysis list, title)."""
    cfg = {k: v for k, v in st.config.items() if k not in _REPORT_ONLY}
    cfg["study"] = {"name": st.name}
    return cfg


def _files_under(d: Path, pattern: str = "*") -> list[Path]:
    return sorted(p for p in d.glob(pattern) if p.is_file()) if d.is_dir() else []


# --------------------------------------------------------------------------- analyses


def analysis_module_path(name: str) -> Path | None:
    """Source file of a registered analysis (None if unknown)."""
    import analyses

    return analyses.module_path(name)


def analysis_needs(name: str) -> list[str]:
    """``INPUTS`` of an analysis, read from its source without importing it."""
    import analyses

    return analyses.declared_inputs(name, analysis_module_path(name))


def _literal_default(name: str, param: str):
    import analyses

    return analyses.literal_default(name, param, analysis_module_path(name))


def analysis_inputs(table: dict, overrides: dict | None = None) -> list[str]:
    """What one ``[[analysis]]`` reads: its module's ``INPUTS`` (parameter names in braces
    filled in from the table, the command line or the literal default) plus the table's
    ``needs``."""
    from ..contract import expand

    an = table["name"]
    given = {**table, **(overrides or {})}
    out = []
    for n in analysis_needs(an) + [str(x) for x in table.get("needs", [])]:
        if "{" in n:
            n = expand(
                n,
                {
                    k: given[k] if k in given else _literal_default(an, k)
                    for k in re.findall(r"\{(\w+)\}", n)
                },
            )
        if n not in out:
            out.append(n)
    return out


def _code_roots(names: tuple[str, ...], extra: Path | None = None) -> tuple[str, ...]:
    return tuple(names) + ((str(extra),) if extra is not None else ())


# --------------------------------------------------------------------------- stages


def build_stages(st: Study, overrides: dict | None = None, cache=None) -> dict[str, Stage]:
    """The ordered stages of a study (name -> Stage); ``overrides`` are command-line
    parameter values, ``{analysis: {parameter: value}}``; ``cache`` (a
    :class:`~pipeline.run.hashing.HashCache`) hashes what the analyses read."""
    overrides = overrides or {}
    stages: dict[str, Stage] = {}
    name = st.name
    ing = paths.ingested_dir(name)
    pre = paths.preprocessed_dir(name)
    res = paths.results_dir(name)
    cfg = _data_config(st)

    if st.simulated:

        def _simulate(failures):
            from ..simulate.study import simulate_study

            return simulate_study(st)

        stages["simulate"] = Stage(
            "simulate",
            [],
            cfg,
            STAGE_MODULES["simulate"],
            inputs=lambda: [],
            outputs=lambda: [paths.data_dir(name) / "raw"],
            action=_simulate,
            label="simulate raw logs",
        )

    def _raw_inputs():
        from ..contract import raw_inputs

        return raw_inputs(st)

    def _ingest(failures):
        from ..ingest.stage import ingest_study

        return ingest_study(st, quiet=True)

    ingest_params = {k: cfg.get(k) for k in ("design", "tracker")}
    if st.tracker.get("files"):
        stages["ingest"] = Stage(
            "ingest",
            ["simulate"] if st.simulated else [],
            ingest_params,
            STAGE_MODULES["ingest"],
            inputs=_raw_inputs,
            outputs=lambda: [ing / "samples.parquet", ing / "trials.parquet"],
            action=_ingest,
            label="read raw logs",
        )

    # the Parquet tables the analyses of this run read, shared between them (keyed by path,
    # sha256 and columns; it lives as long as these stages)
    from ..contract import TableCache

    tables = TableCache()
    needs: dict[str, list[str]] = {}
    unknown: dict[str, str] = {}
    for a in st.analyses:
        try:
            # the module's INPUTS plus what the study adds (``needs = ["<study>/<analysis>"]``
            # in its [[analysis]] table: results of another study that this one compares with)
            needs[a["name"]] = analysis_inputs(a, overrides.get(a["name"]))
        except StudyError as e:
            unknown[a["name"]] = e.message
    if any("preprocessed" in n for n in needs.values()):

        def _preprocess(failures):
            from ..preprocess.stage import preprocess_study

            return preprocess_study(st)

        pre_params = {k: cfg.get(k) for k in ("design", "tracker", "preprocess", "eye_offset")}
        stages["preprocess"] = Stage(
            "preprocess",
            ["ingest"],
            pre_params,
            STAGE_MODULES["preprocess"],
            inputs=lambda: [ing / "samples.parquet", ing / "trials.parquet"],
            outputs=lambda: _files_under(pre, "*.parquet") or [pre / "eye.parquet"],
            action=_preprocess,
            label="preprocess",
        )

    for a in st.analyses:
        an = a["name"]
        if an in unknown:

            def _unknown(failures, msg=unknown[an]):
                raise StudyError(msg, path=st.toml_path, key="analysis.name")

            stages[f"analysis:{an}"] = Stage(
                f"analysis:{an}",
                [],
                dict(a),
                (),
                inputs=lambda: [],
                outputs=lambda: [],
                action=_unknown,
                label=an,
                problem=unknown[an],
            )
            continue
        deps, ins, missing, optional = [], [], [], []
        given = {**a, **overrides.get(an, {})}
        reads_raw = False
        # "<analysis>?": that analysis's results when this study runs it before this one;
        # otherwise the entry is dropped (the analysis computes what it would have read)
        reads = [
            n[:-1] if n.endswith("?") else n
            for n in needs[an]
            if not n.endswith("?") or f"analysis:{n[:-1]}" in stages
        ]
        for n in reads:
            if n == "raw":
                reads_raw = bool(st.tracker.get("files"))  # listed when checked (simulated
                if st.simulated:  # logs appear during the run)
                    deps.append("simulate")
            elif n.startswith("param:"):
                pname = n.split(":", 1)[1]
                v = given[pname] if pname in given else _literal_default(an, pname)
                if v not in (None, ""):
                    p = st.folder / str(v)
                    ins.append(p)
                    optional.append(p)
            elif n == "ingested":
                deps.append("ingest")
                ins += [ing / "samples.parquet", ing / "trials.parquet"]
            elif n == "preprocessed":
                deps.append("preprocess")
                ins.append(pre)
            elif n in ("none", "study"):
                pass
            elif "/" in n:  # another study's analysis: its envelope, if that study has run
                other, other_an = n.split("/", 1)
                ins.append(paths.results_dir(other) / f"{other_an}.json")
                optional.append(paths.results_dir(other) / f"{other_an}.json")
            else:  # another analysis: its envelope and its table
                deps.append(f"analysis:{n}")
                ins += [res / f"{n}.json", res / f"{n}.parquet"]
        missing = [d for d in deps if d not in stages]
        if missing:
            why = (
                f"needs {', '.join(missing)}, which this study does not have "
                f"(no [tracker].files, or the analysis is not listed before it)"
            )

            def _missing(failures, msg=why):
                raise StudyError(msg, path=st.toml_path, key="analysis")

            stages[f"analysis:{an}"] = Stage(
                f"analysis:{an}",
                [],
                dict(a),
                (),
                inputs=lambda: [],
                outputs=lambda: [],
                action=_missing,
                label=an,
                problem=f"cannot run: needs {', '.join(missing)}",
            )
            continue
        code = _code_roots(STAGE_MODULES["analysis"], analysis_module_path(an))
        params = {"analysis": dict(a), "study": cfg}
        if overrides.get(an):
            params["command_line"] = dict(overrides[an])

        def _outputs(an=an):
            outs = [res / f"{an}.json", res / f"{an}.parquet"]
            try:
                with open(res / f"{an}.json", encoding="utf-8") as f:
                    figs = json.load(f).get("figures", [])
                outs += [paths.reports_dir(name) / p for p in figs]
            except (OSError, ValueError):
                pass
            return outs

        # defaults bind this loop's values (copies, never mutated)
        def _analysis(failures, an=an, table=dict(a), declared=list(reads)):  # noqa: B006
            import analyses

            from ..contract import Inputs
            from ..results import write_result

            inputs = Inputs(
                st, declared, sha=cache.sha if cache is not None else None, tables=tables
            )
            result = analyses.run_analysis(st, an, table, overrides.get(an), inputs=inputs)
            write_result(result)
            return inputs  # what it read, for the executor's record

        stages[f"analysis:{an}"] = Stage(
            f"analysis:{an}",
            deps,
            params,
            code,
            inputs=lambda ins=ins, raw=reads_raw: list(ins) + (_raw_inputs() if raw else []),
            outputs=_outputs,
            action=_analysis,
            label=an,
            optional=tuple(optional),
            declared=tuple(reads),
        )

    def _report_inputs():
        ins = [ing / "trials.parquet"] if (ing / "trials.parquet").exists() else []
        ins += [
            res / f"{a['name']}.json" for a in st.analyses if (res / f"{a['name']}.json").exists()
        ]
        # the manifests of the other stages: the report prints their code versions, so a
        # stage re-run by new code (whose outputs came out the same bytes) renders it again
        from .manifest import manifest_path

        mans = [manifest_path(name, s) for s in stages if s != "report"]
        return ins + _files_under(pre, "*.parquet") + [m for m in mans if m.exists()]

    def _report(failures):
        from ..report.html import render_study

        render_study(st, failures=dict(failures))

    stages["report"] = Stage(
        "report",
        [s for s in stages if s.startswith("analysis:")],
        {"config": st.config},
        STAGE_MODULES["report"],
        inputs=_report_inputs,
        outputs=lambda: [
            paths.reports_dir(name) / "index.html",
            paths.reports_dir(name) / "results.json",
        ],
        action=_report,
        label="report",
    )
    return stages


def closure(stages: dict[str, Stage], target: str) -> list[str]:
    """``target`` after the stages it depends on, in order."""
    seen: list[str] = []

    def visit(n):
        if n in seen or n not in stages:
            return
        for d in stages[n].deps:
            visit(d)
        seen.append(n)

    visit(target)
    return seen


def study_order(names: list[str]) -> list[str]:
    """``names`` with every study after the studies its analyses read (an ``INPUTS`` entry
    ``"<study>/<analysis>"``), otherwise in the given order."""
    after: dict[str, set] = {}
    for n in names:
        deps = set()
        try:
            st = load_study(n)
            for a in st.analyses:
                try:
                    deps |= {x.split("/", 1)[0] for x in analysis_inputs(a) if "/" in x}
                except BoresightError:
                    pass
        except BoresightError:
            pass
        after[n] = {d for d in deps if d in names and d != n}
    out: list[str] = []

    def visit(n, stack=()):
        if n in out or n in stack:
            return
        for d in sorted(after.get(n, ())):
            visit(d, stack + (n,))
        out.append(n)

    for n in names:
        visit(n)
    return out
