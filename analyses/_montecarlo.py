"""Parameters, grid and outputs of the Monte Carlo analyses (Papers V-VI, thesis 4.3, 5.7, 7.3): the fields of
:class:`pipeline.calibration.montecarlo.MonteCarloGrid` and how the simulation is run.

Each value comes from the analysis's own defaults, then the study's ``[montecarlo]`` table,
then the ``[[analysis]]`` table (:func:`pipeline.contract.resolve`).
"""

from __future__ import annotations

import contextlib
from concurrent.futures import ThreadPoolExecutor

import pandas as pd

from pipeline import paths
from pipeline.calibration.montecarlo import NOISE_MODELS, MonteCarloGrid, MonteCarloResult
from pipeline.calibration.patterns import PATTERNS
from pipeline.contract import Param
from pipeline.store import provenance, write_parquet

#: grid field -> (type, what it means)
GRID = {
    "points": (int | list[int], "numbers of correspondence points (at least 6)"),
    "depths_m": (float | list[float], "depth ranges of the points, m"),
    "noise_px": (float | list[float], "alignment-noise ranges, px"),
    "patterns": (str | list[str], "point acquisition patterns"),
    "noise_models": (str | list[str], "alignment-noise distributions"),
    "cant_deg": (float | list[float], "display cant angles, deg (0 = ideal pinhole)"),
    "image_rotation_deg": (float | list[float], "image-plane rotations, deg"),
    "iterations": (int, "calibrations per cell (thesis: 1000)"),
    "seed": (int, "root of every cell's random draws"),
    "near_m": (float, "distance of the nearest point plane from the eye, m"),
    "margin": (float, "screen margin kept free of points (fraction of the display)"),
    "depth_jitter_m": (float, "SD of the subject's translational aiming along the depth, m"),
    "display": (dict, "the true eye-display geometry (fields of Display)"),
    "remedy": (
        bool,
        "also decompose with a separately estimated display homography (thesis 7.3.1)",
    ),
    "normalize": (str, "DLT normalisation"),
    "condition_numbers": (bool, "compute the design matrix's condition numbers (costly)"),
}
_CHOICES = {"patterns": PATTERNS, "noise_models": NOISE_MODELS}
_MIN = {"points": 6, "iterations": 2, "depths_m": 0, "noise_px": 0, "near_m": 0}

#: how the simulation runs (not part of the grid)
RUN = (
    Param("scheduler", str | None, None, "address of a dask.distributed scheduler"),
    Param("workers", int | None, None, "workers of a local dask cluster", min=1),
    Param(
        "store_iterations",
        bool,
        True,
        "write every iteration to results/<analysis>_iterations.parquet",
    ),
)


def parameters(defaults: dict, study_keys: dict | None = None) -> tuple[Param, ...]:
    """One :class:`Param` per grid field, its default from ``defaults`` (else the grid's
    own), overridden by ``[montecarlo].<field>`` or first by ``study_keys[field]``."""
    base = MonteCarloGrid()
    study_keys = study_keys or {}
    out = []
    for name, (tp, doc) in GRID.items():
        default = defaults.get(name, getattr(base, name) if name != "display" else None)
        if isinstance(default, tuple):
            default = list(default)
        out.append(
            Param(
                name,
                tp,
                default,
                doc,
                choices=_CHOICES.get(name, ()),
                min=_MIN.get(name),
                default_from=(*study_keys.get(name, ()), f"montecarlo.{name}"),
            )
        )
    return tuple(out) + RUN


def grid_params(params: dict) -> dict:
    """The resolved values that describe the grid (run settings and unset values left out)."""
    return {k: v for k, v in params.items() if k in GRID and v is not None}


#: analysis keys that are not grid settings
RUN_KEYS = ("name", "scheduler", "workers", "store_iterations")


def grid_from_study(study, params: dict, defaults: dict) -> MonteCarloGrid:
    """``defaults`` < the study's ``[montecarlo]`` table < the ``[[analysis]]`` table."""
    cfg = dict(defaults)
    cfg.update(study.config.get("montecarlo", {}) if study is not None else {})
    cfg.update({k: v for k, v in params.items() if k not in RUN_KEYS})
    return MonteCarloGrid.from_params(cfg)


def mc_provenance_inputs() -> list:
    """A Monte Carlo study reads no files: its inputs are its parameters and seed."""
    return []


def write_iterations(
    study: str, analysis: str, res: MonteCarloResult, grid: MonteCarloGrid, keep: bool = True
) -> str | None:
    """``data/<study>/results/<analysis>_iterations.parquet``: the tidy per-iteration table
    (one row per cell x iteration x decomposition), with the grid and seed as provenance."""
    if not keep:
        return None
    path = paths.results_dir(study) / f"{analysis}_iterations.parquet"
    prov = provenance(
        stage="montecarlo",
        analysis=analysis,
        study=study,
        parameters=grid.parameters(),
        seed=grid.seed,
    )
    write_parquet(res.iterations(), path, prov)
    return str(path)


@contextlib.contextmanager
def iterations_written(
    study: str, analysis: str, res: MonteCarloResult, grid: MonteCarloGrid, keep: bool = True
):
    """:func:`write_iterations` in a thread while the block runs (the figures): pyarrow
    encodes and compresses without the interpreter lock, so the table is written beside the
    drawing. The write is waited for when the block ends, also when it raises, and its error,
    if any, raised then (the file is written atomically either way)."""
    if not keep:
        yield
        return
    with ThreadPoolExecutor(1) as ex:
        fut = ex.submit(write_iterations, study, analysis, res, grid, keep)
        try:
            yield
        finally:
            exc = fut.exception()  # waits
        if exc is not None:
            raise exc


def write_table(study: str, name: str, df: pd.DataFrame) -> str:
    from pipeline.report.tables import save_table

    return save_table(df, study, name)
