"""Benchmark: ``boresight run <study> --only <analysis>`` with its upstream stages up to date.

Each run is a fresh process, start-up included (what ``make analysis S=.. A=..`` costs). The
baseline, timed in the same run, is the same command with ``--jobs 1`` (every part of the
stage in one process); the default ``--jobs`` lets an analysis compute a part of its work
alongside (pipeline/alongside.py) on a second CPU. One untimed run first brings the upstream
stages up to date; then the two are timed one after the other, ``rounds`` times, and the
fastest of each is kept (the machine may be shared). Wall and CPU seconds (user + system,
the run and its children) are printed; the results are the same bytes either way.

Needs a project root whose study has run (``$BORESIGHT_ROOT``, default the current folder).

Last line: ``only_run_s=<wall> cpu_s=<cpu> ratio_vs_jobs1=<wall / wall with --jobs 1>``.

Run: ``.venv/bin/python bench/only_analysis.py [study] [analysis] [rounds]``
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time


def timed(args: list[str]) -> tuple[float, float]:
    """(wall, CPU of the children) of one run of ``python -m pipeline <args>``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "pipeline", "-q", *args],
        check=True,
        stdout=subprocess.DEVNULL,
        env={**os.environ, "BORESIGHT_JOBS": ""},
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(study: str = "hmd-aiming", analysis: str = "sway_compensation", rounds: int = 2) -> None:
    cmd = ["run", study, "--only", analysis]
    timed(cmd)  # upstream up to date, the report rendered: what the timed runs then skip
    one, ours = [], []
    for _ in range(rounds):
        one.append(timed([*cmd, "--jobs", "1"]))
        ours.append(timed(cmd))
    w1, c1 = min(one)
    w, c = min(ours)
    print(f"study={study} analysis={analysis} jobs1_s={w1:.2f} jobs1_cpu_s={c1:.2f}")
    print(f"only_run_s={w:.2f} cpu_s={c:.2f} ratio_vs_jobs1={w / w1:.2f}")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(*(a[:2]), *([int(a[2])] if len(a) > 2 else []))
