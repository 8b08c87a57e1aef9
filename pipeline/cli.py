"""The ``boresight`` command line (also ``python -m pipeline``).

Each sub-package that offers commands has a ``register(subparsers)`` function that adds them;
the modules are listed in :data:`COMMAND_MODULES`. Any :class:`~pipeline.errors.BoresightError`
is printed as one line on standard error and the exit status is 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from . import __version__
from .errors import BoresightError
from .options import nest_options, parse_option  # noqa: F401  (the command line's own)

#: modules with a ``register(subparsers)`` function, in the order their commands are listed
COMMAND_MODULES = [
    "pipeline.run.cli",
    "pipeline.ingest.cli",
    "pipeline.ingest.bids_cli",
    "pipeline.simulate.cli",
    "pipeline.calibration.cli",
]

#: the commands each module of :data:`COMMAND_MODULES` registers (tests/test_cli.py checks
#: this against the modules): a command builds a parser holding its own module only, so
#: ``boresight run`` does not import what the calibration commands need (scipy.optimize)
COMMANDS = {
    "validate": "pipeline.run.cli",
    "run": "pipeline.run.cli",
    "list": "pipeline.run.cli",
    "describe": "pipeline.run.cli",
    "new-study": "pipeline.run.cli",
    "ingest": "pipeline.ingest.cli",
    "convert": "pipeline.ingest.cli",
    "export-bids": "pipeline.ingest.bids_cli",
    "simulate": "pipeline.simulate.cli",
    "design-calibration": "pipeline.calibration.cli",
    "montecarlo": "pipeline.calibration.cli",
}


def command_of(argv: list[str]) -> str | None:
    """The command word of a command line (the first argument after the global options), or
    None when there is none (``--help``, ``--version``, nothing)."""
    for a in argv:
        if a in ("-q", "--quiet"):
            continue
        return None if a.startswith("-") else a
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with every command, or, for a known ``command``, with the commands of its
    module only (what running it needs; help and unknown commands get them all)."""
    p = argparse.ArgumentParser(
        prog="boresight",
        description=(
            "Head-tracker logs to statistics, figures and reports. Studies live in studies/<name>/; "
            "outputs in data/<name>/ and reports/<name>/."
        ),
    )
    p.add_argument("--version", action="version", version=f"boresight {__version__}")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    mods = [COMMANDS[command]] if command in COMMANDS else COMMAND_MODULES
    for mod in mods:
        importlib.import_module(mod).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    from .log import setup_logging

    setup_logging(quiet=args.quiet)
    try:
        rc = args.func(args)
        return int(rc or 0)
    except BoresightError as e:
        print(f"boresight: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("boresight: interrupted", file=sys.stderr)
        return 130


def console() -> NoReturn:
    """The ``boresight`` command (and ``python -m pipeline``): :func:`main`, then :func:`end`."""
    end(main())


def end(rc: int) -> NoReturn:
    """End the process once the command has returned ``rc``: the exit handlers run and the
    output is flushed as in a normal exit, but the interpreter's teardown of every module and
    object (half a second after a run that held a study's tables) is skipped. A thread that a
    normal exit would wait for (not a daemon) gets the normal exit."""
    import atexit
    import logging
    import threading

    main_thread = threading.main_thread()
    if any(t is not main_thread and not t.daemon and t.is_alive() for t in threading.enumerate()):
        sys.exit(rc)
    atexit._run_exitfuncs()
    logging.shutdown()
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except Exception:
            pass
    os._exit(rc)


if __name__ == "__main__":  # pragma: no cover
    console()
