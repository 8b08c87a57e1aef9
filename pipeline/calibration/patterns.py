"""Correspondence-point acquisition patterns: Static, Sequential and Magic (thesis 6.6, 7.3.3).

A SPAAM calibration is acquired over a ``k x k`` grid of foreground crosshairs on the display;
for each crosshair the user steps to some distance from the background marker and aligns the
two. The *pattern* is the rule that gives each crosshair its depth (thesis fig. 6.13, 7.2):

``Static``
    the user stays where they are: every point at the middle of the workspace, spread only by
    the user's translational head-aiming precision (about 16 mm, thesis 7.1.1), an almost
    planar constellation.
``Sequential``
    the user steps back after every alignment, crosshair column by crosshair column, so the
    ``k**2`` evenly spaced depth levels are assigned in column-major order: the mean depth of a
    crosshair column grows from the first column to the last (thesis fig. 7.2a).
``Magic``
    the ``k**2`` depth levels are arranged by a magic square, so every crosshair row and column
    has the same mean depth (thesis fig. 7.2b).
``Random``
    (the Monte Carlo design of Paper V) screen positions uniform over the crosshair area and
    depths uniform over the workspace, drawn anew every iteration.

Points are parametrised by two screen coordinates and a depth (thesis 7.1.3, after the
appendix of Sutherland 1968): for a camera ``P = K [R | -R C]`` the world point seen at pixel
``(u, v)`` at depth ``Z`` along the principal axis is

    X = C + Z R^T K^{-1} (u, v, 1)^T,

so ``P X ~ (u, v, 1)`` exactly and ``Z`` is the point's distance from the eye along the line of
sight.

References
----------
Sutherland, I. E. (1968). A head-mounted three dimensional display. AFIPS FJCC, appendix.
Tuceryan, M. and Navab, N. (2000). Single point active alignment method (SPAAM) for optical
see-through HMD calibration for AR. IEEE/ACM ISAR.
Strachey's LUX-free method for singly even magic squares: W. W. Rouse Ball and H. S. M.
Coxeter, *Mathematical Recreations and Essays*, 13th ed., ch. VII.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

__all__ = [
    "PATTERNS",
    "GRID_PATTERNS",
    "magic_square",
    "crosshair_grid",
    "pattern_depth_levels",
    "points_from_screen",
    "draw_constellations",
    "draw_constellation_variates",
    "draw_constellation_coordinates",
    "eye_points_into",
    "constellation_depths",
    "TRANSLATIONAL_AIMING_SD_M",
]

#: acquisition patterns on a crosshair grid (thesis 6.6)
GRID_PATTERNS = ("Static", "Sequential", "Magic")
#: every pattern the Monte Carlo engine knows (``Random`` is the design of Paper V)
PATTERNS = GRID_PATTERNS + ("Random",)
#: translational head-aiming precision of standing subjects, 16 mm (thesis 7.1.1, Paper II)
TRANSLATIONAL_AIMING_SD_M = 0.016


def normal_variates(rng: np.random.Generator, loc: float, scale: float, shape) -> np.ndarray:
    """``rng.normal(loc, scale, shape)``, the same numbers, about 1.7 times faster.

    numpy's ``Generator.normal`` draws each value as ``loc + scale * z`` with ``z`` the next
    standard normal; here the standard normals are drawn into one array
    (``rng.standard_normal``, the same draws in the same order) and scaled and shifted in
    place, the same two operations on each value, without ``normal``'s broadcasting loop.
    ``scale`` must be >= 0, as ``normal`` requires."""
    if not scale >= 0:
        raise InputError(f"expected a standard deviation >= 0, got {scale}", key="scale")
    z = rng.standard_normal(shape)
    z *= float(scale)
    z += float(loc)
    return z


def magic_square(k: int) -> np.ndarray:
    """A ``k x k`` magic square of the numbers 1..k**2 (every row, column and both diagonals
    sum to ``k (k**2 + 1) / 2``).

    Odd ``k``: the Siamese (de la Loubère) construction; ``k`` divisible by 4: the complement
    method (cells on the two diagonals of every 4x4 block replaced by ``k**2 + 1 - x``);
    ``k = 4m + 2``: Strachey's method from four odd squares of order ``k / 2``.
    """
    k = int(k)
    if k < 3:
        raise InputError(f"a magic square needs k >= 3, got {k}", key="k")
    if k % 2 == 1:
        return _siamese(k)
    if k % 4 == 0:
        i, j = np.indices((k, k))
        m = i * k + j + 1
        on_diag = ((i % 4) == (j % 4)) | (((i % 4) + (j % 4)) == 3)
        return np.where(on_diag, k * k + 1 - m, m)
    h = k // 2
    a = _siamese(h)
    q = h * h
    m = np.block([[a, a + 2 * q], [a + 3 * q, a + q]])
    s = (k - 2) // 4
    for r in range(h):
        cols = list(range(s))
        if r == h // 2:  # middle row: shift the swapped columns one to the right
            cols = list(range(1, s + 1))
        for c in cols:
            m[r, c], m[r + h, c] = m[r + h, c], m[r, c]
    for c in range(k - s + 1, k):
        for r in range(h):
            m[r, c], m[r + h, c] = m[r + h, c], m[r, c]
    return m


def _siamese(k: int) -> np.ndarray:
    m = np.zeros((k, k), dtype=int)
    r, c = 0, k // 2
    for n in range(1, k * k + 1):
        m[r, c] = n
        rr, cc = (r - 1) % k, (c + 1) % k
        if m[rr, cc]:
            rr, cc = (r + 1) % k, c
        r, c = rr, cc
    return m


def crosshair_grid(k: int, width_px: float, height_px: float, margin: float = 0.1) -> np.ndarray:
    """Screen positions ``(k*k, 2)`` of a ``k x k`` crosshair grid, row-major (row r, column c
    at index ``r*k + c``), evenly spaced over the display less ``margin`` of each side."""
    if k < 1:
        raise InputError(f"expected k >= 1, got {k}", key="k")
    us = np.linspace(margin * width_px, (1 - margin) * width_px, k)
    vs = np.linspace(margin * height_px, (1 - margin) * height_px, k)
    vv, uu = np.meshgrid(vs, us, indexing="ij")
    return np.column_stack([uu.ravel(), vv.ravel()])


def pattern_depth_levels(pattern: str, k: int, near_m: float, range_m: float) -> np.ndarray:
    """Depth (m, along the line of sight) of each crosshair of a ``k x k`` grid, row-major.

    ``Sequential``: level ``c*k + r`` of ``k**2`` levels evenly spaced over
    ``[near_m, near_m + range_m]`` (column-major acquisition); ``Magic``: level
    ``M[r, c] - 1`` with ``M`` = :func:`magic_square`; ``Static``: every crosshair at
    ``near_m + range_m / 2``.
    """
    n = k * k
    levels = near_m + range_m * (np.arange(n) / (n - 1) if n > 1 else np.zeros(1))
    r, c = np.divmod(np.arange(n), k)
    if pattern == "Static":
        return np.full(n, near_m + range_m / 2.0)
    if pattern == "Sequential":
        return levels[c * k + r]
    if pattern == "Magic":
        return levels[magic_square(k).ravel() - 1]
    raise InputError(f"expected one of {', '.join(GRID_PATTERNS)}, got {pattern!r}", key="pattern")


def points_from_screen(
    uv_px: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    R: np.ndarray | None = None,
    C: np.ndarray | None = None,
) -> np.ndarray:
    """World points seen at pixels ``uv_px (..., N, 2)`` at depths ``depth_m (..., N)``.

    ``X = C + Z R^T K^{-1} (u, v, 1)^T`` (thesis 7.1.3): the inverse of the pinhole projection
    at a given depth ``Z`` along the principal axis.
    """
    uv = np.asarray(uv_px, dtype=float)
    z = np.asarray(depth_m, dtype=float)
    x, y = _ray_coordinates(uv[..., 0], uv[..., 1], K)
    Xc = np.stack([x * z, y * z, np.broadcast_to(z, x.shape)], axis=-1)
    if R is not None and not np.array_equal(np.asarray(R), np.eye(3)):
        Xc = Xc @ np.asarray(R, dtype=float)  # rows: (R^T x)^T = x^T R
    if C is not None and np.any(np.asarray(C) != 0):
        Xc = Xc + np.asarray(C, dtype=float)
    return Xc


def _ray_coordinates(u, v, K):
    """``K^{-1} (u, v, 1)`` for upper-triangular ``K``, scaled to unit third component:
    the x and y of the ray through pixel ``(u, v)`` at depth 1."""
    K = np.asarray(K, dtype=float)
    if K[2, 0] != 0 or K[2, 1] != 0:
        raise InputError("expected an upper-triangular K", key="K")
    y = (v - K[1, 2] / K[2, 2]) * (K[2, 2] / K[1, 1])
    x = (u - K[0, 2] / K[2, 2] - K[0, 1] / K[2, 2] * y) * (K[2, 2] / K[0, 0])
    return x, y


def eye_points_into(u, v, depth_m, K, out: np.ndarray) -> np.ndarray:
    """:func:`points_from_screen` for ``R = I`` and ``C = 0`` (world = eye frame), written
    coordinate-first: ``out[0], out[1], out[2]`` = X, Y, Z of the points seen at pixels
    ``(u, v)`` (each ``(..., N)``) at depths ``depth_m``; the same numbers."""
    x, y = _ray_coordinates(np.asarray(u, dtype=float), np.asarray(v, dtype=float), K)
    z = np.asarray(depth_m, dtype=float)
    np.multiply(x, z, out=out[0])
    np.multiply(y, z, out=out[1])
    out[2] = z
    return out


def draw_constellations(
    pattern: str,
    n_points: int,
    iterations: int,
    rng: np.random.Generator,
    width_px: float,
    height_px: float,
    near_m: float,
    range_m: float,
    margin: float = 0.1,
    depth_jitter_m: float = TRANSLATIONAL_AIMING_SD_M,
):
    """Screen positions ``(B, N, 2)`` px and depths ``(B, N)`` m for ``B = iterations``.

    Grid patterns need ``n_points = k**2``; their crosshair positions are fixed and the depth of
    each point varies from iteration to iteration by ``N(0, depth_jitter_m)``, the user's
    translational head-aiming precision (thesis 7.1.1). ``Random`` draws
    ``u ~ U(margin W, (1-margin) W)``, ``v`` likewise, ``Z ~ U(near, near + range)``.

    The draws are :func:`draw_constellation_variates` (which do not depend on the depths) and
    the depths :func:`constellation_depths` of them.
    """
    uv, w = draw_constellation_variates(
        pattern, n_points, iterations, rng, width_px, height_px, margin, depth_jitter_m
    )
    return uv, constellation_depths(pattern, n_points, w, near_m, range_m)


def draw_constellation_variates(
    pattern: str,
    n_points: int,
    iterations: int,
    rng: np.random.Generator,
    width_px: float,
    height_px: float,
    margin: float = 0.1,
    depth_jitter_m: float = TRANSLATIONAL_AIMING_SD_M,
):
    """The random part of :func:`draw_constellations`: screen positions ``(B, N, 2)`` px and
    the depth variate ``(B, N)``, neither depending on the nearest depth or the depth range.

    The depth variate is ``U(0, 1)`` for ``Random`` (the fraction of the depth range; drawn as
    ``rng.uniform`` draws it, one double per point in the same order) and the
    ``N(0, depth_jitter_m)`` jitter (m) for the grid patterns.
    """
    u, v, w = draw_constellation_coordinates(
        pattern, n_points, iterations, rng, width_px, height_px, margin, depth_jitter_m
    )
    return np.stack([u, v], axis=-1), w


def draw_constellation_coordinates(
    pattern: str,
    n_points: int,
    iterations: int,
    rng: np.random.Generator,
    width_px: float,
    height_px: float,
    margin: float = 0.1,
    depth_jitter_m: float = TRANSLATIONAL_AIMING_SD_M,
):
    """:func:`draw_constellation_variates` with the screen positions apart: ``u``, ``v`` px
    and the depth variate, each ``(B, N)`` (the same draws; the grid patterns' ``u`` and
    ``v`` are read-only views of the crosshair grid)."""
    n = int(n_points)
    if pattern == "Random":
        u = rng.uniform(margin * width_px, (1 - margin) * width_px, (iterations, n))
        v = rng.uniform(margin * height_px, (1 - margin) * height_px, (iterations, n))
        return u, v, rng.random((iterations, n))
    k = math.isqrt(n)
    if k * k != n or k < 3:
        raise InputError(
            f"pattern {pattern} needs a square number of points >= 9 (k x k crosshairs), got {n}",
            key="n_points",
        )
    g = crosshair_grid(k, width_px, height_px, margin)
    u = np.broadcast_to(g[:, 0], (iterations, n))
    v = np.broadcast_to(g[:, 1], (iterations, n))
    return u, v, normal_variates(rng, 0.0, depth_jitter_m, (iterations, n))


def constellation_depths(
    pattern: str, n_points: int, variate: np.ndarray, near_m: float, range_m: float
) -> np.ndarray:
    """Depths ``(B, N)`` m of the points from their :func:`draw_constellation_variates`.

    ``Random``: ``near + (high - near) U`` with ``high = near + range``, the operations of
    ``rng.uniform(near, near + range)`` (numpy: ``low + (high - low) * next_double``), so the
    same numbers; grid patterns: the pattern's depth level of each crosshair plus the jitter.
    """
    if pattern == "Random":
        return near_m + ((near_m + range_m) - near_m) * variate
    k = math.isqrt(int(n_points))
    return pattern_depth_levels(pattern, k, near_m, range_m)[None, :] + variate
