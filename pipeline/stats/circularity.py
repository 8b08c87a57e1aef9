"""Is head-aiming scatter circular? Per-dataset correlation, SD ratio and isotropy (Paper IV).

Thesis section 6.4.2 (Paper IV, figs. 6.10-6.11) asks whether the 2-D scatter of pitch and yaw
around the mean direction of each dataset (subject x direction x repetition) can be taken as
circular, with three tools:

1. the Pearson correlation of pitch and yaw per dataset (an elliptical or linear scatter is
   correlated): its distribution should have its mode near 0 (fig. 6.10);
2. the ratio SD(pitch) / SD(yaw) per dataset: its mode should be near 1 (fig. 6.11);
3. a chi-square test of independence of the two marginal distributions (correlation and SD
   ratio, binned), "comparing observed and expected frequencies".

The thesis's third step does not test circularity itself, and its chi-square counts every
dataset as independent although each subject contributes many, so it is kept as a labelled
replication. Added:

- per dataset, the axis ratio ``sqrt(λ_min/λ_max)`` of the covariance ellipse with a
  confidence interval on the effective number of independent samples of second moments
  (head-tracker samples at 60-120 Hz are strongly autocorrelated), and the *equivalence*
  decision "circular" when the interval's lower end exceeds a stated margin (default 0.8);
  :func:`circular_fraction` is the fraction of datasets shown circular that way (not the
  fraction of non-rejections of a test with a dozen effective samples);
- the likelihood-ratio (sphericity) test that the covariance is ``σ² I``
  (:func:`isotropy_test`) on the same effective sample size;
- across datasets, with the subject as the unit: :func:`subject_axis_ratio_test` (is the
  subjects' typical axis ratio above the margin?) and :func:`clustered_association` (the
  thesis's association of correlation and SD ratio, tested on subjects' own correlations).

References
----------
Axholt, M. (2011). Dissertation No. 1402, Linköping University, section 6.4 (Paper IV).
Mauchly, J. W. (1940). Significance test for sphericity of a normal n-variate distribution.
Ann. Math. Stat. 11, 204-209.
Anderson, T. W. (2003). An Introduction to Multivariate Statistical Analysis, 3rd ed. Wiley,
section 10.7 (sphericity test, Bartlett's correction factor), 7.2 (Bartlett decomposition).
Lawley, D. N. (1956). Tests of significance for the latent roots of covariance and correlation
matrices. Biometrika 43, 128-136.
Sokal, A. (1997). Monte Carlo methods in statistical mechanics: foundations and new
algorithms. In Functional Integration, Springer, 131-192 (integrated autocorrelation time,
automatic windowing).
Scott, D. W. (1992). Multivariate Density Estimation. Wiley (the bandwidth rule).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..lazy import module

if TYPE_CHECKING:
    from scipy import stats as sst
else:
    sst = module("scipy.stats", __name__, "sst")  # imported on first use

from ..errors import InputError
from .apa import apa_chi2, apa_effect, apa_t, format_number
from .autocorrelation import (
    effective_sample_size_second_moments,
    effective_sample_sizes_second_moments,
    integrated_autocorrelation_time,
)
from .result import TestResult

__all__ = [
    "pitch_yaw_correlation",
    "sd_ratio",
    "kde_mode",
    "integrated_autocorrelation_time",
    "effective_sample_size",
    "isotropy_test",
    "circularity_table",
    "circular_fraction",
    "axis_ratio_interval",
    "subject_axis_ratio_test",
    "clustered_association",
    "marginal_independence_chi2",
]


def _pair(yaw, pitch):
    y = np.asarray(yaw, dtype=float).ravel()
    p = np.asarray(pitch, dtype=float).ravel()
    if y.shape != p.shape:
        raise InputError(
            f"yaw and pitch must have the same length, got {y.size} and {p.size}", key="pitch"
        )
    ok = np.isfinite(y) & np.isfinite(p)
    return y[ok], p[ok]


def pitch_yaw_correlation(yaw, pitch) -> float:
    """Pearson correlation of pitch and yaw of one dataset (thesis fig. 6.10).

    ``r = Σ (y_i - ȳ)(p_i - p̄) / sqrt(Σ (y_i - ȳ)² Σ (p_i - p̄)²)``; NaN pairs left out.
    """
    y, p = _pair(yaw, pitch)
    if len(y) < 3 or y.std() == 0 or p.std() == 0:
        return float("nan")
    return float(np.corrcoef(y, p)[0, 1])


def sd_ratio(yaw, pitch) -> float:
    """Ratio of the standard deviations ``SD(pitch) / SD(yaw)`` (thesis fig. 6.11; 1 = equal)."""
    y, p = _pair(yaw, pitch)
    if len(y) < 2:
        return float("nan")
    sy = y.std(ddof=1)
    return float(p.std(ddof=1) / sy) if sy > 0 else float("nan")


def kde_mode(values, bw_method="scott", grid: int = 4096) -> tuple[float, float]:
    """Mode of a Gaussian kernel density estimate, and the bandwidth used.

    The density is ``scipy.stats.gaussian_kde`` with Scott's rule by default: kernel SD
    ``h = σ̂ n^{-1/5}`` (Scott 1992, eq. 6.42, one dimension). The mode is the maximum of the
    density on ``grid`` points spanning ``[min - 3h, max + 3h]``.

    Returns
    -------
    (mode, bandwidth) : tuple of float
        In the units of ``values``; NaN when fewer than two distinct finite values.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) < 2 or np.ptp(v) == 0:
        return float("nan"), float("nan")
    kde = sst.gaussian_kde(v, bw_method=bw_method)
    h = float(np.sqrt(kde.covariance[0, 0]))
    x = np.linspace(v.min() - 3 * h, v.max() + 3 * h, grid)
    return float(x[np.argmax(kde(x))]), h


def effective_sample_size(yaw, pitch) -> float:
    """Independent samples a dataset is worth for its covariance matrix: ``n / τ₂`` with τ₂
    the largest autocorrelation time of ``yaw²``, ``pitch²`` and ``yaw·pitch`` (centred;
    :func:`pipeline.stats.autocorrelation.effective_sample_size_second_moments`). The
    autocorrelation time of the series themselves (that of a mean) is about twice as long
    for AR(1) sway and would make every covariance test too conservative."""
    y, p = _pair(yaw, pitch)
    return effective_sample_size_second_moments(y, p)


#: Monte Carlo draws of the Wishart reference distribution of the sample axis ratio, and
#: their fixed seed (common random numbers: the interval is a deterministic function of the data)
WISHART_DRAWS = 4000
WISHART_SEED = 20110511


def _wishart_axis_ratios(nu: float, a0, draws) -> np.ndarray:
    """Sample axis ratios ``sqrt(l_min / l_max)`` of ``W_2(nu, diag(1, a0²))`` matrices, for one
    fixed set of Bartlett-decomposition draws and each ``a0`` (the reference distribution
    :func:`axis_ratio_interval` inverts; used by the tests).

    Bartlett (1933): ``A = L Lᵀ``, ``L = [[c1, 0], [z, c2]]`` with ``c1² ~ χ²(ν)``,
    ``c2² ~ χ²(ν - 1)``, ``z ~ N(0, 1)`` independent, is ``W_2(ν, I)``; ``S = D A D`` with
    ``D = diag(1, a0)`` is ``W_2(ν, diag(1, a0²))``. The eigenvalues of the 2 x 2 matrix in
    closed form. The ratio depends on the scale only through ``a0`` (rotation and overall
    scale do not change it). ``draws`` from :func:`_bartlett_draws`.
    """
    s11, b12, b22 = draws
    a0 = np.asarray(a0, float)[..., None]
    s12 = a0 * b12
    s22 = a0**2 * b22
    half_tr = 0.5 * (s11 + s22)
    disc = np.sqrt(np.maximum(0.25 * (s11 - s22) ** 2 + s12**2, 0.0))
    lo, hi = half_tr - disc, half_tr + disc
    return np.sqrt(np.clip(lo, 0.0, None) / hi)


def _ratio_at_least(a: float, draws) -> tuple[np.ndarray, np.ndarray]:
    """For each reference draw, the interval ``[g_lo, g_hi]`` of true ratios ``a0`` at which
    its sample axis ratio is at least ``a`` (empty: ``g_lo > g_hi``).

    With ``t = a²``, ``k = ((1 - t) / (1 + t))²`` and ``u = a0²``, ``l_min >= t l_max`` is
    ``k (s11 + s22)² >= (s11 - s22)² + 4 s12²``, a quadratic in ``u``:
    ``(k - 1) b22² u² + (2 (k + 1) s11 b22 - 4 b12²) u + (k - 1) s11² >= 0``, which (leading
    coefficient negative) holds between its two roots.
    """
    s11, b12, b22 = draws
    t = a * a
    k = ((1.0 - t) / (1.0 + t)) ** 2
    qa = (k - 1.0) * b22**2
    qb = 2.0 * (k + 1.0) * s11 * b22 - 4.0 * b12**2
    qc = (k - 1.0) * s11**2
    d = qb**2 - 4.0 * qa * qc
    ok = (d >= 0) & (qb > 0) & (qa < 0)
    r = np.sqrt(np.where(ok, d, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        u_lo = np.where(ok, (-qb + r) / (2.0 * qa), 2.0)
        u_hi = np.where(ok, (-qb - r) / (2.0 * qa), 1.0)
    return np.sqrt(np.clip(u_lo, 0.0, None)), np.sqrt(np.clip(u_hi, 0.0, None))


def _bartlett_draws(nu: float, m: int = WISHART_DRAWS, seed: int = WISHART_SEED):
    """``(c1², c1 z, z² + c2²)`` of :func:`_wishart_axis_ratios` (the entries of ``W_2(ν, I)``)."""
    rng = np.random.default_rng(seed)
    c1, c2, z = rng.chisquare(nu, m), rng.chisquare(nu - 1.0, m), rng.standard_normal(m)
    return c1, np.sqrt(c1) * z, z**2 + c2


def axis_ratio_interval(yaw, pitch, n_eff="auto", level: float = 0.90):
    """Axis ratio ``a = sqrt(λ_min / λ_max)`` of the covariance ellipse with a confidence
    interval: ``(a, low, high, n_eff)``.

    Notes
    -----
    The interval inverts the exact distribution of the sample axis ratio under the Wishart
    model ``(n' - 1) S ~ W_2(n' - 1, Σ)`` (Gaussian samples, ``n'`` the effective sample
    size of second moments, :func:`effective_sample_size`): the lower end is the true ratio
    ``a_L`` with ``P(â >= â_obs | a_L) = (1 - level) / 2``, the upper end ``a_U`` with
    ``P(â <= â_obs | a_U) = (1 - level) / 2`` (1 when even a circle rarely gives a ratio
    that low), on ``WISHART_DRAWS`` fixed draws (:func:`_bartlett_draws`), exactly: for each
    draw the true ratios at which it reaches ``â_obs`` form an interval in closed form
    (:func:`_ratio_at_least`), so the probability is a step function read in one sort. Near a circle the sample eigenvalues spread apart, so
    ``â`` is biased low (Lawley 1956: ``E ln â ≈ ln a - (1 + a²) / (2 n (1 - a²))``) and its
    spread is smaller than the ``1/√n`` of distinct eigenvalues (Anderson 2003, thm.
    13.5.1); a normal interval on ``ln â`` built on that asymptote made the equivalence
    decision at a true ratio of 0.8 claim "circular" 0.3 % instead of 5 % of the time
    (bench/stats_calibration.py). Test inversion holds the level at any ratio.
    """
    y, p = _pair(yaw, pitch)
    ne = float(
        len(y) if n_eff is None else (effective_sample_size(y, p) if n_eff == "auto" else n_eff)
    )
    return _ratio_interval(_eigenvalues(y, p), ne, level)


def _eigenvalues(y, p) -> np.ndarray:
    """The eigenvalues of the sample covariance of ``(y, p)``, ascending, clipped at 0."""
    return np.clip(np.linalg.eigvalsh(np.cov(np.vstack([y, p]))), 0.0, None)


def _ratio_interval(lam, ne: float, level: float):
    """:func:`axis_ratio_interval` from the covariance eigenvalues ``lam`` and ``n'``."""
    if lam[1] <= 0:
        return float("nan"), float("nan"), float("nan"), ne
    a = float(np.sqrt(lam[0] / lam[1]))
    nu = ne - 1.0
    if a <= 0 or nu <= 1.0:
        return a, 0.0, 1.0, ne
    tail = (1.0 - level) / 2.0
    g_lo, g_hi = _ratio_at_least(a, _bartlett_draws(nu))
    # P(â >= a | a0) as a step function of a0 in [0, 1]: +1 where a draw's interval opens,
    # -1 just after it closes; the interval is every a0 where it lies in [tail, 1 - tail]
    keep = (g_lo <= g_hi) & (g_lo <= 1.0)
    close = keep & (g_hi < 1.0)  # intervals that reach past 1 stay open up to a0 = 1
    pos = np.concatenate([g_lo[keep], g_hi[close]])
    step = np.concatenate([np.ones(keep.sum()), -np.ones(close.sum())])
    order = np.lexsort((-step, pos))  # at one position, opening before closing
    pos, value = pos[order], np.cumsum(step[order]) / len(g_lo)
    inside = (value >= tail) & (value <= 1.0 - tail)
    if not inside.any():
        return a, 1.0, 1.0, ne  # even a circle rarely gives a ratio this high
    first, last = int(np.argmax(inside)), len(inside) - 1 - int(np.argmax(inside[::-1]))
    high = 1.0 if last == len(pos) - 1 else float(pos[last + 1])
    return a, float(pos[first]), high, ne


def _sphericity(y, p, n_eff):
    """(W, n', χ², p, axis ratio) of the sphericity test; see :func:`isotropy_test`."""
    n = len(y)
    if n < 4:
        raise InputError(f"isotropy test needs at least 4 samples, got {n}", key="yaw")
    ne = float(n if n_eff is None else (effective_sample_size(y, p) if n_eff == "auto" else n_eff))
    w, stat, axis = _sphericity_of(_eigenvalues(y, p), ne)
    return w, ne, stat, float(sst.chi2.sf(stat, 2)), axis


def _sphericity_of(lam, ne: float):
    """(W, χ², axis ratio) of the sphericity test from the eigenvalues and ``n'``."""
    if lam.sum() == 0:
        w, axis = 1.0, 1.0
    else:
        w = float(4.0 * lam[0] * lam[1] / (lam[0] + lam[1]) ** 2)
        axis = float(np.sqrt(lam[0] / lam[1])) if lam[1] > 0 else 1.0
    factor = max(ne - 2.0, 0.0)
    stat = float(-factor * np.log(w)) if w > 0 else float("inf")
    return w, stat, axis


def isotropy_test(yaw, pitch, n_eff="auto", name: str = "isotropy of (yaw, pitch)") -> TestResult:
    """Likelihood-ratio test that the covariance of (yaw, pitch) is ``σ² I`` (circular scatter).

    Mauchly's sphericity criterion for p = 2 variables with sample covariance ``S``::

        W = det S / (tr S / 2)²  = 4 λ₁ λ₂ / (λ₁ + λ₂)²        (0 < W <= 1, 1 = circular)
        χ² = -(n' - 1 - (2p² + p + 2)/(6p)) ln W = -(n' - 2) ln W,   df = p(p+1)/2 - 1 = 2

    with Bartlett's correction factor (Anderson 2003, 10.7.5); the means are free (estimated).
    ``n'`` is the number of independent samples: ``n`` for independent samples, or with
    ``n_eff="auto"`` the :func:`effective_sample_size` of second moments of the series.

    Parameters
    ----------
    yaw, pitch : array_like
        Components of one dataset (any one unit).
    n_eff : "auto", None or float
        ``"auto"``: autocorrelation-corrected; ``None``: the raw sample count; a number: that.

    Returns
    -------
    TestResult
        ``statistic`` the χ², ``df`` 2, ``effect_size`` the axis ratio ``sqrt(λ_min/λ_max)``
        of the covariance ellipse (1 = circle).
    """
    y, p = _pair(yaw, pitch)
    n = len(y)
    w, ne, stat, pval, axis = _sphericity(y, p, n_eff)
    eff = apa_effect("axis ratio", axis)
    return TestResult(
        name=name,
        test="sphericity likelihood ratio (Mauchly, Bartlett-corrected)",
        statistic=stat,
        statistic_name="chi2",
        df=2,
        p=pval,
        n=n,
        apa=apa_chi2(stat, 2, round(ne), pval, eff),
        effect_size=axis,
        effect_size_name="axis ratio sqrt(lambda_min/lambda_max)",
        unit=f"samples of one dataset (effective n' = {format_number(ne)} of {n})",
        note=f"W = {format_number(w, sig=4)}",
    )


def circularity_table(
    data: pd.DataFrame,
    by,
    yaw: str = "yaw_deg",
    pitch: str = "pitch_deg",
    n_eff="auto",
    alpha: float = 0.05,
    margin: float = 0.8,
) -> pd.DataFrame:
    """Per dataset: correlation, SD ratio, isotropy test and the equivalence decision.

    Parameters
    ----------
    data : DataFrame
        One row per sample with the dataset keys ``by`` and columns ``yaw`` and ``pitch``.
    by : str or list of str
        Columns identifying a dataset (e.g. subject, azimuth, elevation, repetition).
    margin : float
        Smallest axis ratio counted as circular for practical purposes.

    Returns
    -------
    DataFrame
        One row per dataset: the keys, ``n``, ``n_eff`` (second moments), ``correlation``,
        ``sd_ratio``, ``sd_yaw``, ``sd_pitch``, ``sphericity_w``, ``chi2``, ``df``, ``p`` (the
        sphericity test), ``axis_ratio`` with its ``1 - 2 alpha`` interval
        ``axis_ratio_ci_low``/``_high``, and ``circular``: the lower end above ``margin``
        (an equivalence test at level ``alpha``: "shown circular", not "not shown elliptical").
    """
    by = [by] if isinstance(by, str) else list(by)
    for c in by + [yaw, pitch]:
        if c not in data.columns:
            raise InputError(f"column {c!r} not in data", key=c)
    rows = []
    # the datasets' rows as positions into whole columns, in the order (and with the keys)
    # of iterating the groupby; rows of a dataset in table order, as a group has them
    gb = data.groupby(by, sort=True, observed=True)
    gid = gb.ngroup().to_numpy(float)
    sizes = gb.size()
    keys = list(sizes.index) if isinstance(sizes.index, pd.MultiIndex) else sizes.index
    inside = np.flatnonzero(np.isfinite(gid))  # rows with a missing key are in no group
    order = inside[np.argsort(gid[inside], kind="stable")]
    ends = np.cumsum(sizes.to_numpy())
    y_all = np.asarray(data[yaw].to_numpy(float)[order]).ravel()
    p_all = np.asarray(data[pitch].to_numpy(float)[order]).ravel()
    stats = []
    pairs = [
        _pair(
            y_all[(ends[k - 1] if k else 0) : ends[k]], p_all[(ends[k - 1] if k else 0) : ends[k]]
        )
        for k in range(len(keys))
    ]
    # effective_sample_size of every dataset, those of one length through shared FFTs
    ne_auto = None
    if n_eff == "auto":  # (a dataset of fewer than 4 samples raises below)
        big = [k for k, (y, _) in enumerate(pairs) if len(y) >= 4]
        sizes_big = effective_sample_sizes_second_moments([pairs[k] for k in big])
        ne_auto = dict(zip(big, sizes_big))
    for k, key in enumerate(keys):
        key = key if isinstance(key, tuple) else (key,)
        y, p = pairs[k]
        # _sphericity and axis_ratio_interval, sharing n' and the covariance eigenvalues
        if len(y) < 4:
            raise InputError(f"isotropy test needs at least 4 samples, got {len(y)}", key="yaw")
        ne = float(len(y) if n_eff is None else (ne_auto[k] if ne_auto is not None else n_eff))
        lam = _eigenvalues(y, p)
        w, stat, axis = _sphericity_of(lam, ne)
        _, lo, hi, _ = _ratio_interval(lam, ne, 1 - 2 * alpha)
        # pitch_yaw_correlation and sd_ratio on the finite pairs already taken
        sy, sp = float(np.std(y, ddof=1)), float(np.std(p, ddof=1))
        corr = (
            float("nan")
            if len(y) < 3 or y.std() == 0 or p.std() == 0
            else float(np.corrcoef(y, p)[0, 1])
        )
        rows.append(
            {
                **dict(zip(by, key)),
                "n": len(y),
                "n_eff": ne,
                "correlation": corr,
                "sd_ratio": sp / sy if sy > 0 else float("nan"),
                "sd_yaw": sy,
                "sd_pitch": sp,
                "sphericity_w": w,
                "chi2": stat,
                "df": 2,
                "p": 0.0,
                "axis_ratio": axis,
                "axis_ratio_ci_low": lo,
                "axis_ratio_ci_high": hi,
                "circular": bool(np.isfinite(lo) and lo > margin),
            }
        )
        stats.append(stat)
    # the chi-square tail of every dataset in one call (the same ufunc, element by element)
    for r, pv in zip(rows, np.atleast_1d(sst.chi2.sf(np.asarray(stats, float), 2))):
        r["p"] = float(pv)
    return pd.DataFrame(rows)


def circular_fraction(table: pd.DataFrame, alpha: float = 0.05) -> float:
    """Fraction of datasets shown circular by the equivalence criterion (``circular``)."""
    c = table["circular"].to_numpy(bool)
    return float(np.mean(c)) if len(c) else float("nan")


def subject_axis_ratio_test(
    table: pd.DataFrame, subject: str = "subject", margin: float = 0.8, alpha: float = 0.05
) -> TestResult:
    """Across subjects: is the typical axis ratio above ``margin``? (equivalence, clustered)

    Each subject's datasets are summarised by their mean ``ln a`` (so N is the number of
    subjects, not of datasets); the one-sided t test of ``H0: mean ln a <= ln margin`` with
    n - 1 df (``scipy.stats.ttest_1samp``) and the ``1 - 2 alpha`` interval of the geometric
    mean axis ratio ``exp(mean ln a)``.
    """
    d = table[[subject, "axis_ratio"]].dropna()
    d = d[d["axis_ratio"] > 0]
    m = np.log(d["axis_ratio"]).groupby(d[subject], observed=True).mean().to_numpy(float)
    n = len(m)
    if n < 2:
        raise InputError(
            f"the across-subject axis-ratio test needs >= 2 subjects, got {n}", key=subject
        )
    res = sst.ttest_1samp(m, np.log(margin), alternative="greater")
    se = float(m.std(ddof=1) / np.sqrt(n))
    q = float(sst.t.ppf(1 - alpha, n - 1))
    gm, lo, hi = (float(np.exp(v)) for v in (m.mean(), m.mean() - q * se, m.mean() + q * se))
    eff = apa_effect("geometric mean axis ratio", gm, lo, hi, 1 - 2 * alpha, bounded=False)
    return TestResult(
        name=f"axis ratio above {margin:g} across subjects (equivalence)",
        test="one-sided one-sample t test of subjects' mean log axis ratio",
        statistic=float(res.statistic),
        statistic_name="t",
        df=n - 1,
        p=float(res.pvalue),
        n=n,
        effect_size=gm,
        effect_size_name="geometric mean axis ratio",
        ci_low=lo,
        ci_high=hi,
        ci_level=1 - 2 * alpha,
        apa=apa_t(res.statistic, n - 1, res.pvalue, eff),
        unit=f"subjects ({n} subjects; each the mean log axis ratio of its "
        f"{len(d)} / {n} datasets)",
        note=f"H0: geometric mean axis ratio <= {margin:g}; p one-sided",
    )


def clustered_association(
    table: pd.DataFrame,
    x: str = "correlation",
    y: str = "sd_ratio",
    subject: str = "subject",
    name: str = "association of correlation and SD ratio",
) -> TestResult:
    """Association of two per-dataset summaries with the subject as the unit.

    Per subject the Spearman correlation of ``x`` and ``y`` over its datasets
    (``scipy.stats.spearmanr``), Fisher-transformed ``z = artanh ρ``; a two-sided one-sample
    t test of the subjects' z against 0 with n - 1 df (a two-stage test: datasets of one
    subject are not independent, subjects are). Effect size the back-transformed mean
    ``tanh(mean z)``.
    """
    z_list = []
    for _, g in table[[subject, x, y]].dropna().groupby(subject, observed=True):
        if len(g) >= 3 and g[x].nunique() > 1 and g[y].nunique() > 1:
            r = float(sst.spearmanr(g[x], g[y]).statistic)
            z_list.append(np.arctanh(np.clip(r, -0.999999, 0.999999)))
    zs = np.asarray(z_list)
    n = len(zs)
    if n < 2:
        raise InputError(
            f"the clustered association test needs >= 2 subjects with >= 3 datasets, got {n}",
            key=subject,
        )
    res = sst.ttest_1samp(zs, 0.0)
    rho = float(np.tanh(zs.mean()))
    return TestResult(
        name=name,
        test="two-stage: subjects' Spearman correlations, one-sample t",
        statistic=float(res.statistic),
        statistic_name="t",
        df=n - 1,
        p=float(res.pvalue),
        n=n,
        effect_size=rho,
        effect_size_name="mean within-subject Spearman rho",
        apa=apa_t(res.statistic, n - 1, res.pvalue, apa_effect("ρ", rho)),
        unit=f"subjects ({n} subjects; the correlation over each subject's datasets)",
    )


def marginal_independence_chi2(
    correlation, ratio, bins: int = 3, name: str = "independence of correlation and SD ratio"
) -> TestResult:
    """Chi-square test of independence of the correlation and SD-ratio distributions (Paper IV).

    Each margin is cut at its ``k``-quantiles (``bins`` equal-count classes), giving a
    ``k x k`` contingency table of observed counts ``O``; with expected counts
    ``E_ij = O_i. O_.j / N``, Pearson's ``χ² = Σ (O - E)² / E`` with ``(k-1)²`` df
    (``scipy.stats.chi2_contingency``, no continuity correction). Effect size Cramér's
    ``V = sqrt(χ² / (N (k - 1)))``.

    Notes
    -----
    This is the thesis's third test as described in section 6.4.2. It tests whether the two
    summaries are associated, not whether the scatter is circular; :func:`isotropy_test` is
    the per-dataset test of circularity.
    """
    r = np.asarray(correlation, dtype=float)
    s = np.asarray(ratio, dtype=float)
    ok = np.isfinite(r) & np.isfinite(s)
    r, s = r[ok], s[ok]
    n = len(r)
    if n < 2 * bins * bins or bins < 2:
        raise InputError(
            f"chi-square of independence needs at least {2 * bins * bins} datasets "
            f"for {bins} x {bins} classes, got {n}",
            key="bins",
        )

    def classes(v):
        edges = np.quantile(v, np.linspace(0, 1, bins + 1)[1:-1])
        return np.searchsorted(edges, v, side="right")

    table = np.zeros((bins, bins))
    np.add.at(table, (classes(r), classes(s)), 1)
    table = table[table.sum(1) > 0][:, table.sum(0) > 0]
    res = sst.chi2_contingency(table, correction=False)
    k = min(table.shape)
    v = float(np.sqrt(res.statistic / (n * (k - 1)))) if k > 1 else float("nan")
    return TestResult(
        name=name,
        test="Pearson chi-square test of independence",
        statistic=float(res.statistic),
        statistic_name="chi2",
        df=int(res.dof),
        p=float(res.pvalue),
        n=n,
        effect_size=v,
        effect_size_name="Cramér's V",
        apa=apa_chi2(float(res.statistic), int(res.dof), n, float(res.pvalue), apa_effect("V", v)),
        note=f"{table.shape[0]} x {table.shape[1]} equal-count classes; observed "
        f"{table.astype(int).tolist()}",
    )
