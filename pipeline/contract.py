"""The analysis contract: what an analysis takes (``PARAMETERS``, ``INPUTS``) and how it gets it.

Every module under ``analyses/`` declares, at its top::

    NAME = "sway_conditions"
    INPUTS = ["preprocessed"]
    PARAMETERS = (
        Param("n_boot", int, 2000, "bootstrap resamples of every interval", min=1),
        Param("viewing", str, "viewing", "the viewing-condition factor", factor=True),
        Param("eyes_closed", str, "EyesClosed", "its eyes-closed level", level_of="viewing"),
        Param("seed", int, 0, "base seed", default_from="simulate.seed"),
    )

    def run(study, params, inputs) -> AnalysisResult: ...

``INPUTS`` is a literal list (the runner reads it without importing the module) of

- ``"ingested"`` (``data/<study>/ingested/{samples,trials}.parquet``),
- ``"preprocessed"`` (the folder ``data/<study>/preprocessed/``),
- ``"raw"`` (the study's raw logs, with every file beside them such as sidecars),
- ``"<analysis>"`` (the result envelope and table of an earlier analysis of the same study),
- ``"<analysis>?"`` (the same when the study runs that analysis before this one; otherwise the
  runner drops the entry and the analysis computes what it would have read),
- ``"<study>/<analysis>"`` (another study's result envelope; absent until that study ran),
- ``"param:<name>"`` (a file or folder named by a ``Path`` parameter, relative to the study
  folder).

An entry may name parameters in braces, ``"{hud_study}/{hud_analysis}"``: their values (a
default must then be a literal in the module) fill it in.

A :class:`Param` value is resolved by :func:`resolve`, the one merge helper: its ``default``
< the first of its ``default_from`` study.toml keys that is present < the ``[[analysis]]``
table < the command line (``boresight run <study> --param <analysis>.<name>=<value>``). Every
value is checked against its type, ``choices``, ``min``/``max``, ``factor`` (names a design
factor) and ``level_of`` (a level of the factor named by another parameter); an unknown key
gets a "did you mean". ``run`` receives the resolved values as a plain dict and an
:class:`Inputs` through which it reads its declared inputs (and nothing else).
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import StudyError

#: keys of an ``[[analysis]]`` table that are not parameters of the analysis
RESERVED = ("name", "needs")

#: fields of a study that name rows without being design factors
ID_FIELDS = ("subject", "session", "repetition", "run")


@dataclass(frozen=True)
class Param:
    """One analysis parameter.

    ``type`` is ``int``, ``float``, ``bool``, ``str``, ``dict``, ``Path`` (a file or folder
    relative to the study folder; also list it in ``INPUTS`` as ``"param:<name>"``),
    ``list[X]`` or a union such as ``float | list[float]``. A ``None`` default means "not
    set" (``None`` is then a valid value). ``default`` may be a function of the study, with
    ``default_doc`` saying what it computes.
    """

    name: str
    type: Any
    default: Any = None
    doc: str = ""
    choices: tuple = ()
    factor: bool = False  #: the value names a design factor (or an id field)
    level_of: str = ""  #: the value is a level of the factor this parameter names
    min: float | None = None
    max: float | None = None
    default_from: str | tuple[str, ...] = ()  #: study.toml keys that override the default
    default_doc: str = ""

    def default_value(self, study) -> Any:
        keys = (self.default_from,) if isinstance(self.default_from, str) else self.default_from
        for k in keys:
            v = _dotted(study.config if study is not None else {}, k)
            if v is not None:
                return v
        if callable(self.default):
            return self.default(study)
        return self.default

    def describe_default(self) -> str:
        keys = (self.default_from,) if isinstance(self.default_from, str) else self.default_from
        base = self.default_doc or ("(not set)" if self.default is None else repr(self.default))
        if keys:
            return (
                " or ".join(f"[{k.rsplit('.', 1)[0]}].{k.rsplit('.', 1)[-1]}" for k in keys)
                + f", else {base}"
            )
        return base


def did_you_mean(x: str, options) -> str:
    """``"; did you mean 'n_boot'?"`` for the closest of ``options`` (case-insensitive), or
    ``""``."""
    options = [str(o) for o in options]
    low = {o.lower(): o for o in options}
    near = difflib.get_close_matches(str(x).lower(), list(low), n=1, cutoff=0.6)
    return f"; did you mean {low[near[0]]!r}?" if near else ""


def _dotted(cfg: Mapping, key: str):
    cur: Any = cfg
    for part in key.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


def type_name(tp) -> str:
    """``float | list[float]`` -> ``"float or list of float"``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is list:
        (arg,) = typing.get_args(tp) or (Any,)
        return f"list of {type_name(arg)}"
    if tp is Path:
        return "path"
    if tp is dict:
        return "table"
    return getattr(tp, "__name__", str(tp))


def _coerce(value, tp):
    """(ok, value) for ``value`` against ``tp``; ints pass as floats, lists stay lists."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for a in typing.get_args(tp):
            ok, v = _coerce(value, a)
            if ok:
                return True, v
        return False, value
    if origin is list:
        if not isinstance(value, (list, tuple)):
            return False, value
        (arg,) = typing.get_args(tp) or (Any,)
        out = []
        for x in value:
            ok, v = _coerce(x, arg)
            if not ok:
                return False, value
            out.append(v)
        return True, out
    if tp is Any:
        return True, value
    if tp is type(None):
        return value is None, value
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return ok, float(value) if ok else value
    if tp is str:
        return isinstance(value, str), value
    if tp is Path:
        return isinstance(value, str) and value != "", value
    if tp is dict:
        return isinstance(value, Mapping), dict(value) if isinstance(value, Mapping) else value
    return isinstance(value, tp), value


def _numbers(v):
    if isinstance(v, (list, tuple)):
        for x in v:
            yield from _numbers(x)
    elif isinstance(v, (int, float)) and not isinstance(v, bool):
        yield v


def _factor_levels(study, factor: str) -> list[str] | None:
    if study is None:
        return None
    facs = study.factors
    return facs.get(factor)


def check(
    parameters: Sequence[Param],
    study,
    table: Mapping,
    overrides: Mapping | None = None,
    analysis: str = "analysis",
    key: str = "analysis",
) -> tuple[dict, list[tuple[str, str]]]:
    """Resolve and check the parameters of one analysis: (values, problems).

    ``table`` is the ``[[analysis]]`` table, ``overrides`` the command-line values; each
    problem is ``(dotted key, what was expected)`` with ``key`` as the prefix.
    """
    overrides = dict(overrides or {})
    by_name = {p.name: p for p in parameters}
    problems: list[tuple[str, str]] = []
    given: dict = {}
    for src in (table, overrides):
        for k, v in src.items():
            if k in RESERVED:
                continue
            if k not in by_name:
                hint = did_you_mean(k, by_name)
                known = ", ".join(sorted(by_name)) or "none"
                problems.append(
                    (f"{key}.{k}", f"unknown parameter of {analysis}{hint} (parameters: {known})")
                )
                continue
            given[k] = v
    values: dict = {}
    for p in parameters:
        explicit = p.name in given
        v = given[p.name] if explicit else p.default_value(study)
        where = f"{key}.{p.name}"
        if v is None and (p.default is None or not explicit):
            values[p.name] = None
            continue
        ok, cv = _coerce(v, p.type)
        if not ok:
            src = "" if explicit else " (from the study's defaults)"
            problems.append(
                (where, f"expected {type_name(p.type)}, got {type(v).__name__} {v!r}{src}")
            )
            values[p.name] = v
            continue
        values[p.name] = cv
        if p.choices:
            bad = [x for x in (cv if isinstance(cv, list) else [cv]) if x not in p.choices]
            if bad:
                problems.append(
                    (where, f"expected one of {', '.join(map(repr, p.choices))}, got {bad[0]!r}")
                )
        for x in _numbers(cv):
            if p.min is not None and x < p.min:
                problems.append((where, f"expected at least {p.min:g}, got {x!r}"))
                break
            if p.max is not None and x > p.max:
                problems.append((where, f"expected at most {p.max:g}, got {x!r}"))
                break
        if explicit and p.factor and study is not None and isinstance(cv, str):
            known = list(study.factors) + list(ID_FIELDS)
            if cv not in known:
                hint = did_you_mean(cv, known)
                problems.append(
                    (
                        where,
                        f"expected a design factor ({', '.join(study.factors)}), got {cv!r}{hint}",
                    )
                )
    for p in parameters:
        if not p.level_of or p.name not in given or values.get(p.name) is None:
            continue
        fac_param = by_name.get(p.level_of)
        factor = values.get(p.level_of) if fac_param else p.level_of
        levels = _factor_levels(study, str(factor))
        if levels is None:
            continue
        for x in values[p.name] if isinstance(values[p.name], list) else [values[p.name]]:
            if str(x) not in levels:
                hint = did_you_mean(str(x), levels)
                problems.append(
                    (
                        f"{key}.{p.name}",
                        f"expected a level of factor {factor!r} "
                        f"({', '.join(levels)}), got {x!r}{hint}",
                    )
                )
    return values, problems


def resolve(
    parameters: Sequence[Param],
    study,
    table: Mapping,
    overrides: Mapping | None = None,
    analysis: str = "analysis",
    key: str = "analysis",
) -> dict:
    """The resolved parameter values; the first problem as a :class:`StudyError`."""
    values, problems = check(parameters, study, table, overrides, analysis, key)
    if problems:
        k, msg = problems[0]
        more = (
            f" (and {len(problems) - 1} more problem(s); boresight validate lists them)"
            if len(problems) > 1
            else ""
        )
        raise StudyError(msg + more, path=getattr(study, "toml_path", None), key=k)
    return values


def describe(parameters: Sequence[Param]) -> list[dict]:
    """One row per parameter: name, type, default, what it means (the docs' one source)."""
    rows = []
    for p in parameters:
        doc = p.doc
        if p.choices:
            doc += f" (one of {', '.join(map(repr, p.choices))})"
        if p.level_of:
            doc += f" (a level of the factor named by `{p.level_of}`)"
        if p.factor:
            doc += " (a design factor)"
        rows.append(
            {"name": p.name, "type": type_name(p.type), "default": p.describe_default(), "doc": doc}
        )
    return rows


# --------------------------------------------------------------------------- inputs


class TableCache:
    """Parquet tables read once while several analyses of a study run in one process.

    An entry is keyed by the file's path, its sha256 (as hashed for the provenance, so a file
    rewritten in between is a different key and is read again) and the columns read; at most
    ``max_entries`` tables are kept, the least recently used is dropped. Each caller gets its
    own shallow copy (pandas copy-on-write: a column it assigns or changes never reaches the
    cached table or another analysis). The runner makes one per study run
    (:func:`pipeline.run.graph.build_stages`); nothing outlives it.
    """

    def __init__(self, max_entries: int = 3):
        from collections import OrderedDict

        self.max_entries = int(max_entries)
        self._tables: OrderedDict = OrderedDict()
        self.hits = 0
        self.reads = 0

    def get(self, path: Path, sha256: str, columns: Sequence[str] | None, read: Callable):
        key = (str(Path(path).resolve()), sha256, None if columns is None else tuple(columns))
        if key in self._tables:
            self._tables.move_to_end(key)
            self.hits += 1
        else:
            self._tables[key] = read()
            self.reads += 1
            while len(self._tables) > self.max_entries:
                self._tables.popitem(last=False)
        return self._tables[key].copy(deep=False)


class Inputs:
    """The declared inputs of one analysis run, read through the runner.

    An analysis reads only through this object (tables of its stages, result envelopes,
    raw files, folders named by its parameters); a path outside its ``INPUTS`` is refused.
    Every file read is recorded (:attr:`opened`) with its sha256 and makes up the provenance.
    ``tables`` (a :class:`TableCache`) shares the tables read by the analyses of one run.
    """

    def __init__(
        self,
        study,
        declared: Sequence[str],
        params: Mapping | None = None,
        sha: Callable[[Path], str] | None = None,
        tables: TableCache | None = None,
    ):
        from . import paths

        self.study = study
        self.declared = tuple(declared)
        self.params = dict(params or {})
        self._sha = sha
        self._tables = tables
        self.opened: dict[str, str] = {}
        self.opened_paths: set[Path] = set()
        #: files written for this analysis by a process working alongside it
        #: (:meth:`alongside`), which the runner's recording of this process does not see
        self.written_paths: set[Path] = set()
        self._data = paths.data_dir(study.name)
        self._root = paths.root()
        self._allowed_key: tuple | None = None  # entries of the kept list of allowed paths
        self._allowed_cache: list[Path] = []

    # ---- what is declared
    def entries(self) -> list[str]:
        """The declared inputs with parameter names in braces filled in."""
        return [expand(n, self.params) for n in self.declared]

    def allowed(self) -> list[Path]:
        """Files and folders this analysis may read."""
        from . import paths

        out: list[Path] = []
        for n in self.entries():
            if n == "ingested":
                out += [
                    paths.ingested_dir(self.study.name) / "samples.parquet",
                    paths.ingested_dir(self.study.name) / "trials.parquet",
                ]
            elif n == "preprocessed":
                out.append(paths.preprocessed_dir(self.study.name))
            elif n == "raw":
                out += raw_inputs(self.study)
            elif n.startswith("param:"):
                p = self.path(n.split(":", 1)[1], record=False)
                if p is not None:
                    out.append(p)
            elif "/" in n:
                other, an = n.split("/", 1)
                out.append(paths.results_dir(other) / f"{an}.json")
            elif n not in ("none", "study"):  # an earlier analysis: its envelope and table
                out += [
                    paths.results_dir(self.study.name) / f"{n}.{x}" for x in ("json", "parquet")
                ]
        return out

    def _allowed_abs(self, fresh: bool = False) -> list[Path]:
        """:meth:`allowed`, absolute, kept for the next check (``raw`` walks the folder of raw
        logs: an analysis reading a hundred of them walked it a hundred times)."""
        key = tuple(self.entries())
        if fresh or self._allowed_key != key:
            self._allowed_cache = [Path(a).absolute() for a in self.allowed()]
            self._allowed_key = key
        return self._allowed_cache

    def _check(self, p: Path) -> Path:
        p = Path(p).absolute()
        for fresh in (False, True):  # not in the kept list: list again before refusing
            for a in self._allowed_abs(fresh):
                if p == a or p.is_relative_to(a):
                    return p
        raise StudyError(
            f"the analysis reads {self._rel(p)}, which is not among its INPUTS "
            f"({', '.join(self.declared) or 'none'})",
            key="INPUTS",
        )

    def _rel(self, p: Path) -> str:
        p = Path(p).absolute()
        for base in (self._data, self._root):
            if p.is_relative_to(base):
                return p.relative_to(base).as_posix()
        return p.as_posix()

    def record(self, p: Path) -> Path:
        """Check that ``p`` is declared and record it as read; returns ``p``."""
        from .store import sha256_tree

        p = self._check(p)
        if p.exists():
            self.opened[self._rel(p)] = (self._sha or sha256_tree)(p)
            self.opened_paths.add(p)
        return p

    # ---- readers
    def file(self, rel: str) -> Path:
        """``data/<study>/<rel>`` (e.g. ``"preprocessed/eye.parquet"``), checked and recorded;
        an :class:`~pipeline.errors.InputError` if it does not exist."""
        from .errors import InputError

        p = self._data / rel
        self._check(p)
        if not p.exists():
            stage = rel.split("/", 1)[0]
            raise InputError(
                f"no {stage} data; run the {stage.rstrip('ed')} stage first "
                f"(boresight run {self.study.name})",
                path=p,
            )
        return self.record(p)

    def exists(self, rel: str) -> bool:
        return (self._data / rel).exists()

    def table(self, rel: str, columns: list[str] | None = None):
        """A Parquet table of this study's data (``"ingested/trials.parquet"``); with
        ``columns`` only those are read (Parquet column projection)."""
        from .store import read_parquet

        p = self.file(rel)
        if self._tables is None:
            return read_parquet(p, columns=columns)
        sha = self.opened[self._rel(p)]
        return self._tables.get(p, sha, columns, lambda: read_parquet(p, columns=columns))

    def columns(self, rel: str) -> list[str]:
        """The column names of a Parquet table of this study's data, from its schema alone
        (checked and recorded like :meth:`file`)."""
        import pyarrow.parquet as pq

        return list(pq.read_schema(self.file(rel)).names)

    def result(self, ref: str) -> dict | None:
        """The envelope of ``"<analysis>"`` or ``"<study>/<analysis>"``; None if not yet run."""
        import json

        from . import paths

        study, an = ref.split("/", 1) if "/" in ref else (self.study.name, ref)
        p = paths.results_dir(study) / f"{an}.json"
        self._check(p)
        if not p.exists():
            return None
        self.record(p)
        with open(p, encoding="utf-8") as f:
            return json.load(f)

    def result_record(self, ref: str) -> dict:
        """``{"path", "sha256"}`` of a result envelope read by :meth:`result`."""
        from . import paths

        study, an = ref.split("/", 1) if "/" in ref else (self.study.name, ref)
        rel = self._rel(paths.results_dir(study) / f"{an}.json")
        return {"path": rel, "sha256": self.opened[rel]}

    def raw_files(self):
        """The study's raw files matched to design cells (:func:`pipeline.study.match_files`);
        each read is recorded when the analysis calls :meth:`record` on it."""
        from .study import match_files

        if "raw" not in self.declared:
            raise StudyError(
                'the analysis reads raw files but does not list "raw" in its INPUTS', key="INPUTS"
            )
        return match_files(self.study)

    def path(self, param: str, record: bool = True) -> Path | None:
        """The file or folder named by a ``Path`` parameter, relative to the study folder and
        inside it (:func:`pipeline.confine.study_path`)."""
        v = self.params.get(param)
        if v in (None, ""):
            return None
        if f"param:{param}" not in self.declared:
            raise StudyError(
                f'parameter {param!r} names a path but INPUTS lacks "param:{param}"', key="INPUTS"
            )
        from .confine import study_path  # inside the study's folders, symlinks resolved

        return study_path(self.study, str(v), f"analysis.{param}")

    def alongside(self, fn: Callable, *args, preload: tuple[str, ...] = (), **kwargs):
        """``fn(receive, *args, **kwargs)`` computed alongside the analysis, in a forked child
        process while the runner has a CPU to spare, otherwise here when its result is asked
        for (:mod:`pipeline.alongside`: the same values either way; ``preload``: modules
        both processes import, imported once before the fork). The files the child wrote
        and read are recorded as this analysis's once its result has been taken."""
        from . import alongside

        inputs = self

        class _Job(alongside.Job):
            def result(self):
                try:
                    return super().result()
                finally:
                    inputs.written_paths.update(Path(p) for p in self.written)
                    inputs.opened_paths.update(Path(p) for p in self.read)

        return _Job(fn, args, kwargs, alongside.spare_cpus() > 0, preload)

    def provenance(self) -> list[dict]:
        """``[{"path", "sha256"}]`` of every file read, sorted."""
        return [{"path": k, "sha256": v} for k, v in sorted(self.opened.items())]


def expand(entry: str, values: Mapping) -> str:
    """``"{hud_study}/{hud_analysis}"`` with the parameter values filled in."""
    if "{" not in entry:
        return entry
    import re

    return re.sub(r"\{(\w+)\}", lambda m: str(values.get(m.group(1), m.group(0))), entry)


def raw_inputs(study) -> list[Path]:
    """What "raw" stands for: every file in the folder of the study's raw logs (its
    pattern's fixed first component, e.g. ``raw/``; sidecars included, names starting with
    ``.`` left out), or, when the pattern starts with a field, the matched files."""
    pat = study.tracker.get("files")
    if not pat:
        return []
    top = pat.split("/")[0] if "/" in pat else ""
    if top and "{" not in top and not any(c in top for c in "*?["):
        base = Path(study.raw_base) / top
        if not base.is_dir():
            return []
        return sorted(
            f
            for f in base.rglob("*")
            if f.is_file()
            and not any(
                part.startswith(".") or part == "__pycache__" for part in f.relative_to(base).parts
            )
        )
    from .study import match_files

    return [rf.path for rf in match_files(study, check=False)]
