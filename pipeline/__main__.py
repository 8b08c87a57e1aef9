import sys

from .cli import main


def _end(rc: int) -> None:
    """End the process once the command has returned ``rc``: the exit handlers run and the
    output is flushed as in a normal exit, but the interpreter's teardown of every module and
    object (half a second after a run that held a study's tables) is skipped. A thread that a
    normal exit would wait for (not a daemon) gets the normal exit."""
    import atexit
    import logging
    import os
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


if __name__ == "__main__":  # not when a worker process imports it (multiprocessing spawn)
    _end(main())
