"""Benchmark: one Monte Carlo cell at many geometries (depth_equivalence) and the condition
numbers of the SPAAM pattern grid, each against the direct route timed in the same run.

1. Cells swept over the distance of the nearest points and the field of view, as
   ``analyses/depth_equivalence.py`` sweeps them (81 points over 0.1 m and 9 over 1 m, normal
   noise of 10 px range, 1000 iterations, 6 distances x 2 fields of view): the direct route
   runs ``run_montecarlo`` on every one-cell grid (fresh draws, both decompositions and the
   reprojection error); the shared route is ``cell_values`` with one memo of draws (each
   cell drawn once, RQ only). The RQ values are checked to be identical.
2. The two point normalisations of ``condition_number_batch`` on 4800 sets of 25 points:
   ``np.einsum("bij,bnj->bni")`` against ``linear_map``, checked to be identical.

CPU seconds (``time.process_time``; they depend less than wall clock on what else the machine
runs; the load average is printed). Last line: ``cells_shared_cpu_s=<s> cells_direct_cpu_s=<s>
cells_ratio=<shared / direct> linear_map_ratio=<linear_map / einsum>``.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

import numpy as np


def main() -> int:
    from pipeline.calibration import montecarlo as mc
    from pipeline.calibration.batch import linear_map
    from pipeline.calibration.normalize import normalization_transform

    iters = int(os.environ.get("BENCH_ITERATIONS", "1000"))
    base = mc.MonteCarloGrid(iterations=iters, condition_numbers=False, seed=20090601)
    z = mc.PARAMETERS.index("eyepoint_z_mm")
    grids = [
        replace(
            base,
            points=(n,),
            depths_m=(d,),
            noise_px=(10.0,),
            near_m=near,
            display=replace(base.display, hfov_deg=hfov),
        )
        for n, d in ((81, 0.1), (9, 1.0))
        for near in (0.25, 0.5, 0.9, 1.5, 2.0, 3.0)
        for hfov in (40.0, 60.0)
    ]
    mc.run_montecarlo(grids[0], show_progress=False, threads=1)  # warm-up, off the clock
    c = time.process_time()
    direct = [
        mc.run_montecarlo(g, show_progress=False, threads=1).values[0, 0, :, z] for g in grids
    ]
    t_direct = time.process_time() - c
    memo: dict = {}
    c = time.process_time()
    shared = [mc.cell_values(g, g.cells()[0], ("rq",), memo)[0, :, z] for g in grids]
    t_shared = time.process_time() - c
    same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(direct, shared))
    print(
        f"{len(grids)} cells x {iters} calibrations: direct {t_direct:.2f} CPU-s, shared draws "
        f"{t_shared:.2f} CPU-s ({len(memo)} draws), identical: {same} (load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    )
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (4800, 25, 3)) + [0, 0, 2]
    x = rng.uniform(0, 1280, (4800, 25, 2))
    T, U = normalization_transform(x), normalization_transform(X)

    def einsum():
        return (
            np.einsum("bij,bnj->bni", T[:, :2, :2], x),
            np.einsum("bij,bnj->bni", U[:, :3, :3], X),
        )

    def mapped():
        return linear_map(T[:, :2, :2], x), linear_map(U[:, :3, :3], X)

    times = {}
    for name, f in (("einsum", einsum), ("linear_map", mapped)):
        best = np.inf
        for _ in range(5):
            c = time.process_time()
            out = f()
            best = min(best, time.process_time() - c)
        times[name] = (best, out)
    same_map = all(np.array_equal(a, b) for a, b in zip(times["einsum"][1], times["linear_map"][1]))
    print(
        f"normalising 4800 x 25 points: einsum {times['einsum'][0]:.4f} CPU-s, linear_map "
        f"{times['linear_map'][0]:.4f} CPU-s, identical: {same_map}"
    )
    if not (same and same_map):
        print("ERROR: a faster route gave different numbers", file=sys.stderr)
        return 1
    print(
        f"cells_shared_cpu_s={t_shared:.2f} cells_direct_cpu_s={t_direct:.2f} "
        f"cells_ratio={t_shared / t_direct:.2f} "
        f"linear_map_ratio={times['linear_map'][0] / times['einsum'][0]:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
