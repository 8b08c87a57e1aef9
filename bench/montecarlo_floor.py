"""Benchmark: how much of a Monte Carlo grid is its random draws, on one thread.

The grid is dlt-sensitivity's (``studies/dlt-sensitivity/study.toml``, ``[montecarlo]``): 8
point counts x 6 depth ranges x 11 noise levels x 1000 iterations = 528 000 calibrations. Any
implementation that gives the study's numbers has to draw what it draws: per correspondence
the screen position (two uniforms), the depth variate, the noise direction (a uniform) and
magnitude (a normal), and the cosine and sine of the direction (glibc's ``cos`` and ``sin``,
which numpy calls for float64 and whose bits the offsets are). This times those draws alone,
cell by cell from each cell's own generator, against the whole grid (draws, normalised DLT,
both decompositions, reprojection errors, per-cell statistics) in the same run, both on one
thread, which is what a stage gets in a ``make all`` that keeps both CPUs busy. The CPU
seconds are printed too (they depend less on what else the machine runs).

Last line: ``draws_s=<draws> grid_s=<whole grid> ratio=<draws / grid>``.

Run: ``.venv/bin/python bench/montecarlo_floor.py [iterations]``
"""

from __future__ import annotations

import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def main(iterations: int | None = None) -> int:
    from pipeline.calibration import montecarlo as mc

    with open(REPO / "studies" / "dlt-sensitivity" / "study.toml", "rb") as f:
        cfg = dict(tomllib.load(f)["montecarlo"])
    cfg["condition_numbers"] = False  # as the study's dlt_sensitivity asks
    if iterations is not None:
        cfg["iterations"] = iterations
    grid = mc.MonteCarloGrid.from_params(cfg)
    cells = grid.cells()
    n = len(cells) * grid.iterations
    mc.run_montecarlo(  # warm-up: imports and first calls
        mc.MonteCarloGrid(points=(9,), depths_m=(1.0,), noise_px=(1.0,), iterations=10),
        show_progress=False,
        threads=1,
    )

    def draws():
        for cell in cells:
            mc._coordinate_variates(grid, cell, mc._cell_rng(grid, cell))

    def whole():
        mc.run_montecarlo(grid, show_progress=False, threads=1).summary()

    def timed(fn):
        c, t = time.process_time(), time.perf_counter()
        fn()
        return time.perf_counter() - t, time.process_time() - c

    d = min(timed(draws) for _ in range(2))
    g = timed(whole)
    print(f"grid: {len(cells)} cells, {n} calibrations, one thread")
    print(
        f"draws alone: {d[0]:.2f} s ({d[1]:.2f} CPU s); whole grid: {g[0]:.2f} s ({g[1]:.2f} CPU s)"
    )
    print(f"draws_s={d[0]:.2f} grid_s={g[0]:.2f} ratio={d[0] / g[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*(int(a) for a in sys.argv[1:2])))
