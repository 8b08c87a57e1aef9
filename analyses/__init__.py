"""Analyses of the thesis, one module each (what a reviewer reads).

Each module declares what it takes (:mod:`pipeline.contract`)::

    NAME = "settling_trend"
    INPUTS = ["preprocessed"]                  # a literal list, read without importing
    PARAMETERS = (Param("bins", int, 10, "number of settling bins", min=1), ...)

    def run(study, params, inputs) -> pipeline.results.AnalysisResult: ...

``params`` are the resolved values (defaults < study.toml < command line), ``inputs`` a
:class:`pipeline.contract.Inputs` that reads the declared inputs. :data:`REGISTRY` maps the
name used in a study's ``[[analysis]]`` table to the module; :func:`run_analysis` resolves the
parameters and calls ``run`` as the runner does.
"""

from __future__ import annotations

import ast
import copy
import importlib
from pathlib import Path

#: analysis name -> module under analyses/
REGISTRY: dict[str, str] = {}
REGISTRY.update(
    {n: n for n in ("aiming_precision", "sway_compensation", "aiming_accuracy", "circularity")}
)
REGISTRY.update(
    {
        n: n
        for n in (
            "dlt_sensitivity",
            "depth_equivalence",
            "spaam_patterns",
            "seated_spaam",
            "pinhole_misfit",
            "calibration_design",
        )
    }
)
REGISTRY.update(
    {
        n: n
        for n in (
            "sway_conditions",
            "settling_trend",
            "weibull_precision",
            "eye_offset_sensitivity",
        )
    }
)
REGISTRY.update({n: n for n in ("sway_spectrum", "sway_diffusion", "sway_reliability")})
REGISTRY.update({n: n for n in ("spaam_sessions", "calibration_methods")})

_HERE = Path(__file__).resolve().parent


def _unknown(name: str):
    from pipeline.errors import StudyError

    return StudyError(
        f"unknown analysis {name!r}; known analyses: {', '.join(sorted(REGISTRY)) or 'none'}",
        key="analysis.name",
    )


def get(name: str):
    if name not in REGISTRY:
        raise _unknown(name)
    return importlib.import_module(f"analyses.{REGISTRY[name]}")


def module_path(name: str) -> Path | None:
    """Source file of a registered analysis (None if unknown)."""
    mod = REGISTRY.get(name)
    if mod is None:
        return None
    return _HERE / (mod.replace(".", "/") + ".py")


#: what :func:`_source_facts` read from an analysis's source, keyed by the source text itself
#: (so an edited file is parsed again, whatever its times say)
_SOURCE_FACTS: dict[str, tuple] = {}

#: an INPUTS assignment that is not a literal (or no assignment): import the module instead
_NOT_LITERAL = object()


def _source_facts(p: Path) -> tuple:
    """``(inputs, defaults)`` of the analysis source ``p``, parsed once per process and text.

    ``inputs``: the literal value of the first top-level ``INPUTS = [...]``, or
    :data:`_NOT_LITERAL`. ``defaults``: ``{parameter: default}`` for every ``Param(name,
    type, default, ...)`` call whose name is a string, the first one in :func:`ast.walk`
    order that gives a default (a third argument or ``default=``); None where that default
    is not a literal. Workers build the stages of several studies in turn; each used to
    parse every analysis's source again (about 1 CPU s over a ``make all``)."""
    text = p.read_text(encoding="utf-8")
    facts = _SOURCE_FACTS.get(text)
    if facts is not None:
        return facts
    tree = ast.parse(text)
    inputs = _NOT_LITERAL
    for node in tree.body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else [node.target]
            if isinstance(node, ast.AnnAssign) and node.value
            else []
        )
        if any(isinstance(t, ast.Name) and t.id == "INPUTS" for t in targets):
            try:
                inputs = [str(x) for x in ast.literal_eval(node.value)]
            except ValueError:
                pass
            break
    defaults: dict = {}
    for node in ast.walk(tree):
        if not (
            isinstance(node, ast.Call)
            and getattr(node.func, "id", "") == "Param"
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            continue
        name = node.args[0].value
        if name in defaults:
            continue
        given = node.args[2] if len(node.args) > 2 else None
        if given is None:
            given = next((kw.value for kw in node.keywords if kw.arg == "default"), None)
        if given is None:
            continue  # no default in this call: a later one may give it
        try:
            defaults[name] = ast.literal_eval(given)
        except ValueError:
            defaults[name] = None
    facts = _SOURCE_FACTS[text] = (inputs, defaults)
    return facts


def declared_inputs(name: str, path: Path | None = None) -> list[str]:
    """``INPUTS`` of an analysis, read from its source without importing it (imports of the
    statistics stack cost seconds); falls back to importing when it is not a literal."""
    from pipeline.errors import StudyError

    p = path or module_path(name)
    if p is None:
        raise _unknown(name)
    if not p.is_file():
        raise StudyError(
            f"analysis {name!r} is registered but its module {p.name} is missing",
            key="analysis.name",
        )
    inputs = _source_facts(p)[0]
    if inputs is not _NOT_LITERAL:
        return list(inputs)
    try:
        mod = get(name)
    except StudyError:
        raise
    except Exception as e:
        raise StudyError(
            f"analysis {name!r} cannot be imported: {type(e).__name__}: {e}", key="analysis.name"
        ) from None
    return [str(x) for x in getattr(mod, "INPUTS", ["ingested"])]


def literal_default(name: str, param: str, path: Path | None = None):
    """The default of ``Param(param, type, default, ...)`` as written in the analysis's own
    source (a literal), without importing it; None when absent or not a literal."""
    p = path or module_path(name)
    if p is None or not p.is_file():
        return None
    return copy.deepcopy(_source_facts(p)[1].get(param))


def parameters(name: str) -> tuple:
    """The ``PARAMETERS`` table of an analysis."""
    return tuple(getattr(get(name), "PARAMETERS", ()))


def describe(name: str, markdown: bool = False) -> str:
    """The parameters and inputs of an analysis, from its PARAMETERS and INPUTS."""
    from pipeline.contract import describe as rows_of

    mod = get(name)
    doc = (mod.__doc__ or "").strip().splitlines()
    rows = rows_of(getattr(mod, "PARAMETERS", ()))
    inputs = declared_inputs(name)
    if markdown:
        lines = [
            f"**`{name}`** ({doc[0] if doc else ''}) reads "
            f"{', '.join(f'`{x}`' for x in inputs) or 'nothing'}.",
            "",
            "| parameter | type | default | meaning |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| `{r['name']}` | {r['type']} | {r['default'].replace('|', '/')} | "
            f"{r['doc'].replace('|', '/')} |"
            for r in rows
        ]
        return "\n".join(lines)
    lines = [
        f"{name}: {doc[0] if doc else ''}",
        f"inputs: {', '.join(inputs) or 'none'}",
        f"parameters ([[analysis]] table of study.toml, or --param {name}.<name>=<value>):",
    ]
    w = max((len(r["name"]) for r in rows), default=0)
    for r in rows:
        lines.append(f"  {r['name']:<{w}}  {r['type']}, default {r['default']}")
        lines.append(f"  {'':<{w}}  {r['doc']}")
    return "\n".join(lines)


def run_analysis(
    study,
    name: str,
    table: dict | None = None,
    overrides: dict | None = None,
    inputs=None,
    sha=None,
):
    """Resolve the parameters of ``name`` (defaults < ``table``, the ``[[analysis]]`` table,
    < ``overrides``), check them, and run it; returns its :class:`AnalysisResult` with the
    resolved parameters and the files it read as provenance."""
    from pipeline.contract import Inputs, resolve

    mod = get(name)
    table = dict(table or {"name": name})
    params = resolve(
        getattr(mod, "PARAMETERS", ()),
        study,
        table,
        overrides,
        analysis=name,
        key=f"analysis.{name}",
    )
    if inputs is None:
        declared = declared_inputs(name, Path(mod.__file__)) + [
            str(x) for x in table.get("needs", [])
        ]
        inputs = Inputs(study, declared, params, sha=sha)
    else:
        inputs.params = dict(params)
    result = mod.run(study, params, inputs)
    result.parameters = {**params, **(result.parameters or {})}
    result.inputs = inputs.provenance()
    return result
