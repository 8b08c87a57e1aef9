"""Heavy library modules imported on first use.

Reading the analyses' parameter tables (every ``boresight run`` does, before any stage
starts) imports the analysis modules and what they import; scipy's statistics, optimisation,
signal and spatial packages were about 2 s of that (``scipy.stats`` parses its functions'
docstrings at import). A module that needs one of them only inside its functions names it
through :func:`module`::

    from pipeline.lazy import module

    sst = module("scipy.stats", __name__, "sst")   # imported at the first ``sst.<name>``

At the first attribute read the stand-in imports the module (under Python's import lock) and
puts it in its place in the owner's namespace, so later reads are plain global lookups of the
real module: the same objects, the same results.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

__all__ = ["module"]


class LazyModule:
    """Stand-in for the module ``name`` held as ``owner.alias``."""

    __slots__ = ("_name", "_owner", "_alias")

    def __init__(self, name: str, owner: str, alias: str):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_owner", owner)
        object.__setattr__(self, "_alias", alias)

    def __getattr__(self, attr: str) -> Any:
        real = importlib.import_module(self._name)
        owner = sys.modules.get(self._owner)
        if owner is not None and owner.__dict__.get(self._alias) is self:
            setattr(owner, self._alias, real)  # the next reads find the module itself
        return getattr(real, attr)

    def __setattr__(self, attr: str, value: Any) -> None:
        raise AttributeError(f"set {attr!r} on the module {self._name} itself, not its stand-in")

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r} for {self._owner}.{self._alias}>"


def module(name: str, owner: str, alias: str) -> Any:
    """A stand-in for the module ``name`` (e.g. ``"scipy.stats"``) bound to ``alias`` in the
    module ``owner`` (its ``__name__``), imported on first use."""
    return LazyModule(name, owner, alias)
