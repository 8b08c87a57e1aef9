"""Content hashes: files and folders (cached), and the code version of a stage.

The hash cache ``data/.hashes.json`` maps a file's absolute path to its sha256, valid while its
size, mtime_ns, ctime_ns and inode are unchanged: ``touch`` keeps the hash (the content is read
again and found equal), while ``cp -p`` or an in-place edit that restores the mtime still
changes the ctime, so the file is hashed again.

The code version of a stage is the sha256 of its import closure: the source of the modules
it starts from and of every module of this source tree they import (``import`` statements
anywhere in a module, also inside functions; parent packages included), found by reading the
code (:func:`import_closure`), never from a list. Data folders a module names in its source
(``report/templates``, ``data_schema``) count as part of it; the project's working folders at
the top (:data:`NOT_CODE`: what a run reads and writes, the tests, benchmarks and documents)
never do, however a module names them, so a run writing ``reports/`` cannot change the code
version of the next. What parsing a module found (its imports) is kept for the next process
in ``data/.code-scan.json`` (:class:`ScanStore`), keyed by the sha256 of the module's source:
every file of a closure is still read and hashed, so an edit is always seen; only the parse
of unchanged files is spared.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import stat
from functools import cache
from pathlib import Path

from .. import paths

#: the source tree (holds pipeline/ and analyses/)
SRC_ROOT = Path(__file__).resolve().parent.parent.parent

#: top-level packages of the source tree
PACKAGES = ("pipeline", "analyses")

#: top-level folders that are not code: a run's inputs and outputs (``studies/``, ``data/``,
#: ``reports/``, hashed as inputs and outputs where a stage uses them), tests, benchmarks, docs
NOT_CODE = ("data", "reports", "studies", "tests", "bench", "docs")


_REAL_DIRS: dict[str, str] = {}


def resolved(p) -> Path:
    """``Path(p).resolve()``, with the folders' real paths looked up once per process.

    ``os.path.realpath`` checks every component of a path for a symbolic link; a run asks
    for the real paths of thousands of files in a few dozen folders. A path whose last
    component is not itself a link (one ``lstat``) and has no ``..`` resolves to the real
    path of its folder joined with its name, so only folders are resolved in full (and
    remembered); anything else goes through ``resolve()``.
    """
    given = os.fspath(p)
    s = os.path.abspath(given)
    head, name = os.path.split(s)
    if not name or ".." in given.split(os.sep) or os.path.islink(s):
        return Path(p).resolve()
    real = _REAL_DIRS.get(head)
    if real is None:
        real = _REAL_DIRS[head] = os.path.realpath(head)
    return Path(os.path.join(real, name))


class HashCache:
    """sha256 of files and folders; file hashes cached in ``data/.hashes.json`` by
    (size, mtime_ns, ctime_ns, inode)."""

    def __init__(self, path: Path | None = None):
        self.path = path or (paths.root() / "data" / ".hashes.json")
        self.dirty = False
        try:
            with open(self.path, encoding="utf-8") as f:
                self.table = json.load(f)
            if not isinstance(self.table, dict):
                self.table = {}
        except (OSError, ValueError):
            self.table = {}

    def sha(self, p: Path) -> str:
        """sha256 of a file, or of a folder (:func:`pipeline.store.sha256_tree`)."""
        from ..store import sha256_tree

        p = Path(p)
        if p.is_dir():
            return sha256_tree(p, self._file)
        return self._file(p)

    def _file(self, p: Path) -> str:
        st = p.stat()
        k = str(resolved(p))
        stamp = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
        rec = self.table.get(k)
        if isinstance(rec, list) and len(rec) == 5 and rec[:4] == stamp:
            return rec[4]
        from ..store import sha256_file

        d = sha256_file(p)
        self.table[k] = stamp + [d]
        self.dirty = True
        return d

    def sha_if_exists(self, p: str) -> str | None:
        """:meth:`sha` of ``p``, or None when nothing is there: one ``stat`` decides (a
        check of hundreds of outputs, the raw logs a simulation wrote, asked for three)."""
        try:
            st = os.stat(p)
        except (FileNotFoundError, NotADirectoryError):
            return None
        if stat.S_ISDIR(st.st_mode):
            return self.sha(Path(p))
        k = str(resolved(p))
        stamp = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
        rec = self.table.get(k)
        if isinstance(rec, list) and len(rec) == 5 and rec[:4] == stamp:
            return rec[4]
        return self._file(Path(p))

    def forget(self, p: Path) -> None:
        self.table.pop(str(resolved(p)), None)

    def save(self) -> None:
        """Write the file hashes (if any changed) and the code-scan store."""
        if self.dirty:
            from ..store import write_json

            write_json(self.path, self.table)
            self.dirty = False
        save_scan_store()


# --------------------------------------------------------------------------- code version


@cache
def module_file(name: str, root: Path = SRC_ROOT) -> Path | None:
    """Source file of a module of this source tree (None for anything else); looked up once
    per process (:func:`clear_caches` forgets)."""
    parts = name.split(".")
    if not parts or parts[0] not in PACKAGES:
        return None
    p = root.joinpath(*parts)
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    if p.with_suffix(".py").is_file():
        return p.with_suffix(".py")
    return None


def _imported(tree: ast.AST, name: str, is_package: bool) -> set[str]:
    """Module names an ``ast`` imports (candidates: ``from a import b`` gives ``a`` and
    ``a.b``, which is kept only when it is a module)."""
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in _statements(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names if a.name != "*"}
    return out


#: the fields of a node that hold statements (an import is a statement, so it is found in
#: these lists only: a body, an else, a finally, the handlers of a try, the cases of a match)
_BLOCKS = ("body", "orelse", "finalbody", "handlers", "cases")


def _statements(tree: ast.AST):
    """Every statement of ``tree`` at any depth (function and class bodies, branches,
    handlers, cases), without visiting the expressions: the nodes among which
    :func:`ast.walk` finds the imports, at a tenth of the nodes."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for field in _BLOCKS:
            sub = getattr(node, field, None)
            if sub:
                stack.extend(sub)


def _data_folders(f: Path, text: str, root: Path) -> list[Path]:
    """Non-package folders beside a module (or at the root) whose name its source mentions
    in a string, e.g. ``"templates"``, ``"data_schema"``."""
    out = []
    for d in {f.parent, root}:
        for sub in _folders(d, d == root):
            if f'"{sub.name}"' in text or f"'{sub.name}'" in text:
                out.append(sub)
    return out


@cache
def _folders(d: Path, top: bool) -> tuple[Path, ...]:
    """The folders in ``d`` that are not packages, caches or hidden (nor :data:`NOT_CODE` at
    the top), listed once per process (:func:`clear_caches` forgets)."""
    return tuple(
        sub
        for sub in sorted(d.iterdir())
        if not (top and sub.name in NOT_CODE)
        and sub.is_dir()
        and not (sub / "__init__.py").exists()
        and sub.name not in ("__pycache__",)
        and not sub.name.startswith(".")
    )


class ScanStore:
    """The imports found by parsing each module, kept across processes in
    ``data/.code-scan.json``: module name -> ``[sha256 of its source, is a package, [imported
    names]]``.

    An entry is used only when the sha256 of the source read now equals the stored one (what
    a module imports is a function of its text, its name and whether it is a package), so an
    edited file is always parsed again and the store can never give a stale closure; it only
    spares the ``ast`` parse of unchanged files. One entry per module (a newer parse replaces
    the older); an unreadable or foreign file counts as empty.
    """

    FORMAT = 1

    def __init__(self, path: Path):
        self.path = path
        self.dirty = False
        self.table: dict = {}
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
            if isinstance(doc, dict) and doc.get("format") == self.FORMAT:
                mods = doc.get("modules")
                self.table = mods if isinstance(mods, dict) else {}
        except (OSError, ValueError):
            pass

    def get(self, m: str, sha: str, is_package: bool) -> tuple[str, ...] | None:
        rec = self.table.get(m)
        if (
            isinstance(rec, list)
            and len(rec) == 3
            and rec[0] == sha
            and rec[1] is is_package
            and isinstance(rec[2], list)
            and all(isinstance(x, str) for x in rec[2])
        ):
            return tuple(rec[2])
        return None

    def put(self, m: str, sha: str, is_package: bool, imported: tuple[str, ...]) -> None:
        self.table[m] = [sha, is_package, list(imported)]
        self.dirty = True

    def save(self) -> None:
        if self.dirty:
            from ..store import write_json

            write_json(self.path, {"format": self.FORMAT, "modules": self.table})
            self.dirty = False


_STORES: dict[Path, ScanStore] = {}


def scan_store() -> ScanStore:
    """The scan store of the current project root (``data/.code-scan.json``), loaded once."""
    p = paths.root() / "data" / ".code-scan.json"
    if p not in _STORES:
        _STORES[p] = ScanStore(p)
    return _STORES[p]


def save_scan_store() -> None:
    """Write the scan store of the current project root if a module was parsed."""
    p = paths.root() / "data" / ".code-scan.json"
    if p in _STORES:
        _STORES[p].save()


@cache
def _source(f: Path) -> bytes:
    """The bytes of one source file, read once per process (:func:`clear_caches` forgets)."""
    return f.read_bytes()


@cache
def _scan(m: str, f: Path, root: Path) -> tuple[tuple[str, ...], tuple[Path, ...]]:
    """What module ``m`` (file ``f``) imports and the data folders it names; read once per
    process (the stages of every study share their modules), :func:`clear_caches` forgets.
    The imports of a file whose sha256 the scan store knows are taken from it unparsed."""
    data = _source(f)
    text = data.decode("utf-8")
    is_package = f.name == "__init__.py"
    sha = hashlib.sha256(data).hexdigest()
    store = scan_store()
    imported = store.get(m, sha, is_package)
    if imported is None:
        imported = tuple(sorted(_imported(ast.parse(text), m, is_package)))
        store.put(m, sha, is_package, imported)
    return imported, tuple(_data_folders(f, text, root))


@cache
def _file_digest(f: Path) -> bytes:
    """sha256 of one source file, read once per process (:func:`clear_caches` forgets)."""
    return hashlib.sha256(_source(f)).digest()


@cache
def import_closure(roots: tuple[str, ...], root: Path = SRC_ROOT) -> tuple[Path, ...]:
    """Every source file the modules ``roots`` import inside the source tree (parent
    packages included), and the data folders they name, sorted."""
    seen: dict[str, Path] = {}
    data: set[Path] = set()
    files_of: dict[str, Path] = {}
    stack = []
    for r in roots:  # a module name, or the path of a module file (outside the tree)
        if r.endswith(".py"):
            f = Path(r).resolve()
            m = f"analyses.{f.stem}" if f.parent.name == "analyses" else f.stem
            files_of[m] = f
            stack.append(m)
        else:
            stack.append(r)
    while stack:
        m = stack.pop()
        if m in seen:
            continue
        f = files_of.get(m) or module_file(m, root)
        if f is None:
            continue
        seen[m] = f
        parts = m.split(".")
        stack += [".".join(parts[:i]) for i in range(1, len(parts))]
        imported, folders = _scan(m, f, root)
        stack += imported
        data |= set(folders)
    files = set(seen.values())
    for d in data:
        files |= {x for x in d.rglob("*") if x.is_file() and "__pycache__" not in x.parts}
    return tuple(sorted(files))


#: code versions computed by another process of the same run (the main process passes
#: each worker the version of the stage it sends: the worker need not parse the closure)
KNOWN_CODE: dict[tuple[str, ...], str] = {}


@cache
def code_version(roots: tuple[str, ...], root: Path = SRC_ROOT) -> str:
    """sha256 over the relative path and bytes of every file of the import closure."""
    if root == SRC_ROOT and roots in KNOWN_CODE:
        return KNOWN_CODE[roots]
    h = hashlib.sha256()
    for f in import_closure(roots, root):
        name = f.relative_to(root).as_posix() if f.is_relative_to(root) else f.as_posix()
        h.update(name.encode() + b"\0")
        h.update(_file_digest(f))
    return h.hexdigest()


def clear_caches() -> None:
    """Forget computed closures and versions (after the source changed)."""
    import_closure.cache_clear()
    code_version.cache_clear()
    KNOWN_CODE.clear()
    _scan.cache_clear()
    _file_digest.cache_clear()
    _source.cache_clear()
    module_file.cache_clear()
    _folders.cache_clear()
    _REAL_DIRS.clear()


def src_rel(p: Path) -> str:
    """Path relative to the source tree (absolute when outside it)."""
    try:
        return Path(p).relative_to(SRC_ROOT).as_posix()
    except ValueError:
        return Path(p).as_posix()
