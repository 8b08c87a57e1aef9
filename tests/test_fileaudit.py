"""pipeline.fileaudit.file_event against the audit events the interpreter really raises
(sys.addaudithook, recorded while real files are opened and renamed)."""

from __future__ import annotations

import os
import sys

from pipeline.fileaudit import EVENTS, file_event

_SEEN: list = []


def _hook(event, args):
    if _SEEN and event in EVENTS:
        _SEEN[-1].append(file_event(event, args))


sys.addaudithook(_hook)


def _events(fn) -> list:
    _SEEN.append([])
    try:
        fn()
    finally:
        got = _SEEN.pop()
    return [g for g in got if g is not None]


def test_file_event_of_real_opens_and_renames(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"

    def write():
        with open(a, "w") as f:
            f.write("x")

    assert _events(write) == [(str(a), True)]
    assert _events(lambda: open(a).close()) == [(str(a), False)]
    assert _events(lambda: open(a, "r+").close()) == [(str(a), True)]  # '+' writes
    assert _events(lambda: open(a, "ab").close()) == [(str(a), True)]
    fd = []
    assert _events(lambda: fd.append(os.open(b, os.O_WRONLY | os.O_CREAT))) == [(str(b), True)]
    os.close(fd[0])
    assert _events(lambda: os.close(os.open(b, os.O_RDONLY))) == [(str(b), False)]
    assert _events(lambda: os.rename(b, tmp_path / "c.txt")) == [(str(tmp_path / "c.txt"), True)]
    # an open of a file descriptor is not a file event; a relative path is made absolute
    r, w = os.pipe()
    assert _events(lambda: open(r).close()) == []
    os.close(w)
    assert file_event("open", ("rel.txt", "r", 0)) == (os.path.abspath("rel.txt"), False)
    assert file_event("os.remove", ("x",)) is None
