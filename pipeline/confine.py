"""What a study may name: paths inside its own folders, plain names, a design of finite size.

A study reads from and writes to two folders only, its own ``studies/<study>/`` and
``data/<study>/`` (the report stage adds ``reports/<study>/``, which no key names). Every path
a study.toml names is checked here, statically by :func:`config_problems` (called by
``validate`` and by :func:`pipeline.study.validate_config`, so by every stage before it writes)
and again where the path is used (:func:`inside`, after symlinks are resolved):

=============================  ===============================================================
key                            rule
=============================  ===============================================================
``tracker.files``              relative, no ``..`` or ``.`` component, no backslash; a simulated
                               study's pattern starts with ``raw/`` (simulate writes only
                               ``data/<study>/raw/``)
levels filled into it          ``design.subjects``, ``design.sessions``, the levels of
                               ``design.factors`` and the values of ``design.cells`` used by a
                               ``{field}``: one plain path component (no ``/``, ``\\``, NUL, not
                               ``.`` or ``..``)
``analysis.needs``             ``<study>/<analysis>``, both plain names
analysis parameters            keys ending ``_dir``, ``_folder``, ``_path``, ``_file``: relative
                               paths inside the study folder; keys ending ``_study`` or
                               ``_analysis``: plain names
=============================  ===============================================================

A raw file (or a folder named by a parameter) whose real path, symlinks resolved, leaves both
folders is refused by :func:`inside`. A design whose cells would be enumerated is refused
above :data:`MAX_DESIGN_CELLS` cells, with its size.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path, PurePosixPath

from . import paths
from .errors import StudyError

#: a study or analysis name (the schema's pattern for study.name)
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")

#: at most this many design cells (subjects x levels of the pattern's factors x repetitions)
MAX_DESIGN_CELLS = 100_000

#: suffixes of analysis parameter keys whose value is a path, and of keys that name a study
PATH_KEYS = ("_dir", "_folder", "_path", "_file")
NAME_KEYS = ("_study", "_analysis")

_FIELD = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")


def config_problems(cfg: dict, toml_path: os.PathLike | str = "study.toml") -> list[StudyError]:
    """Every path, name and size problem of a parsed (schema-valid) study.toml."""
    out: list[StudyError] = []

    def bad(msg: str, key: str) -> None:
        out.append(StudyError(msg, path=toml_path, key=key))

    tracker = cfg.get("tracker") or {}
    design = cfg.get("design") or {}
    pattern = tracker.get("files")
    fields: list[str] = []
    if isinstance(pattern, str):
        why = relative_path_problem(pattern)
        if why:
            bad(
                f"the pattern {pattern!r} {why}; it is relative to the study folder"
                + (" (for a simulated study, to data/<study>/)" if "simulate" in cfg else ""),
                "tracker.files",
            )
        elif "simulate" in cfg and (pattern.split("/")[0] != "raw" or "/" not in pattern):
            bad(
                f"a simulated study's pattern starts with raw/ (simulate writes "
                f"data/<study>/raw/ only), got {pattern!r}",
                "tracker.files",
            )
        fields = _FIELD.findall(pattern)
    for key, value in _levels(design, fields):
        why = component_problem(value)
        if why:
            bad(f"{value!r} is filled into the file pattern and {why}", key)
    for i, a in enumerate(cfg.get("analysis") or []):
        if not isinstance(a, dict):
            continue
        for j, n in enumerate(a.get("needs") or []):
            parts = str(n).split("/")
            if len(parts) != 2 or not all(NAME.fullmatch(p) for p in parts):
                bad(
                    f"expected <study>/<analysis> with plain names (letters, digits, '.', '_', "
                    f"'-'), got {n!r}",
                    f"analysis.{i}.needs.{j}",
                )
        for k, v in a.items():
            if not isinstance(v, str):
                continue
            if k.endswith(PATH_KEYS):
                why = relative_path_problem(v)
                if why:
                    bad(f"{v!r} {why}; it is relative to the study folder", f"analysis.{i}.{k}")
            elif k.endswith(NAME_KEYS) and not NAME.fullmatch(v):
                bad(
                    f"expected a plain name (letters, digits, '.', '_', '-'), got {v!r}",
                    f"analysis.{i}.{k}",
                )
    n, desc = design_size(design, fields)
    if n > MAX_DESIGN_CELLS:
        bad(
            f"the design has {n:,} cells ({desc}), more than the {MAX_DESIGN_CELLS:,} Boresight "
            f"enumerates; list the cells that exist in design.cells",
            "design",
        )
    return out


def relative_path_problem(p: str) -> str:
    """Why ``p`` is not a relative path that stays below its base ("" if it is)."""
    if "\0" in p:
        return "contains a NUL character"
    if "\\" in p:
        return "contains a backslash (write paths with /)"
    if p.startswith("~") or re.match(r"[A-Za-z]:", p) or PurePosixPath(p).is_absolute():
        return "is absolute"
    if any(part in ("..", ".") for part in p.split("/")):
        return "has a '..' or '.' component"
    if not p.strip("/"):
        return "is empty"
    return ""


def component_problem(v: str) -> str:
    """Why ``v`` is not one plain path component ("" if it is)."""
    if v in ("", ".", ".."):
        return f"is {v!r}, not a file or folder name" if v else "is empty"
    for c, name in (("/", "a '/'"), ("\\", "a backslash"), ("\0", "a NUL character")):
        if c in v:
            return f"contains {name} (a level is one file or folder name)"
    return ""


def _levels(design: dict, fields: list[str]):
    """(key, level) of every value that a pattern field would be filled with."""
    subjects = design.get("subjects")
    if "subject" in fields and isinstance(subjects, list):
        for i, s in enumerate(subjects):
            yield f"design.subjects.{i}", str(s)
    if "session" in fields:
        for i, s in enumerate(design.get("sessions") or []):
            yield f"design.sessions.{i}", str(s)
    for f, levels in (design.get("factors") or {}).items():
        if f in fields and isinstance(levels, list):
            for i, v in enumerate(levels):
                yield f"design.factors.{f}.{i}", str(v)
    for i, c in enumerate(design.get("cells") or []):
        if isinstance(c, dict):
            for f, v in c.items():
                if f in fields:
                    yield f"design.cells.{i}.{f}", str(v)


def design_size(design: dict, fields: list[str]) -> tuple[int, str]:
    """(number of design cells, "12 subjects x 10 viewing x ...") without enumerating them."""
    subjects = design.get("subjects", [])
    ns = subjects if isinstance(subjects, int) else len(subjects or [])
    parts = [(max(ns, 1), f"{ns} subjects")]
    cells = design.get("cells")
    if cells is not None:
        parts.append((max(len(cells), 1), f"{len(cells)} cells"))
    else:
        for f, levels in (design.get("factors") or {}).items():
            if f in fields and isinstance(levels, list):
                parts.append((max(len(levels), 1), f"{len(levels)} {f}"))
    factors = design.get("factors") or {}
    if "repetition" in fields and "repetition" not in factors:
        r = design.get("repetitions", 1)
        if isinstance(r, int) and r > 1:
            parts.append((r, f"{r} repetitions"))
    return math.prod(n for n, _ in parts), " x ".join(d for _, d in parts)


def study_folders(study) -> list[Path]:
    """The folders a study may read: its own folder and ``data/<study>/`` (real paths)."""
    return [Path(study.folder).resolve(), paths.data_dir(study.name).resolve()]


def inside(
    path: os.PathLike | str,
    bases: list[Path],
    *,
    key: str,
    toml_path: os.PathLike | str | None = None,
) -> Path:
    """``path`` with symlinks resolved, if that lies inside one of ``bases``; else a
    :class:`StudyError` naming ``key`` (and the path)."""
    real = Path(path).resolve()
    if any(real.is_relative_to(Path(b).resolve()) for b in bases):
        return real
    where = " or ".join(_show(b) for b in bases)
    link = " (through a symlink)" if real != Path(os.path.abspath(path)) else ""
    raise StudyError(
        f"{_show(path)} resolves to {real}{link}, outside {where}; a study reads "
        f"and writes only its own folders",
        path=toml_path,
        key=key,
    )


def inside_known(
    path: os.PathLike | str,
    bases: list[Path],
    known: dict,
    *,
    key: str,
    toml_path: os.PathLike | str | None = None,
) -> Path:
    """:func:`inside`, remembering folders found inside ``bases``: ``known`` maps a folder
    (as named) to its real path, and is added to here.

    A file named in a known folder by a plain name, that is not itself a symlink (one
    ``lstat``), resolves to the folder's real path joined with its name, and is inside with
    it: every component of its path is not resolved again. Anything else (a symlink, ``..``,
    a new folder) goes through :func:`inside`; a folder is remembered only when its own real
    path lies inside one of ``bases``."""
    p = Path(path)
    plain = p.name not in ("", ".", "..")
    real_dir = known.get(p.parent) if plain else None
    if real_dir is not None and not p.is_symlink():
        return real_dir / p.name
    real = inside(p, bases, key=key, toml_path=toml_path)
    if plain and ".." not in p.parts and not p.is_symlink():
        folder = real.parent
        if any(folder.is_relative_to(Path(b).resolve()) for b in bases):
            known[p.parent] = folder
    return real


def study_path(study, value: str, key: str) -> Path:
    """A path named by an analysis parameter: relative to the study folder, and inside it (or
    inside ``data/<study>/``) once symlinks are resolved."""
    why = relative_path_problem(str(value))
    if why:
        raise StudyError(
            f"{value!r} {why}; it is relative to the study folder", path=study.toml_path, key=key
        )
    return inside(
        Path(study.folder) / value, study_folders(study), key=key, toml_path=study.toml_path
    )


def _show(p) -> str:
    try:
        return Path(p).relative_to(paths.root()).as_posix()
    except ValueError:
        return str(p)
