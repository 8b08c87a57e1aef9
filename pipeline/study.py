"""Study folders: load ``study.toml``, validate it, and map raw files to design cells.

A study is data, not code. ``load_study`` checks the TOML against
``data_schema/study.schema.json`` and raises :class:`StudyError` naming the file and the dotted
key; ``match_files`` maps raw file names to subjects and factor levels through the
``[tracker].files`` pattern and checks that every file matches and every design cell has data.
"""

from __future__ import annotations

import fnmatch
import glob
import itertools
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import jsonschema

from . import paths
from .confine import config_problems, inside_known, study_folders
from .errors import StudyError
from .schema import load_schema
from .tomlfile import read_toml

#: fields a path pattern may use besides the design factors
ID_FIELDS = ("subject", "session", "repetition", "run")

#: file names next to raw logs that are not logs (BIDS sidecars, notes)
DEFAULT_IGNORE = [
    "*.json",
    "*_channels.tsv",
    "*_scans.tsv",
    "participants.tsv",
    "README*",
    "CHANGES",
    "*.md",
    "truth.parquet",
]


@dataclass
class Study:
    """A loaded, schema-valid study."""

    name: str
    folder: Path
    config: dict
    toml_path: Path

    @property
    def design(self) -> dict:
        return self.config.get("design", {})

    @property
    def tracker(self) -> dict:
        return self.config.get("tracker", {})

    @property
    def simulated(self) -> bool:
        return "simulate" in self.config

    @property
    def raw_base(self) -> Path:
        """Folder the ``files`` pattern is relative to: the study folder, or for simulated
        studies ``data/<study>/`` (raw logs are generated, never committed)."""
        return paths.data_dir(self.name) if self.simulated else self.folder

    @property
    def subjects(self) -> list[str]:
        s = self.design.get("subjects", [])
        if isinstance(s, int):
            return [f"{i + 1:02d}" for i in range(s)]
        return [str(x) for x in s]

    @property
    def factors(self) -> dict[str, list[str]]:
        return {k: [str(v) for v in vals] for k, vals in self.design.get("factors", {}).items()}

    @property
    def between(self) -> dict[str, dict[str, str]]:
        """Between-subjects factors: ``{factor: {subject: level}}`` from ``design.between``."""
        out: dict[str, dict[str, str]] = {}
        for f, groups in self.design.get("between", {}).items():
            out[f] = {str(s): str(lv) for lv, subs in groups.items() for s in subs}
        return out

    @property
    def analyses(self) -> list[dict]:
        return list(self.config.get("analysis", []))

    def reader_options(self) -> dict:
        """The ``[tracker]`` table less the keys ingest itself uses."""
        return {
            k: v
            for k, v in self.tracker.items()
            if k not in ("format", "files", "ignore", "sensor_kinds")
        }


def all_studies() -> list[str]:
    """Study folders under studies/, template excluded, sorted."""
    return sorted(
        p.parent.name
        for p in paths.studies_dir().glob("*/study.toml")
        if p.parent.name != "template"
    )


def load_study(study: str | os.PathLike) -> Study:
    """Load and validate ``studies/<study>/study.toml`` (or a folder path)."""
    folder = paths.study_dir(str(study))
    toml_path = folder / "study.toml"
    if not toml_path.exists() and not toml_path.is_symlink():
        known = sorted(p.parent.name for p in paths.studies_dir().glob("*/study.toml"))
        raise StudyError(
            f"no study.toml; known studies: {', '.join(known) or 'none'}", path=toml_path
        )
    cfg = read_toml(toml_path)
    validate_config(cfg, toml_path)
    name = cfg["study"]["name"]
    if name != folder.name:
        raise StudyError(
            f"study.name is {name!r} but the folder is {folder.name!r}; they must agree",
            path=toml_path,
            key="study.name",
        )
    return Study(name=name, folder=folder, config=cfg, toml_path=toml_path)


def validate_config(cfg: dict, toml_path: os.PathLike | str = "study.toml") -> None:
    """Check a parsed study.toml against the JSON Schema; first error as a StudyError."""
    schema = load_schema("study")
    v = jsonschema.Draft202012Validator(schema)
    errors = sorted(
        v.iter_errors(cfg), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path)))
    )
    if errors:
        e = errors[0]
        key = ".".join(str(p) for p in e.absolute_path) or "(top level)"
        raise StudyError(_explain(e), path=toml_path, key=key)
    _check_between(cfg.get("design", {}), toml_path)
    pat = cfg.get("tracker", {}).get("files")
    if pat is not None:
        fields = pattern_fields(pat)
        known = (
            set(ID_FIELDS)
            | set(cfg.get("design", {}).get("factors", {}))
            | set(cfg.get("design", {}).get("between", {}))
        )
        for f in fields:
            if f not in known:
                raise StudyError(
                    f"pattern field {{{f}}} is neither a design factor nor one of "
                    f"{', '.join(ID_FIELDS)}",
                    path=toml_path,
                    key="tracker.files",
                )
    problems = config_problems(cfg, toml_path)
    if problems:
        raise problems[0]


def _check_between(design: dict, toml_path) -> None:
    """Every subject in exactly one group of each between factor, and only known subjects."""
    subjects = design.get("subjects", [])
    known = (
        {f"{i + 1:02d}" for i in range(subjects)}
        if isinstance(subjects, int)
        else {str(s) for s in subjects}
    )
    for f, groups in design.get("between", {}).items():
        if f in design.get("factors", {}) or f in design.get("within", []):
            raise StudyError(
                f"{f!r} is both a between-subjects factor and a design factor "
                f"varied within subjects",
                path=toml_path,
                key=f"design.between.{f}",
            )
        seen: dict[str, str] = {}
        for lv, subs in groups.items():
            for s in map(str, subs):
                if s in seen:
                    raise StudyError(
                        f"subject {s!r} is in both {seen[s]!r} and {lv!r}",
                        path=toml_path,
                        key=f"design.between.{f}.{lv}",
                    )
                if known and s not in known:
                    raise StudyError(
                        f"subject {s!r} is not in design.subjects",
                        path=toml_path,
                        key=f"design.between.{f}.{lv}",
                    )
                seen[s] = lv
        missing = sorted(known - set(seen))
        if missing:
            raise StudyError(
                f"subject(s) {', '.join(missing)} in no group of {f!r}",
                path=toml_path,
                key=f"design.between.{f}",
            )


def _explain(e: jsonschema.ValidationError) -> str:
    if e.validator == "additionalProperties":
        allowed = sorted(e.schema.get("properties", {}))
        extra = [k for k in e.instance if k not in e.schema.get("properties", {})]
        return (
            f"unknown key {extra[0]!r}; expected one of {', '.join(allowed)}"
            if extra
            else e.message
        )
    if e.validator == "type":
        return f"expected {e.validator_value}, got {type(e.instance).__name__} {e.instance!r}"
    if e.validator == "enum":
        return f"expected one of {', '.join(map(str, e.validator_value))}, got {e.instance!r}"
    if e.validator == "required":
        return e.message.replace("is a required property", "is required")
    return e.message


_FIELD = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")


def pattern_fields(pattern: str) -> list[str]:
    return _FIELD.findall(pattern)


def pattern_regex(pattern: str) -> re.Pattern:
    """Regex with a named group per ``{field}``; a field never spans a ``/``."""
    out, pos, seen = [], 0, set()
    for m in _FIELD.finditer(pattern):
        out.append(re.escape(pattern[pos : m.start()]))
        name = m.group(1)
        out.append(f"(?P={name})" if name in seen else f"(?P<{name}>[^/]+?)")
        seen.add(name)
        pos = m.end()
    out.append(re.escape(pattern[pos:]))
    return re.compile("^" + "".join(out) + "$")


@dataclass
class RawFile:
    path: Path  #: absolute path
    rel: str  #: path relative to the raw base, with /
    fields: dict = field(default_factory=dict)

    @property
    def trial(self) -> str:
        """Trial id: relative path without the raw/ prefix and extension."""
        r = self.rel[4:] if self.rel.startswith("raw/") else self.rel
        return r.rsplit(".", 1)[0] if "." in os.path.basename(r) else r


def expected_cells(study: Study) -> list[dict]:
    """Design cells (subject x factor levels used by the pattern), or ``design.cells``."""
    fields = pattern_fields(study.tracker.get("files", ""))
    subjects = study.subjects
    cells = study.design.get("cells")
    facs = study.factors
    if cells is not None:
        base = [{k: str(v) for k, v in c.items() if k in fields} for c in cells]
    else:
        names = [f for f in fields if f in facs]
        base = [dict(zip(names, combo)) for combo in itertools.product(*(facs[n] for n in names))]
    between = {f: m for f, m in study.between.items() if f in fields}
    if "subject" in fields and subjects:
        return [
            {"subject": s, **b, **{f: m[s] for f, m in between.items() if s in m}}
            for s in subjects
            for b in base
        ]
    return base


def match_files(study: Study, check: bool = True, problems: list | None = None) -> list[RawFile]:
    """Raw files matched to design cells, sorted by path; with ``check`` every raw file must
    match the pattern, every level must be declared and every design cell must have a file.
    With a ``problems`` list every problem is appended to it (a :class:`StudyError` each)
    instead of the first being raised."""

    def fail(err: StudyError) -> None:
        if problems is None:
            raise err
        problems.append(err)

    pattern = study.tracker.get("files")
    if not pattern:
        raise StudyError("no [tracker].files pattern", path=study.toml_path, key="tracker.files")
    base = study.raw_base
    rx = pattern_regex(pattern)
    g = _FIELD.sub("*", pattern)
    top = pattern.split("/")[0] if "/" in pattern else ""
    ignore = DEFAULT_IGNORE + list(study.tracker.get("ignore", []))
    found = sorted(Path(p) for p in glob.glob(str(base / g)))
    from .ingest import FOLDER_FORMATS

    reads = FOLDER_FORMATS.get(study.tracker.get("format"), "file")
    matched: list[RawFile] = []
    folders = study_folders(study)
    known: dict = {}  # folders of the raw files found inside the study's folders
    for p in found:
        inside_known(p, folders, known, key="tracker.files", toml_path=study.toml_path)
        if (p.is_dir() and reads == "file") or (not p.is_dir() and reads == "folder"):
            continue
        rel = p.relative_to(base).as_posix()
        m = rx.match(rel)
        if m:
            matched.append(RawFile(path=p, rel=rel, fields=m.groupdict()))
    if not check:
        return matched
    if not matched:
        fail(
            StudyError(
                f"the pattern {pattern!r} matches no file under {base}",
                path=study.toml_path,
                key="tracker.files",
            )
        )
        return matched
    # every file in the raw folder must be a log the pattern knows
    if top and "{" not in top:
        names = {r.rel for r in matched}
        inside = tuple(r.rel + "/" for r in matched if r.path.is_dir())
        for p in sorted((base / top).rglob("*")):
            if p.is_file() and not p.name.startswith("."):
                rel = p.relative_to(base).as_posix()
                if (
                    rel not in names
                    and not rel.startswith(inside)
                    and not any(
                        Path(rel).match(ig) or p.name == ig or fnmatch.fnmatch(p.name, ig)
                        for ig in ignore
                    )
                ):
                    fail(
                        StudyError(
                            f"raw file does not match the pattern {pattern!r}",
                            path=p,
                            key="tracker.files",
                        )
                    )
    facs = study.factors
    subjects = set(study.subjects)
    for r in matched:
        for k, v in r.fields.items():
            if k in facs and v not in facs[k]:
                fail(
                    StudyError(
                        f"level {v!r} of factor {k!r} is not declared in design.factors "
                        f"({', '.join(facs[k])})",
                        path=r.path,
                        key=f"design.factors.{k}",
                    )
                )
            if k == "subject" and subjects and v not in subjects:
                fail(
                    StudyError(
                        f"subject {v!r} is not in design.subjects",
                        path=r.path,
                        key="design.subjects",
                    )
                )
            if k in study.between and "subject" in r.fields:
                want = study.between[k].get(r.fields["subject"])
                if want is not None and v != want:
                    fail(
                        StudyError(
                            f"subject {r.fields['subject']!r} is in group {want!r} of "
                            f"{k!r} (design.between), not {v!r}",
                            path=r.path,
                            key=f"design.between.{k}",
                        )
                    )
    have = {tuple(sorted(r.fields.items())) for r in matched}
    have_sets = [set(h) for h in have]
    for cell in expected_cells(study):
        key = tuple(sorted(cell.items()))
        # a file with exactly the cell's fields, else one with more fields than the cell
        if key not in have and not any(set(key) <= h for h in have_sets):
            desc = ", ".join(f"{k}={v}" for k, v in cell.items())
            fail(
                StudyError(
                    f"design cell ({desc}) has no raw file matching {pattern!r}",
                    path=study.toml_path,
                    key="design",
                )
            )
    return matched


#: study templates shipped inside the package (``boresight new-study NAME --from <template>``)
TEMPLATES_DIR = Path(__file__).resolve().parent / "templates"


def templates() -> list[str]:
    """Names of the packaged study templates."""
    return sorted(p.parent.name for p in TEMPLATES_DIR.glob("*/study.toml"))


def new_study(name: str, template: str = "template") -> Path:
    """Create ``studies/<name>/`` (with an empty ``raw/``) from a template and set
    ``study.name``.

    ``template`` is a study under ``studies/`` (copied with its files) or one of the templates
    shipped in the package (:func:`templates`: ``forceplate``, ``head-aiming``, ``spaam``,
    ``posture-hmd``, ``template``), so it works in any project folder (``$BORESIGHT_ROOT`` or
    the current directory). Files get the user's normal permissions (umask).
    """
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise StudyError(
            "a study name uses letters, digits, '.', '_' and '-' and starts with a letter or digit",
            key="study.name",
        )
    src = paths.studies_dir() / template
    if not (src / "study.toml").is_file():
        src = TEMPLATES_DIR / template
    dst = paths.studies_dir() / name
    if (
        not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", template)
        or not (src / "study.toml").is_file()
    ):
        known = sorted(p.parent.name for p in paths.studies_dir().glob("*/study.toml"))
        raise StudyError(
            f"no template or study {template!r}; templates: "
            f"{', '.join(templates())}; studies: {', '.join(known) or 'none'}",
            key="--from",
        )
    if dst.exists():
        raise StudyError("already exists; choose another name", path=dst)
    text = (src / "study.toml").read_text(encoding="utf-8")
    new, n = re.subn(r'(?m)^(\s*name\s*=\s*)"[^"]*"', rf'\g<1>"{name}"', text, count=1)
    if n != 1:
        raise StudyError(
            'no name = "..." line in the [study] table', path=src / "study.toml", key="study.name"
        )
    paths.studies_dir().mkdir(parents=True, exist_ok=True)
    tmp = paths.studies_dir() / f".{name}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    # copy the files' contents only: a template installed read-only must not make the new
    # study read-only (shutil.copy would carry the installed file modes over)
    shutil.copytree(
        src, tmp, ignore=shutil.ignore_patterns("__pycache__", ".*"), copy_function=shutil.copyfile
    )
    (tmp / "raw").mkdir(exist_ok=True)
    # the folder appears whole by the rename below, so a plain write is atomic enough here,
    # and the file keeps the mode the umask gave
    (tmp / "study.toml").write_text(new, encoding="utf-8")
    os.replace(tmp, dst)
    return dst
