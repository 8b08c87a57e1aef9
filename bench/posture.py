"""Posture benchmark: preprocessing and all sway measures for 100 subjects x 30 trials x 30 s
at 120 Hz (10.8 million samples of a head sensor).

Generates, deterministically, per subject 30 trials of 30 s (plus 0.5 s beyond the trial
window) of smoothed-random head sway with small head rotations and occasional spikes. Then, in
the same run:

* baseline: a bare numpy pass over the same arrays: per trial the first differences, their
  norms summed (Sway Path) and the mean distance from the mean (Distance from Center Point),
  batched over the trials of a subject;
* posture: :func:`pipeline.preprocess.preprocess_trials` (timestamp checks, quaternion
  renormalisation and continuity, resampling to 120 Hz by linear interpolation and nlerp of
  the one trial in ten whose timestamps are jittered (the default: only irregular trials), the
  30 s trial window, Hampel spike removal, 10 Hz zero-phase Butterworth low-pass, the
  skull-model eye offset with both sensitivity variants, head forward vectors) followed by
  every measure of :func:`pipeline.measures.sway.sway_measures` and the 10-bin Distance from
  Center Point, on the nominal eye positions, batched over the trials of a subject.

Work goes subject by subject (30 trials at a time), so memory stays bounded and time is linear
in the number of subjects; the run is repeated at a tenth of the size to show that. Subjects
are generated once, untimed, into temporary .npy files; ``--workers`` processes (default 2)
then each load a subject (memory-mapped, untimed) and process it (timed), after one warm-up
task per worker, so baseline and posture are measured the same way; a pass's time is the
busiest worker's summed compute time.

Then, in the same run, :func:`pipeline.measures.sway.sway_measures` alone on ``--sway-trials``
(default 1,000) centre-of-pressure trials of 30 s at 1 kHz (two axes, 60 million samples):

* loop: a Python loop over the trials, one call per ``(N, 2)`` trial of the interleaved
  ``(trials, N, 2)`` array (what the study code built with ``np.stack``);
* batched: one call on the planar ``(x, y)`` arrays, and one on the interleaved array;
* the peak of the temporaries of the batched call (tracemalloc, the outputs excluded) as a
  multiple of the input's size;
* openbalance and micromotion, when installed (never a dependency), one call per ``(N, 2)``
  trial: openbalance's path length and sway areas (its areas include a convex hull, which
  Boresight does not compute), micromotion's path length, 95 % ellipse area and sway geometry;
  each one's sway path on the first trial is printed against Boresight's, and the last line
  gains ``<peer>_vs_batched=<its time / the batched planar call's>``.

Each timing is the median of ``--repeat`` runs (default 3). The last line printed is::

    posture_s=<x> per_million_samples_s=<y> ratio_vs_numpy_baseline=<z> batched_vs_loop=<r>
    temporaries_vs_input=<m>

(one line). Usage: ``python bench/posture.py [--subjects 100] [--trials 30] [--workers 2]
[--sway-trials 1000] [--sway-only]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import signal

from pipeline.measures.sway import binned_distance_from_center_point, sway_measures
from pipeline.preprocess import preprocess_params, preprocess_trials, skull_offset

FS = 120.0
DURATION_S = 30.5
SEED = 20261214


def make_subject(i: int, n_trials: int):
    rng = np.random.default_rng(np.random.SeedSequence([SEED, i]))
    n = int(DURATION_S * FS)
    t = np.arange(n) / FS
    e = rng.normal(size=(n_trials, n + 400, 6))
    sm = signal.lfilter([0.02], [1, -0.98], e, axis=1)[:, 400:]
    pos = sm[..., :3] * 0.01 + np.array([0.0, 0.0, 1.7])
    spikes = rng.random((n_trials, n)) < 5e-4
    pos[spikes, 1] += 0.02
    rv = sm[..., 3:] * 0.05
    ang = np.linalg.norm(rv, axis=-1, keepdims=True)
    ax = rv / np.maximum(ang, 1e-12)
    q = np.concatenate([np.cos(ang / 2), ax * np.sin(ang / 2)], axis=-1)
    q[:, ::11] *= -1
    trials = []
    for k in range(n_trials):
        tk = t
        if k % 10 == 9:  # one trial in ten with jittered timestamps: resampled
            tk = t + rng.uniform(-0.3, 0.3, n) / FS
        trials.append(
            {
                "trial": f"sub-{i:03d}/trial-{k:02d}",
                "t_s": tk,
                "position_m": pos[k],
                "quaternion": q[k],
                "flags": np.zeros(n, np.uint16),
                "nominal_rate_hz": FS,
            }
        )
    return trials, pos


def baseline(pos) -> float:
    t0 = time.perf_counter()
    d = np.diff(pos, axis=1)
    sp = np.sqrt((d * d).sum(-1)).sum(-1)
    c = pos - pos.mean(axis=1, keepdims=True)
    dcp = np.sqrt((c * c).sum(-1)).mean(-1)
    float(sp.sum() + dcp.sum())
    return time.perf_counter() - t0


def posture(trials, params, offset) -> tuple[float, int]:
    t0 = time.perf_counter()
    eye, counts = preprocess_trials(trials, params, offset)
    n = len(trials)
    m = len(eye) // n
    p = eye[["eye_x_m", "eye_y_m", "eye_z_m"]].to_numpy().reshape(n, m, 3)
    sway_measures(p, FS)
    binned_distance_from_center_point(p, 10)
    return time.perf_counter() - t0, sum(c.samples_in for c in counts)


def _write_subjects(folder: str, n_subjects: int, n_trials: int) -> None:
    """Generate every subject once (untimed) into .npy files the workers memory-map."""
    import os

    for i in range(n_subjects):
        trials, pos = make_subject(i, n_trials)
        np.save(os.path.join(folder, f"pos_{i}.npy"), pos)
        np.save(os.path.join(folder, f"q_{i}.npy"), np.stack([t["quaternion"] for t in trials]))
        np.save(os.path.join(folder, f"t_{i}.npy"), np.stack([t["t_s"] for t in trials]))


def _load(folder: str, i: int):
    import os

    pos = np.load(os.path.join(folder, f"pos_{i}.npy"), mmap_mode="r")
    q = np.load(os.path.join(folder, f"q_{i}.npy"), mmap_mode="r")
    t = np.load(os.path.join(folder, f"t_{i}.npy"), mmap_mode="r")
    trials = [
        {
            "trial": f"sub-{i:03d}/trial-{k:02d}",
            "t_s": np.array(t[k]),
            "position_m": np.array(pos[k]),
            "quaternion": np.array(q[k]),
            "flags": np.zeros(t.shape[1], np.uint16),
            "nominal_rate_hz": FS,
        }
        for k in range(pos.shape[0])
    ]
    return trials, np.array(pos)


def _task(args):
    """Load one subject (untimed), then time its baseline or posture pass; returns
    ``(seconds, samples, pid)``."""
    import os

    folder, i, which = args
    trials, pos = _load(folder, i)
    if which == "baseline":
        return baseline(pos), 0, os.getpid()
    params = preprocess_params(None, {"trial_window_s": [0.0, 30.0], "lowpass_hz": 10.0})
    dt, n = posture(trials, params, skull_offset())
    return dt, n, os.getpid()


def run(n_subjects: int, n_trials: int, workers: int) -> tuple[float, float, int]:
    """Seconds of the posture and baseline passes over every subject, and the number of input
    samples. Subjects go to ``workers`` processes (1: this process); the time of a pass is the
    busiest worker's summed compute time (loading a subject is not timed), i.e. the wall clock
    of the pass when the workers run side by side."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    with tempfile.TemporaryDirectory(prefix="bench-posture-") as folder:
        _write_subjects(folder, n_subjects, n_trials)
        walls, samples = {}, 0
        for which in ("baseline", "posture"):
            jobs = [(folder, i, which) for i in range(n_subjects)]
            if workers > 1:
                with ProcessPoolExecutor(workers) as ex:
                    list(ex.map(_task, jobs[:workers]))  # warm-up: imports, page cache
                    res = list(ex.map(_task, jobs))
            else:
                _task(jobs[0])
                res = [_task(j) for j in jobs]
            per_worker: dict = {}
            for dt, _, pid in res:
                per_worker[pid] = per_worker.get(pid, 0.0) + dt
            walls[which] = max(per_worker.values())
            if which == "posture":
                samples = sum(r[1] for r in res)
    return walls["posture"], walls["baseline"], samples


def sway_batch(n_trials: int, repeat: int) -> dict:
    """Median seconds of the per-trial loop and of the batched calls, and the peak of the
    batched call's temporaries over the input size (see the module docstring)."""
    import importlib.metadata
    import importlib.util
    import statistics
    import tracemalloc

    n = 30_000
    rng = np.random.default_rng(SEED)
    inter = np.empty((n_trials, n, 2))
    for a in range(0, n_trials, 50):  # smoothed random sway, metres, in slices
        e = rng.normal(size=(min(50, n_trials - a), n + 200, 2))
        inter[a : a + 50] = signal.lfilter([0.002], [1, -0.995], e, axis=1)[:, 200:]
    xs = np.ascontiguousarray(inter[..., 0])
    ys = np.ascontiguousarray(inter[..., 1])

    def timed(fn):
        ts = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    out = {
        "loop": timed(lambda: [sway_measures(inter[i], 1000.0) for i in range(n_trials)]),
        "batched_planar": timed(lambda: sway_measures((xs, ys), 1000.0)),
        "batched_interleaved": timed(lambda: sway_measures(inter, 1000.0)),
    }
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    res = sway_measures((xs, ys), 1000.0)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    outputs = sum(v.nbytes for v in res.values())
    out["temporaries_vs_input"] = max(peak - outputs, 0) / (xs.nbytes + ys.nbytes)
    fs = 1000.0
    for peer, make in (("openbalance", _openbalance), ("micromotion", _micromotion)):
        if importlib.util.find_spec(peer) is None:
            print(f"  {peer}: not installed, skipped (never a dependency)")
            continue
        fn, what, path_of = make(fs)
        # the same sway path as Boresight's on the first trial, or the comparison is void
        ours = float(sway_measures((xs[:1], ys[:1]), fs)["sway_path"][0])
        rel = abs(path_of(inter[0]) - ours) / ours
        out[peer] = timed(lambda fn=fn: [fn(tr) for tr in inter])
        print(
            f"  {peer} {importlib.metadata.version(peer)}: {out[peer]:.2f} s for {what}, one call "
            f"per trial; its sway path on trial 0 differs from Boresight's by {rel:.1e} (relative)"
        )
    return out


def _openbalance(fs: float):
    """openbalance's path length and its sway areas (95 % prediction ellipse, confidence
    circle and the convex hull, which it computes together; Boresight has no hull)."""
    from openbalance import Trial
    from openbalance.processing.kinematics import calculate_path_length, calculate_sway_areas

    def one(tr):
        t = Trial(tr, fs, ["x", "y"])
        t.parameters["COP_x"], t.parameters["COP_y"] = tr[:, 0], tr[:, 1]
        calculate_sway_areas(calculate_path_length(t))
        return t.parameters

    what = "path length, ellipse, circle and hull areas"
    return one, what, lambda tr: float(one(tr)["Path_Length"])


def _micromotion(fs: float):
    """micromotion's path length, 95 % ellipse area and sway geometry (principal axis,
    dispersion): the descriptors Boresight computes."""
    from micromotion.posture import ellipse_area_95, path_length, sway_geometry

    def one(tr):
        return path_length(tr, fs), ellipse_area_95(tr), sway_geometry(tr)

    what = "path length, 95 % ellipse area, sway geometry"
    return one, what, lambda tr: float(path_length(tr, fs)["path"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=100)
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument(
        "--workers",
        type=int,
        default=2,
        help="processes, subjects split between them (default 2, the target's cores)",
    )
    ap.add_argument(
        "--sway-trials",
        type=int,
        default=1000,
        help="trials of 30 s at 1 kHz for the batched-versus-loop comparison",
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (median)")
    ap.add_argument(
        "--sway-only", action="store_true", help="only the batched-versus-loop comparison"
    )
    a = ap.parse_args()
    print(
        f"sway_measures on {a.sway_trials} trials x 30 s at 1 kHz (2 axes), median of {a.repeat}:"
    )
    sb = sway_batch(a.sway_trials, a.repeat)
    ratio = sb["batched_planar"] / sb["loop"]
    print(
        f"  per-trial loop {sb['loop']:.2f} s, batched planar {sb['batched_planar']:.2f} s "
        f"({ratio:.2f}x the loop), batched interleaved {sb['batched_interleaved']:.2f} s "
        f"({sb['batched_interleaved'] / sb['loop']:.2f}x); peak temporaries "
        f"{sb['temporaries_vs_input']:.3f}x the input (targets: <= 0.5x the loop, <= 1.5x)"
    )
    tail = f"batched_vs_loop={ratio:.2f} temporaries_vs_input={sb['temporaries_vs_input']:.3f}"
    for peer in ("openbalance", "micromotion"):
        if peer in sb:
            speedup = sb[peer] / sb["batched_planar"]
            goal = " (target >= 4x)" if peer == "openbalance" else ""
            print(f"  batched planar is {speedup:.1f}x faster than {peer}{goal}")
            tail += f" {peer}_vs_batched={speedup:.1f}"
    if a.sway_only:
        print(tail)
        return
    small = max(1, a.subjects // 10)
    tp_s, tb_s, n_s = run(small, a.trials, a.workers)
    print(
        f"size {small} subjects: {n_s / 1e6:.2f} M samples, posture {tp_s:.2f} s "
        f"({tp_s / (n_s / 1e6):.3f} s per million), numpy baseline {tb_s:.3f} s"
    )
    tp, tb, n = run(a.subjects, a.trials, a.workers)
    print(
        f"size {a.subjects} subjects: {n / 1e6:.2f} M samples, posture {tp:.2f} s "
        f"({tp / (n / 1e6):.3f} s per million), numpy baseline {tb:.3f} s; "
        f"linearity (per-million time ratio large/small) {(tp / n) / (tp_s / n_s):.2f}; "
        f"{a.workers} worker process(es)"
    )
    print(
        f"posture_s={tp:.2f} per_million_samples_s={tp / (n / 1e6):.3f} "
        f"ratio_vs_numpy_baseline={tp / tb:.1f} {tail}"
    )


if __name__ == "__main__":
    main()
