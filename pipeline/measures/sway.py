"""Postural-sway measures: Sway Path, Distance from Center Point, Romberg coefficient, and the
standard posturography measures of Prieto et al. (1996).

Pure functions on arrays. Positions are ``(..., N, D)`` with time along axis ``-2`` and
``D = 2`` (horizontal plane: ML = x, AP = y in the RAS world frame, or centre of pressure) or
``D = 3``; leading axes are trials, so a whole study is measured in one call. Results are in the
unit of the input (metres in, metres out).

References
----------
Axelsson, M. (2011). Paper I/II of the thesis, ch. 3.3.1 and 6.1-6.2 (Sway Path, Distance from
Center Point, Romberg coefficient).
Prieto, T. E., Myklebust, J. B., Hoffmann, R. G., Lovett, E. G., & Myklebust, B. M. (1996).
Measures of postural steadiness: differences between healthy young and elderly adults. IEEE
Trans. Biomed. Eng. 43(9), 956-966.
Schubert, P., & Kirchner, M. (2014). Ellipse area calculations and their applicability in
posturography. Gait & Posture 39, 518-522.
Oliveira, L. F., Simpson, D. M., & Nadal, J. (1996). Calculation of area of stabilometric
signals using principal component analysis. Physiol. Meas. 17, 305-312.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..lazy import module

if TYPE_CHECKING:
    from scipy import stats as sst
else:
    sst = module("scipy.stats", __name__, "sst")  # imported on first use

from ..errors import InputError

__all__ = [
    "sway_path",
    "distance_from_center_point",
    "distances_from_center_point",
    "binned_distance_from_center_point",
    "romberg_coefficient",
    "romberg_quotient",
    "romberg_forms",
    "mean_distance",
    "rms_distance",
    "rms_ml",
    "rms_ap",
    "range_ml",
    "range_ap",
    "mean_velocity",
    "ellipse_area_95",
    "principal_sway_direction",
    "sway_measures",
]


def _pos(positions, min_dim: int = 2) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim < 2 or p.shape[-1] not in (2, 3) or p.shape[-1] < min_dim:
        raise InputError(
            f"positions must be (..., N, 2) or (..., N, 3); got shape {p.shape}", key="positions"
        )
    return p


def _plane(positions) -> np.ndarray:
    p = _pos(positions)
    return p[..., :2]


def sway_path(positions) -> np.ndarray:
    """Sway Path: the distance accumulated by the position over the recording.

    :math:`SP = \\sum_{i=1}^{N-1} \\lVert p_{i+1} - p_i \\rVert` (thesis ch. 6.1.1, Paper I;
    Prieto et al. 1996 call it the total excursion, TOTEX). Works in 2-D or 3-D, in the unit of
    the input; returns a scalar for ``(N, D)`` and an array for batched input.
    """
    p = _pos(positions)
    return np.sqrt((np.diff(p, axis=-2) ** 2).sum(axis=-1)).sum(axis=-1)


def distances_from_center_point(positions) -> np.ndarray:
    """Per-sample Euclidean distances from the mean position (the centre point),
    :math:`d_i = \\lVert p_i - \\bar p \\rVert` (Paper I; the data of the Weibull fit, Fig. 6.2)."""
    p = _pos(positions)
    return np.sqrt(((p - p.mean(axis=-2, keepdims=True)) ** 2).sum(axis=-1))


def distance_from_center_point(positions) -> np.ndarray:
    """Distance from Center Point: the mean distance of the positions from their mean position.

    :math:`DCP = \\frac1N \\sum_i \\lVert p_i - \\bar p \\rVert` — "a standard deviation in three
    dimensions, effectively measuring precision" (thesis ch. 6.1.1, Paper I). For 2-D input it
    equals Prieto's mean distance (MDIST).
    """
    return distances_from_center_point(positions).mean(axis=-1)


def binned_distance_from_center_point(positions, n_bins: int = 10) -> np.ndarray:
    """Distance from Center Point in ``n_bins`` consecutive equal bins of the series.

    The thesis splits the 30 s into ten bins of 3 s (ch. 6.1.2, Fig. 6.1); each bin has its own
    centre point. With a uniform rate, bin ``b`` (0-based) holds samples
    ``floor(b N / n_bins) .. floor((b + 1) N / n_bins) - 1``. Returns ``(..., n_bins)``.
    """
    p = _pos(positions)
    n = p.shape[-2]
    if n < n_bins:
        raise InputError(f"{n} samples cannot be split into {n_bins} bins", key="bins")
    edges = (np.arange(n_bins + 1) * n) // n_bins
    if np.all(np.diff(edges) == edges[1]) and n % n_bins == 0:
        m = n // n_bins
        r = p.reshape(p.shape[:-2] + (n_bins, m, p.shape[-1]))
        return distance_from_center_point(r)
    return np.stack(
        [distance_from_center_point(p[..., a:b, :]) for a, b in zip(edges[:-1], edges[1:])], axis=-1
    )


def romberg_coefficient(eyes_closed, eyes_open, log: bool = False) -> np.ndarray:
    """Romberg coefficient as the thesis defines it: eyes-open over eyes-closed Sway Path.

    :math:`RC = SP_{open} / SP_{closed}` (thesis ch. 3.3.1: "the ratio between the length of
    the sway path in a subject with open eyes to the sway path with eyes closed", which is
    normally about 40 % longer; ch. 6.1.2 reports 0.73, SD 0.09). With ``log=True`` the
    log-ratio :math:`\\ln(SP_{open} / SP_{closed})`, symmetric about 0. The common clinical
    form, closed over open, is :func:`romberg_quotient`. Scalars or per-subject arrays.
    """
    c = np.asarray(eyes_closed, dtype=float)
    o = np.asarray(eyes_open, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = o / c
    return np.log(r) if log else r


def romberg_quotient(eyes_closed, eyes_open) -> np.ndarray:
    """Romberg quotient, the clinical form: :math:`RQ = SP_{closed} / SP_{open} = 1 / RC`."""
    c = np.asarray(eyes_closed, dtype=float)
    o = np.asarray(eyes_open, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return c / o


def romberg_forms(eyes_closed, eyes_open) -> dict:
    """The Romberg coefficient (open / closed), the quotient (closed / open) and the
    log-coefficient, summarised over subjects.

    Returns ``{"coefficient", "quotient"`` (per-subject arrays), ``"coefficient_mean",
    "coefficient_sd", "quotient_mean", "quotient_sd", "log_coefficient_mean",
    "log_coefficient_sd", "geometric_mean_coefficient", "n"}`` (SD with ddof = 1;
    ``geometric_mean_coefficient = exp(mean ln RC)``). Subjects without two positive paths
    are left out.
    """
    c = np.atleast_1d(np.asarray(eyes_closed, dtype=float))
    o = np.atleast_1d(np.asarray(eyes_open, dtype=float))
    ok = np.isfinite(c) & np.isfinite(o) & (c > 0) & (o > 0)
    c, o = c[ok], o[ok]
    n = len(c)

    def sd(v):
        return float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")

    def mean(v):
        return float(v.mean()) if n else float("nan")

    rc, rq = o / c, c / o
    lr = np.log(rc)
    return {
        "coefficient": rc,
        "quotient": rq,
        "coefficient_mean": mean(rc),
        "coefficient_sd": sd(rc),
        "quotient_mean": mean(rq),
        "quotient_sd": sd(rq),
        "log_coefficient_mean": mean(lr),
        "log_coefficient_sd": sd(lr),
        "geometric_mean_coefficient": float(np.exp(lr.mean())) if n else float("nan"),
        "n": int(n),
    }


# ----------------------------------------------------------------------------- Prieto 1996
def _centred(positions) -> np.ndarray:
    p = _plane(positions)
    return p - p.mean(axis=-2, keepdims=True)


def mean_distance(positions) -> np.ndarray:
    """Mean distance MDIST: :math:`\\frac1N\\sum_i \\sqrt{ML_i^2 + AP_i^2}` of the mean-removed
    horizontal-plane series (Prieto et al. 1996, eq. 4)."""
    c = _centred(positions)
    return np.sqrt((c**2).sum(axis=-1)).mean(axis=-1)


def rms_distance(positions) -> np.ndarray:
    """RMS distance RDIST: :math:`\\sqrt{\\frac1N\\sum_i (ML_i^2 + AP_i^2)}` (Prieto 1996, eq. 5)."""
    c = _centred(positions)
    return np.sqrt((c**2).sum(axis=-1).mean(axis=-1))


def rms_ml(positions) -> np.ndarray:
    """RMS of the mean-removed medio-lateral (x) series, :math:`\\sqrt{\\frac1N\\sum ML_i^2}`
    (Prieto 1996, eq. 6; population form, ddof = 0)."""
    return np.sqrt((_centred(positions)[..., 0] ** 2).mean(axis=-1))


def rms_ap(positions) -> np.ndarray:
    """RMS of the mean-removed antero-posterior (y) series (Prieto 1996, eq. 6)."""
    return np.sqrt((_centred(positions)[..., 1] ** 2).mean(axis=-1))


def range_ml(positions) -> np.ndarray:
    """Range of the medio-lateral series, :math:`\\max ML - \\min ML` (Prieto 1996, eq. 8)."""
    p = _plane(positions)[..., 0]
    return p.max(axis=-1) - p.min(axis=-1)


def range_ap(positions) -> np.ndarray:
    """Range of the antero-posterior series, :math:`\\max AP - \\min AP` (Prieto 1996, eq. 8)."""
    p = _plane(positions)[..., 1]
    return p.max(axis=-1) - p.min(axis=-1)


def mean_velocity(positions, rate_hz: float) -> np.ndarray:
    """Mean velocity MVELO = TOTEX / T (Prieto 1996, eq. 10), horizontal plane.

    :math:`T = (N - 1) / f_s` is the duration spanned by the N samples at ``rate_hz``; TOTEX is
    the horizontal-plane :func:`sway_path`. Unit: input unit per second.
    """
    p = _plane(positions)
    n = p.shape[-2]
    return sway_path(p) / ((n - 1) / float(rate_hz))


def ellipse_area_95(
    positions, kind: str = "prediction", distribution: str = "F", level: float = 0.95
) -> np.ndarray:
    """Area of the 95 % ellipse of the horizontal-plane positions.

    Parameters
    ----------
    kind : {"prediction", "confidence"}
        ``"prediction"``: the ellipse expected to contain ``level`` of the sway positions (what
        posturography calls the sway area). ``"confidence"``: the confidence region of the mean
        position (area shrinks with 1/N).
    distribution : {"F", "chi2"}
        Quantile used. With ``"F"`` and ``"prediction"`` this is Prieto et al.'s (1996, eq. 18)
        95 % "confidence ellipse" area :math:`2\\pi F_{.95}[2, N-2]\\,
        \\sqrt{s_{ML}^2 s_{AP}^2 - s_{MLAP}^2}`; ``"chi2"`` is its large-sample form
        :math:`\\pi \\chi^2_{.95}(2) \\sqrt{\\det S}` (Schubert & Kirchner 2014).

    Notes
    -----
    S is the covariance with divisor N (Prieto's convention). Confidence ellipse of the mean:
    :math:`\\pi\\, \\frac{2(N-1)}{N(N-2)} F_{.95}[2, N-2] \\sqrt{\\det S'}` with the unbiased
    :math:`S'` (Hotelling's :math:`T^2`), or :math:`\\pi \\chi^2_{.95}(2) \\sqrt{\\det S}/N`.
    Unit: input unit squared.
    """
    if kind not in ("prediction", "confidence"):
        raise InputError(f"kind must be 'prediction' or 'confidence', got {kind!r}", key="kind")
    if distribution not in ("F", "chi2"):
        raise InputError(
            f"distribution must be 'F' or 'chi2', got {distribution!r}", key="distribution"
        )
    c = _centred(positions)
    n = c.shape[-2]
    sxx = (c[..., 0] ** 2).mean(axis=-1)
    syy = (c[..., 1] ** 2).mean(axis=-1)
    sxy = (c[..., 0] * c[..., 1]).mean(axis=-1)
    det = np.sqrt(np.maximum(sxx * syy - sxy**2, 0.0))
    if distribution == "F":
        f = sst.f.ppf(level, 2, n - 2)
        if kind == "prediction":
            return 2 * np.pi * f * det
        return np.pi * 2 * (n - 1) / (n * (n - 2)) * f * det * n / (n - 1)
    chi = sst.chi2.ppf(level, 2)
    return np.pi * chi * det if kind == "prediction" else np.pi * chi * det / n


def principal_sway_direction(positions) -> np.ndarray:
    """Principal sway direction in degrees: the angle of the major axis of the horizontal-plane
    covariance from the antero-posterior (y) axis, positive towards right (x), in [-90, 90).

    :math:`\\theta = \\operatorname{atan2}(v_x, v_y)` of the eigenvector v of the largest
    eigenvalue of the ML-AP covariance (Oliveira et al. 1996), folded into [-90°, 90°). 0°:
    pure anterior-posterior sway; ±90°: medio-lateral.
    """
    c = _centred(positions)
    sxx = (c[..., 0] ** 2).mean(axis=-1)
    syy = (c[..., 1] ** 2).mean(axis=-1)
    sxy = (c[..., 0] * c[..., 1]).mean(axis=-1)
    # major-axis angle from x: 0.5 atan2(2 sxy, sxx - syy); convert to angle from y
    phi_x = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    theta = np.degrees(np.pi / 2 - phi_x)
    return (theta + 90.0) % 180.0 - 90.0


#: samples per component in one chunk of the batched kernel: every temporary is a few such
#: arrays (256 KiB of float64 each), so a batch of any size runs in cache-sized pieces
CHUNK_SAMPLES = 1 << 15

MEASURES = (
    "sway_path",
    "distance_from_center_point",
    "sway_path_horizontal",
    "mean_distance",
    "rms_distance",
    "rms_ml",
    "rms_ap",
    "range_ml",
    "range_ap",
    "mean_velocity",
    "ellipse_area_95",
    "principal_sway_direction_deg",
)
COUNTS = ("n_missing", "n_gaps")


def _components(positions) -> tuple[list[np.ndarray], tuple, int]:
    """Per-axis ``(T, N)`` views of the positions, their leading shape, and N.

    ``positions`` is an array ``(..., N, D)`` (interleaved; the axes are strided views, not
    copies) or a sequence of D planar arrays ``(..., N)`` of equal shape (x, y[, z]).
    """
    if isinstance(positions, (list, tuple)):
        comps = [np.asarray(c, dtype=float) for c in positions]
        shapes = {c.shape for c in comps}
        if len(comps) not in (2, 3) or len(shapes) != 1 or comps[0].ndim < 1:
            raise InputError(
                f"planar positions must be 2 or 3 arrays (..., N) of one shape; got "
                f"{[c.shape for c in comps]}",
                key="positions",
            )
    else:
        p = _pos(positions)
        comps = [p[..., k] for k in range(p.shape[-1])]
    lead, n = comps[0].shape[:-1], comps[0].shape[-1]
    return [c.reshape(-1, n) for c in comps], lead, n


class _Work:
    """Reused buffers of one batched call: two ``(rows, N - 1)`` step arrays and three
    ``(rows, N)`` arrays (centred positions and a scratch one), sliced for a short last chunk."""

    def __init__(self, rows: int, n: int):
        self.steps = [np.empty((rows, max(n - 1, 0))) for _ in range(2)]
        self.full = [np.empty((rows, n)) for _ in range(3)]

    def take(self, r: int):
        return [a[:r] for a in self.steps], [a[:r] for a in self.full]


def _chunk_measures(
    cs: list[np.ndarray], rate_hz: float, out: dict, rows: slice, work: _Work
) -> None:
    """Every measure of the trials ``cs[k][i]`` (one ``(T, N)`` array per axis) into ``out``,
    with no allocation of sample-sized arrays (the steps and centred positions live in
    ``work``)."""
    x, y = cs[0], cs[1]
    z = cs[2] if len(cs) == 3 else None
    # a NaN or infinity anywhere makes a component's sum non-finite: then the masked rule
    if not all(np.isfinite(c.sum()) for c in cs):
        _chunk_measures_gaps(cs, rate_hz, out, rows)
        return
    r, n = x.shape
    (s1, s2), (cx, cy, tmp) = work.take(r)
    out["n_missing"][rows] = 0
    out["n_gaps"][rows] = 0
    # steps (path)
    np.subtract(x[:, 1:], x[:, :-1], out=s1)
    s1 *= s1
    np.subtract(y[:, 1:], y[:, :-1], out=s2)
    s2 *= s2
    s1 += s2  # dx² + dy²
    if z is not None:
        np.subtract(z[:, 1:], z[:, :-1], out=s2)
        s2 *= s2
        s2 += s1  # (dx² + dy²) + dz²
        out["sway_path"][rows] = np.sqrt(s2, out=s2).sum(axis=1)
    sp_h = np.sqrt(s1, out=s1).sum(axis=1)
    out["sway_path_horizontal"][rows] = sp_h
    if z is None:
        out["sway_path"][rows] = sp_h
    # centred positions (distances, covariance)
    np.subtract(x, x.mean(axis=1, keepdims=True), out=cx)
    np.subtract(y, y.mean(axis=1, keepdims=True), out=cy)
    sxy = np.multiply(cx, cy, out=tmp).sum(axis=1) / n
    cx *= cx
    cy *= cy
    sxx = cx.sum(axis=1) / n
    syy = cy.sum(axis=1) / n
    cx += cy  # r² = cx² + cy²
    out["rms_distance"][rows] = np.sqrt(cx.sum(axis=1) / n)
    if z is not None:
        np.subtract(z, z.mean(axis=1, keepdims=True), out=tmp)
        tmp *= tmp
        tmp += cx  # (cx² + cy²) + cz²
        out["distance_from_center_point"][rows] = np.sqrt(tmp, out=tmp).sum(axis=1) / n
    out["mean_distance"][rows] = np.sqrt(cx, out=cx).sum(axis=1) / n
    if z is None:
        out["distance_from_center_point"][rows] = out["mean_distance"][rows]
    out["range_ml"][rows] = x.max(axis=1) - x.min(axis=1)
    out["range_ap"][rows] = y.max(axis=1) - y.min(axis=1)
    _keep(out, rows, sxx, syy, sxy, n, n - 1)


def _keep(out, rows, sxx, syy, sxy, n, n_steps) -> None:
    """Per-row moments and counts, finished for every row at once by :func:`_finish`."""
    out["_sxx"][rows], out["_syy"][rows], out["_sxy"][rows] = sxx, syy, sxy
    out["_n"][rows], out["_steps"][rows] = n, n_steps


def _finish(out: dict, rate_hz: float) -> None:
    """The measures made of the per-row moments (covariance, counts), over all rows."""
    sxx, syy, sxy = out.pop("_sxx"), out.pop("_syy"), out.pop("_sxy")
    n, n_steps = out.pop("_n"), out.pop("_steps")
    with np.errstate(invalid="ignore", divide="ignore"):
        det = np.sqrt(np.maximum(sxx * syy - sxy**2, 0.0))
        theta = np.degrees(np.pi / 2 - 0.5 * np.arctan2(2 * sxy, sxx - syy))
        out["rms_ml"] = np.sqrt(sxx)
        out["rms_ap"] = np.sqrt(syy)
        out["mean_velocity"] = out["sway_path_horizontal"] / (n_steps / float(rate_hz))
        out["ellipse_area_95"] = 2 * np.pi * _f95(n) * det
        out["principal_sway_direction_deg"] = (theta + 90.0) % 180.0 - 90.0
        few = n < 3  # fewer than 3 present samples: no measure
        if few.any():
            for k in MEASURES:
                out[k][few] = np.nan


def _f95(n: np.ndarray) -> np.ndarray:
    """``F_.95[2, n - 2]`` per element, one quantile call per distinct n (NaN for n < 3)."""
    u, inv = np.unique(n, return_inverse=True)
    with np.errstate(invalid="ignore"):
        q = np.where(u >= 3, sst.f.ppf(0.95, 2, np.maximum(u, 3) - 2), np.nan)
    return q[inv]


def _chunk_measures_gaps(cs: list[np.ndarray], rate_hz: float, out: dict, rows: slice) -> None:
    """The masked form of :func:`_chunk_measures` for chunks with missing samples: a gap
    breaks the path (a step counts only when both its samples are present), and distances,
    covariance and ranges are taken over the present samples."""
    x, y = cs[0], cs[1]
    z = cs[2] if len(cs) == 3 else None
    fin = np.isfinite(x) & np.isfinite(y)
    if z is not None:
        fin &= np.isfinite(z)
    n = fin.sum(axis=1)
    valid = fin[:, 1:] & fin[:, :-1]
    miss = ~fin
    out["n_missing"][rows] = miss.sum(axis=1)
    out["n_gaps"][rows] = miss[:, 0] + (miss[:, 1:] & fin[:, :-1]).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.diff(x, axis=1) ** 2 + np.diff(y, axis=1) ** 2
        if z is not None:
            out["sway_path"][rows] = np.where(valid, np.sqrt(h + np.diff(z, axis=1) ** 2), 0.0).sum(
                axis=1
            )
        sp_h = np.where(valid, np.sqrt(h), 0.0).sum(axis=1)
        out["sway_path_horizontal"][rows] = sp_h
        if z is None:
            out["sway_path"][rows] = sp_h

        def centred(c):
            m = np.where(fin, c, 0.0).sum(axis=1, keepdims=True) / n[:, None]
            return np.where(fin, c - m, 0.0)

        cx, cy = centred(x), centred(y)
        sxx = (cx * cx).sum(axis=1) / n
        syy = (cy * cy).sum(axis=1) / n
        sxy = (cx * cy).sum(axis=1) / n
        r2 = cx * cx + cy * cy
        out["rms_distance"][rows] = np.sqrt(r2.sum(axis=1) / n)
        out["mean_distance"][rows] = np.sqrt(r2).sum(axis=1) / n
        if z is not None:
            cz = centred(z)
            out["distance_from_center_point"][rows] = np.sqrt(r2 + cz * cz).sum(axis=1) / n
        else:
            out["distance_from_center_point"][rows] = out["mean_distance"][rows]
        for key, c in (("range_ml", x), ("range_ap", y)):
            out[key][rows] = np.where(fin, c, -np.inf).max(axis=1) - np.where(fin, c, np.inf).min(
                axis=1
            )
    _keep(out, rows, sxx, syy, sxy, n, valid.sum(axis=1))


def sway_measures(positions, rate_hz: float, chunk_samples: int | None = None) -> dict:
    """All sway measures of a (batch of) position series, as a dict of arrays.

    Parameters
    ----------
    positions : array_like (..., N, D) or sequence of D arrays (..., N)
        ``D = 2`` (horizontal plane, or centre of pressure) or ``D = 3``; interleaved
        ``(..., N, D)`` or planar ``(x, y[, z])``, each read in place (no copy of the input).
    rate_hz : float
        Sampling rate.
    chunk_samples : int, optional
        Samples per axis handled at once (default :data:`CHUNK_SAMPLES`); trials are taken
        whole, several per chunk when they are short, so temporaries stay a few chunks large
        whatever the batch size.

    Returns
    -------
    dict
        ``sway_path`` (3-D if given 3-D, else 2-D), ``distance_from_center_point`` (same),
        ``sway_path_horizontal``, ``mean_distance``, ``rms_distance``, ``rms_ml``, ``rms_ap``,
        ``range_ml``, ``range_ap``, ``mean_velocity``, ``ellipse_area_95`` (prediction, F:
        Prieto's formula), ``principal_sway_direction_deg``, in the unit of the input, and the
        counts ``n_missing`` (samples with a non-finite coordinate) and ``n_gaps`` (runs of
        such samples), each of the leading shape.

    Notes
    -----
    Missing samples (NaN in any coordinate) follow one rule: a gap breaks the path (a step
    counts only when both its samples are present, so the path and the mean velocity, whose
    duration is the number of counted steps over the rate, leave the gap out), and the
    distances, the covariance and the ranges are taken over the present samples. A trial with
    fewer than three present samples gets NaN.
    """
    cs, lead, n = _components(positions)
    t_all = cs[0].shape[0]
    out = {k: np.empty(t_all) for k in MEASURES + ("_sxx", "_syy", "_sxy")}
    out.update({k: np.zeros(t_all, dtype=np.int64) for k in COUNTS + ("_n", "_steps")})
    step = max(1, int(chunk_samples or CHUNK_SAMPLES) // max(n, 1))
    work = _Work(min(step, t_all), n)
    for a in range(0, t_all, step):
        rows = slice(a, min(a + step, t_all))
        _chunk_measures([c[rows] for c in cs], rate_hz, out, rows, work)
    _finish(out, rate_hz)
    return {k: (v.reshape(lead) if lead else v[0]) for k, v in out.items()}
