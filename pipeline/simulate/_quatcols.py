"""Quaternion rotation a component at a time, for the simulator's per-trial series.

:func:`pipeline.geometry.quaternion.quat_rotate` normalises with ``np.linalg.norm`` over the
short last axis of ``(N, 4)`` rows and stacks its cross products, which costs several times
more per value than elementwise arithmetic on whole components. :func:`rotate` computes the
same products, sums and quotients in the same order on the components, so the result is the
same to the bit (tests/test_simulate_model.py compares the two).
"""

from __future__ import annotations

import numpy as np

__all__ = ["norm3", "norm4", "rotate"]


def norm4(a, b, c, d):
    """``np.linalg.norm`` of the rows ``(a, b, c, d)``: the squares added in order, as numpy
    reduces a row of four."""
    return np.sqrt(((a * a + b * b) + c * c) + d * d)


def norm3(a, b, c):
    """``np.linalg.norm`` of the rows ``(a, b, c)``, the squares added in order."""
    return np.sqrt((a * a + b * b) + c * c)


def rotate(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The components of :func:`~pipeline.geometry.quaternion.quat_rotate` ``(q, v)`` for
    ``(N, 4)`` quaternions and ``(N, 3)`` vectors (a broadcast view is fine), to the bit:
    ``q`` normalised, ``t = 2 u × v``, ``v + w t + u × t``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    n = norm4(q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    with np.errstate(invalid="ignore", divide="ignore"):
        w, u0, u1, u2 = q[..., 0] / n, q[..., 1] / n, q[..., 2] / n, q[..., 3] / n
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    t0 = 2.0 * (u1 * v2 - u2 * v1)
    t1 = 2.0 * (u2 * v0 - u0 * v2)
    t2 = 2.0 * (u0 * v1 - u1 * v0)
    return (
        (v0 + w * t0) + (u1 * t2 - u2 * t1),
        (v1 + w * t1) + (u2 * t0 - u0 * t2),
        (v2 + w * t2) + (u0 * t1 - u1 * t0),
    )
