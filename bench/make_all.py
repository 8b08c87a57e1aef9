"""Time the whole pipeline of every default study, then the second run from the manifests.

``make all`` runs ``boresight run --all`` once the virtual environment exists; this script runs
that same command (the virtual-environment install excluded) in a temporary project root
holding a copy of ``studies/`` and of the source (``pipeline/``, ``analyses/``,
``data_schema/``, imported through ``PYTHONPATH``, so edits made to the working tree while the
benchmark runs do not change the code version), leaving the working tree's ``data/`` and
``reports/`` untouched:
first from nothing (simulation, ingest, preprocessing, analyses, figures, reports), then again
with nothing changed (every stage should be skipped).

The first run also prints the seconds of every stage of every study (the runner's "done in"
line; with several workers the stages overlap, so they add up to more than the run), slowest
first, and the CPU seconds of the whole run (the runner and its workers).

Targets (2 cores, nothing else running): first run under 60 s for the five default studies,
every analysis stage under 5 s, second run under 3 s.

Usage::

    .venv/bin/python bench/make_all.py [--studies hud-boresight ...] [--keep]

The last line is ``make_all_s=<first> second_run_s=<second> ratio=<second / first>``.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def boresight() -> list[str]:
    py = REPO / ".venv" / "bin" / "python"
    return [str(py) if py.exists() else sys.executable, "-m", "pipeline"]


#: "<study>: <stage> done in <seconds> s", the runner's line when a stage has run
DONE_STAGE = re.compile(
    r"^(?:\S+ )*?(?P<study>[A-Za-z0-9][\w.-]*): (?P<stage>.+?) done in (?P<s>[\d.]+) s$"
)

STAGES: list = []  # (study, stage, seconds) of the last timed run
#: the runner's line after a run with worker processes
WORKERS_LINE = re.compile(r"^\d+ worker process\(es\) ran stages: (?P<cpu>[\d.]+) CPU s")
CPU = [0.0]  # CPU seconds (user + system) of the last timed run and its workers


def timed_run(root: Path, args: list[str]) -> tuple[float, int, str]:
    """Run boresight; the stage start lines are timestamped as they arrive (into STAGES)."""
    env = dict(os.environ, BORESIGHT_ROOT=str(root), PYTHONPATH=str(root / "src"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.Popen(
        boresight() + args,
        cwd=root,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    lines = []
    workers_cpu = 0.0
    STAGES.clear()
    for line in p.stderr:
        lines.append(line)
        m = DONE_STAGE.match(line.strip())
        if m:
            STAGES.append((m["study"], m["stage"], float(m["s"])))
        w = WORKERS_LINE.match(line.strip())
        if w:  # forked by the fork server, they are not this process's children
            workers_cpu += float(w["cpu"])
    rc = p.wait()
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU[0] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime) + workers_cpu
    return wall, rc, "".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--studies", nargs="*", help="study names (default: every study, as make all)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary project root")
    a = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="boresight-make-all-"))
    try:
        skip = shutil.ignore_patterns("__pycache__", "*.tmp", ".*")
        shutil.copytree(REPO / "studies", root / "studies", ignore=skip)
        for d in ("pipeline", "analyses", "data_schema"):
            shutil.copytree(REPO / d, root / "src" / d, ignore=skip)
        args = ["run", *a.studies] if a.studies else ["run", "--all"]
        if a.studies and len(a.studies) > 1:
            args = None
        runs = []
        for label in ("first run (from nothing)", "second run (nothing changed)"):
            if args is None:  # several named studies: one command each, times summed
                total, rc, err, cpu = 0.0, 0, "", 0.0
                for s in a.studies:
                    t, r, e = timed_run(root, ["run", s])
                    total, rc, err, cpu = total + t, max(rc, r), err + e, cpu + CPU[0]
                CPU[0] = cpu
            else:
                total, rc, err = timed_run(root, args)
            runs.append(total)
            if label.startswith("first") and STAGES:
                print("seconds per stage (first run), slowest first:")
                for study, stage, sec in sorted(STAGES, key=lambda r: -r[2]):
                    print(f"    {sec:7.2f}  {study}: {stage}")
                slow = [
                    f"{s}: {g}"
                    for s, g, sec in STAGES
                    if sec > 5 and g.split()[0] not in ("simulate", "read", "preprocess", "report")
                ]
                print(f"analysis stages over 5 s: {', '.join(slow) or 'none'}")
            status = "ok" if rc == 0 else f"exit status {rc} (failed stages listed below)"
            print(f"{label}: {total:.2f} s ({CPU[0]:.1f} CPU s), {status}")
            if rc != 0:
                for line in err.splitlines():
                    if "failed" in line or "error" in line:
                        print(f"    {line[:300]}")
        built = sorted(p.parent.name for p in (root / "reports").glob("*/index.html"))
        print(f"reports built: {', '.join(built) or 'none'}")
        print(
            f"targets: first run < 60 s ({'met' if runs[0] < 60 else 'NOT met'}), "
            f"second run < 3 s ({'met' if runs[1] < 3 else 'NOT met'})"
        )
        if a.keep:
            print(f"kept {root}")
        print(f"make_all_s={runs[0]:.2f} second_run_s={runs[1]:.2f} ratio={runs[1] / runs[0]:.4f}")
    finally:
        if not a.keep:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
