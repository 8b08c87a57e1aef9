"""Part of one stage computed alongside the rest of it, in a forked child process.

A run of one stage at a time (``boresight run <study> --only <analysis>``) leaves the other
CPUs idle. An analysis with two independent chains of work runs one of them through
:meth:`pipeline.contract.Inputs.alongside`::

    with inputs.alongside(fn, a, b) as side:   # fn(receive, a, b) starts in a child
        x = other_work()
        side.send(x)                           # what fn gets from receive(), in order
        out = side.result()                    # fn's return value (its exception re-raised)

The child is a fork of the stage's process taken when :func:`start` is called, so it sees the
tables read so far without copying them; values go both ways as pickles over pipes. It runs
only while the runner has a spare CPU for it (:func:`spare_cpus`, set by the runner when a
run's stages go one at a time and ``--jobs`` allowed more; 0 by default, so tests, ``--jobs
1`` and the stages run in worker processes never fork). Otherwise ``fn`` runs in this process
when :meth:`Job.result` is called, with the values sent so far: the same code on the same
values, so the results do not depend on where it ran.

The files the child opens and writes are recorded there (an audit hook) and handed back
(:attr:`Job.written`, :attr:`Job.read`), so the stage's manifest lists them as if this
process had written them. The child dies with its parent (Linux ``PR_SET_PDEATHSIG``); a
child that dies without a result is an error of the stage.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import struct
import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any

from .fileaudit import EVENTS, file_event

_SPARE = [0]  #: CPUs the stage running in this process may use besides its own


def spare_cpus() -> int:
    """CPUs a stage running now may use alongside this process (0: compute here)."""
    return _SPARE[0]


def stage_threads() -> int:
    """Threads a stage running now may compute on: its own and the spare CPUs
    (:func:`spare_cpus`), at most the CPUs of the machine. In a worker of a run that keeps
    every CPU busy with stages this is 1: a second thread there competes with the other
    workers for the same cores and costs more CPU than it saves time."""
    return max(1, min(1 + spare_cpus(), os.cpu_count() or 1))


@contextlib.contextmanager
def allow(n: int):
    """Let the stages run inside this block use ``n`` CPUs besides this process's."""
    old = _SPARE[0]
    _SPARE[0] = max(0, int(n))
    try:
        yield
    finally:
        _SPARE[0] = old


class SideError(RuntimeError):
    """The child process ended without a result (killed, out of memory)."""


# ----------------------------------------------------------------------------- pipes


def _pack(obj) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return struct.pack("<Q", len(data)) + data


def _write_bytes(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int) -> bytes | None:
    parts, left = [], n
    while left:
        b = os.read(fd, min(left, 1 << 20))
        if not b:
            return None
        parts.append(b)
        left -= len(b)
    return b"".join(parts)


def _read_msg(fd: int):
    head = _read_exact(fd, 8)
    if head is None:
        raise EOFError
    body = _read_exact(fd, struct.unpack("<Q", head)[0])
    if body is None:
        raise EOFError
    return pickle.loads(body)


# ----------------------------------------------------------------------------- the child

_CHILD_FILES: list | None = None  #: (written, read) sets while a child records


def _audit(event: str, args) -> None:
    if _CHILD_FILES is None or event not in EVENTS:
        return
    try:
        got = file_event(event, args)
        if got is not None:
            written, read = _CHILD_FILES
            (written if got[1] else read).add(got[0])
    except Exception:  # an audit hook must never fail the code it watches
        pass


def _die_with(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except Exception:
            pass
    if os.getppid() != parent:  # it ended before the signal was asked for
        os._exit(3)


def _child(fn, args, kwargs, inbox: int, outbox: int, parent: int) -> None:
    global _CHILD_FILES
    status = 0
    try:
        _die_with(parent)
        _CHILD_FILES = [set(), set()]
        sys.addaudithook(_audit)

        def receive():
            return _read_msg(inbox)

        try:
            out = fn(receive, *args, **kwargs)
            payload: tuple = ("ok", out)
        except BaseException as e:  # handed to the parent, which raises it
            tb = traceback.format_exc()
            try:  # an exception the parent cannot rebuild goes as its traceback alone
                pickle.loads(pickle.dumps(e))
                payload = ("error", e, tb)
            except Exception:
                payload = ("error", None, tb)
        written, read = (sorted(s) for s in _CHILD_FILES)
        _CHILD_FILES = None
        try:
            data = _pack((*payload, written, read))
        except Exception as e:  # an unpicklable value
            msg = f"{type(e).__name__} sending the result: {e}"
            data = _pack(("error", None, msg, written, read))
        _write_bytes(outbox, data)
    except BaseException:
        status = 1
    finally:
        os._exit(status)


# ----------------------------------------------------------------------------- the job


class Job:
    """One call of ``fn(receive, *args, **kwargs)``, in a child process or deferred."""

    def __init__(
        self, fn: Callable, args: tuple, kwargs: dict, fork: bool, preload: tuple[str, ...] = ()
    ):
        self._fn, self._args, self._kwargs = fn, args, kwargs
        self._sent: list = []
        self._done = False
        self._value: Any = None
        self._pid = 0
        self._writers: list[threading.Thread] = []
        #: files the child wrote and read (absolute paths; empty when it ran here)
        self.written: list[str] = []
        self.read: list[str] = []
        if fork and hasattr(os, "fork"):
            import importlib

            for m in preload:  # needed by both processes: imported once, before the fork
                importlib.import_module(m)
            self._start()

    @property
    def forked(self) -> bool:
        return self._pid != 0

    def _start(self) -> None:
        in_r, in_w = os.pipe()
        out_r, out_w = os.pipe()
        parent = os.getpid()
        for s in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            with contextlib.suppress(Exception):
                s.flush()
        pid = os.fork()
        if pid == 0:
            os.close(in_w)
            os.close(out_r)
            _child(self._fn, self._args, self._kwargs, in_r, out_w, parent)
        os.close(in_r)
        os.close(out_w)
        self._pid, self._in, self._out = pid, in_w, out_r

    def send(self, obj) -> None:
        """Hand ``obj`` to the function (its next ``receive()``); never blocks."""
        if self._done:
            raise RuntimeError("the job has finished")
        if not self.forked:
            self._sent.append(obj)
            return
        data = _pack(obj)  # now: later changes to obj do not reach the child

        def write(prev=self._writers[-1] if self._writers else None):
            if prev is not None:
                prev.join()  # in the order sent
            with contextlib.suppress(OSError):  # the child ended: its result says why
                _write_bytes(self._in, data)

        t = threading.Thread(target=write, daemon=True)
        t.start()
        self._writers.append(t)

    def result(self):
        """The function's return value (waits for the child); its exception re-raised."""
        if self._done:
            return self._value
        self._done = True
        if not self.forked:
            queue = list(self._sent)

            def receive():
                if not queue:
                    raise RuntimeError("receive() with nothing sent")
                return queue.pop(0)

            self._value = self._fn(receive, *self._args, **self._kwargs)
            return self._value
        try:
            msg = _read_msg(self._out)
        except EOFError:
            msg = None
        finally:
            for t in self._writers:
                t.join(timeout=5)
            self._close()
        if msg is None:
            raise SideError(f"the process computing {self._name()} ended without a result")
        kind, value, *rest = msg
        self.written, self.read = rest[-2], rest[-1]
        if kind == "ok":
            self._value = value
            return value
        tb = rest[0]
        if value is None:
            raise SideError(f"in the process computing {self._name()}:\n{tb}")
        value.add_note(f"(raised in the process computing {self._name()}:\n{tb})")
        raise value

    def _name(self) -> str:
        return getattr(self._fn, "__qualname__", repr(self._fn))

    def _close(self) -> None:
        for fd in (self._in, self._out):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self._pid, 0)

    def cancel(self) -> None:
        """End the child if it has not finished (the stage failed meanwhile)."""
        if self.forked and not self._done:
            self._done = True
            import signal

            with contextlib.suppress(ProcessLookupError):
                os.kill(self._pid, signal.SIGKILL)
            self._close()

    def __enter__(self) -> Job:
        return self

    def __exit__(self, *exc) -> None:
        self.cancel()


def start(
    fn: Callable, *args, fork: bool | None = None, preload: tuple[str, ...] = (), **kwargs
) -> Job:
    """``fn(receive, *args, **kwargs)`` in a forked child when a CPU is spare (``fork``:
    decide instead of :func:`spare_cpus`), otherwise when :meth:`Job.result` is called.
    ``preload``: modules both processes will import, imported before the fork (once)."""
    return Job(fn, args, kwargs, spare_cpus() > 0 if fork is None else bool(fork), preload)
