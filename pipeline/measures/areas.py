"""Sway areas beyond the 95 % ellipse: convex hull, Prieto's 95 % confidence circle, and the
sway area per second.

Pure functions on arrays. Positions are ``(..., N, 2|3)`` with time along axis ``-2``; only the
horizontal plane (ML = x, AP = y) is used; leading axes are trials. Areas are in the input
unit squared (metres in, m^2 out). The 95 % ellipse itself is
:func:`pipeline.measures.sway.ellipse_area_95`.

References
----------
Prieto, T. E., Myklebust, J. B., Hoffmann, R. G., Lovett, E. G., & Myklebust, B. M. (1996).
Measures of postural steadiness: differences between healthy young and elderly adults. IEEE
Trans. Biomed. Eng. 43(9), 956-966 (AREA-CC, AREA-SW).
Hufschmidt, A., Dichgans, J., Mauritz, K.-H., & Hufschmidt, M. (1980). Some methods and
parameters of body sway quantification and their neurological applications. Arch. Psychiatr.
Nervenkr. 228, 135-150 (the area swept per unit time).
Barber, C. B., Dobkin, D. P., & Huhdanpaa, H. (1996). The Quickhull algorithm for convex
hulls. ACM Trans. Math. Softw. 22(4), 469-483 (``scipy.spatial.ConvexHull``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..lazy import module

if TYPE_CHECKING:
    from scipy import spatial
else:
    spatial = module("scipy.spatial", __name__, "spatial")  # imported on first use

from ..errors import InputError
from .sway import mean_distance, rms_distance

__all__ = ["convex_hull_area", "confidence_circle_area_95", "sway_area_per_second", "area_measures"]

#: one-sided standard normal quantile Prieto's 95 % confidence circle uses
Z_ONE_SIDED_95 = 1.645


def _plane(positions) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim < 2 or p.shape[-1] not in (2, 3):
        raise InputError(
            f"positions must be (..., N, 2) or (..., N, 3); got shape {p.shape}", key="positions"
        )
    return p[..., :2]


def convex_hull_area(positions) -> np.ndarray:
    """Area of the convex hull of the horizontal-plane positions: the smallest convex polygon
    holding every sample (Quickhull, ``scipy.spatial.ConvexHull``; in 2-D its ``volume`` is
    the area). Collinear or coincident points enclose no area: 0. Non-finite samples are
    left out. Unlike the ellipse it makes no distributional assumption, and it grows with
    the trial length and with every outlier."""
    p = _plane(positions)
    flat = p.reshape((-1,) + p.shape[-2:])
    out = np.empty(flat.shape[0])
    for i, q in enumerate(flat):
        q = q[np.isfinite(q).all(axis=1)]
        if len(q) < 3:
            out[i] = 0.0
            continue
        try:
            out[i] = spatial.ConvexHull(q).volume
        except spatial.QhullError:
            out[i] = 0.0  # degenerate: all points on a line
    return out.reshape(p.shape[:-2]) if p.ndim > 2 else out[0]


def confidence_circle_area_95(positions, z: float = Z_ONE_SIDED_95) -> np.ndarray:
    """Prieto's 95 % confidence circle: :math:`AREA\\text{-}CC = \\pi (MDIST + z_{.05}
    s_{RD})^2` with :math:`s_{RD} = \\sqrt{RDIST^2 - MDIST^2}` the standard deviation (divisor
    N) of the radial distance and :math:`z_{.05} = 1.645`, the one-sided 95 % normal quantile
    (Prieto et al. 1996, AREA-CC): the circle about the mean position expected to hold
    95 % of the radial distances if they were normal."""
    md = mean_distance(positions)
    rd = rms_distance(positions)
    s_rd = np.sqrt(np.maximum(rd**2 - md**2, 0.0))
    return np.pi * (md + float(z) * s_rd) ** 2


def sway_area_per_second(positions, rate_hz) -> np.ndarray:
    """Sway area per second: the area swept by the line from the mean position to the
    position, per unit time (Hufschmidt et al. 1980; Prieto et al. 1996, AREA-SW),

    :math:`AREA\\text{-}SW = \\frac{1}{2T} \\sum_{i=1}^{N-1} |AP_{i+1} ML_i - AP_i ML_{i+1}|`

    on the mean-removed series, with :math:`T = (N-1)/f_s` the time the N samples span (the
    same T as :func:`pipeline.measures.sway.mean_velocity`; Prieto writes the record
    duration, N/f_s, which differs by one sample). Unit: input unit squared per second."""
    p = _plane(positions)
    c = p - p.mean(axis=-2, keepdims=True)
    ml, ap = c[..., 0], c[..., 1]
    tri = np.abs(ap[..., 1:] * ml[..., :-1] - ap[..., :-1] * ml[..., 1:]).sum(axis=-1)
    n = p.shape[-2]
    return tri / (2.0 * (n - 1) / float(rate_hz))


def area_measures(positions, rate_hz) -> dict:
    """``convex_hull_area``, ``confidence_circle_area_95`` and ``sway_area_per_second`` of a
    (batch of) position series, as a dict of arrays in the input's units."""
    return {
        "convex_hull_area": convex_hull_area(positions),
        "confidence_circle_area_95": confidence_circle_area_95(positions),
        "sway_area_per_second": sway_area_per_second(positions, rate_hz),
    }
