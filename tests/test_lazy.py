"""pipeline.lazy: heavy modules imported on first use, the same objects as a plain import."""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import pytest

from pipeline.lazy import module

ROOT = Path(__file__).resolve().parent.parent


def _owner(name: str, alias: str, target: str) -> types.ModuleType:
    m = types.ModuleType(name)
    setattr(m, alias, module(target, name, alias))
    sys.modules[name] = m
    return m


def test_stand_in_gives_the_modules_own_objects_and_steps_aside():
    import scipy.stats

    owner = _owner("_lazy_probe_a", "sst", "scipy.stats")
    try:
        stand_in = owner.sst
        assert "scipy.stats" in repr(stand_in)
        # the same function objects as the module's (so the same numbers as scipy's)
        assert stand_in.t is scipy.stats.t
        assert owner.sst is scipy.stats  # the owner now holds the module itself
        assert stand_in.kruskal is scipy.stats.kruskal  # an old reference still works
        with pytest.raises(AttributeError, match="stand-in"):
            stand_in.t = None
    finally:
        del sys.modules["_lazy_probe_a"]


def test_a_missing_module_fails_at_first_use_and_a_missing_name_as_usual():
    owner = _owner("_lazy_probe_b", "m", "no_such_module_anywhere")
    try:
        with pytest.raises(ModuleNotFoundError):
            owner.m.anything  # noqa: B018
        assert isinstance(owner.m, type(module("x", "y", "z")))  # not replaced
    finally:
        del sys.modules["_lazy_probe_b"]
    sst = module("scipy.stats", "_lazy_probe_absent", "sst")  # owner not (or no longer) loaded
    with pytest.raises(AttributeError):
        sst.not_a_function_of_scipy_stats  # noqa: B018


def test_reading_every_analysis_imports_no_statistics_or_plotting_library():
    # what a run or `boresight validate` does before anything else (the parameter tables of
    # every analysis), in a fresh interpreter, with the import system itself as the witness
    code = (
        "import sys, analyses\n"
        "for n in analyses.REGISTRY: analyses.get(n)\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('scipy', 'statsmodels', 'pingouin', 'matplotlib'))\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == ""
