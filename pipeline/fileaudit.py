"""Which file an audit event opens or renames to, and whether for writing.

Both the runner (a stage's recorded reads and writes, :mod:`pipeline.run.executor`) and a
child process computing part of an analysis (:mod:`pipeline.alongside`) listen to the
interpreter's ``open`` and ``os.rename`` audit events (``sys.addaudithook``) through this.
"""

from __future__ import annotations

import os

EVENTS = ("open", "os.rename")

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT


def file_event(event: str, args) -> tuple[str, bool] | None:
    """``(absolute path, written)`` of an ``open`` or ``os.rename`` audit event, or None.

    A rename writes its target. An open writes when its mode has one of ``w a x +`` or, for
    ``os.open``, its flags ask for writing or creating; an open of a file descriptor or of
    nothing is not a file event.
    """
    if event == "os.rename":
        return os.path.abspath(os.fsdecode(args[1])), True
    if event != "open":
        return None
    path, mode, flags = args
    if path is None or isinstance(path, int):
        return None
    if isinstance(mode, str):
        write = any(c in mode for c in "wax+")
    else:
        write = isinstance(flags, int) and bool(flags & _WRITE_FLAGS)
    return os.path.abspath(os.fsdecode(path)), write
