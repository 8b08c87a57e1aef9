"""Weibull models of translational head-aiming precision (Paper I, thesis ch. 6.1.2, Fig. 6.2).

Two fits of the distances from the centre point:

(a) :func:`weibull_curve_fit`, as the thesis did: the curve
    :math:`P(x) = A \\alpha \\beta^{-\\alpha} x^{\\alpha-1} e^{-(x/\\beta)^\\alpha}` fitted by
    least squares (``scipy.optimize.curve_fit``) to the histogram of the quantised data,
    reporting α, β, A and the correlation of fitted and observed frequencies;
(b) :func:`weibull_mle`, by maximum likelihood with the location fixed at 0 (the same estimate
    as ``scipy.stats.weibull_min.fit(x, floc=0)``), with bootstrap confidence intervals, an
    Anderson-Darling test whose p-value comes from a parametric bootstrap (a KS test with
    estimated parameters is too optimistic; Stephens 1974), and an AIC comparison with the
    Rayleigh distribution (Weibull α = 2, the radial distance of an isotropic bivariate
    Gaussian).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..lazy import module

if TYPE_CHECKING:
    from scipy import optimize
else:
    optimize = module("scipy.optimize", __name__, "optimize")  # imported on first use

from ..errors import InputError
from .apa import seed_text

__all__ = [
    "weibull_pdf_curve",
    "weibull_curve_fit",
    "WeibullCurveFit",
    "weibull_mle_params",
    "anderson_darling_weibull",
    "weibull_mle",
    "WeibullMLE",
    "rayleigh_mle",
]


def weibull_pdf_curve(x, A, alpha, beta):
    """The thesis's curve :math:`P(x) = A \\alpha \\beta^{-\\alpha} x^{\\alpha-1}
    e^{-(x/\\beta)^\\alpha}` (ch. 6.1.2): ``A`` times the Weibull density."""
    x = np.asarray(x, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return A * alpha * beta ** (-alpha) * x ** (alpha - 1) * np.exp(-((x / beta) ** alpha))


@dataclass
class WeibullCurveFit:
    alpha: float
    beta: float
    A: float
    r: float  #: Pearson correlation of fitted and observed frequencies
    alpha_se: float
    beta_se: float
    A_se: float
    quantum: float  #: quantisation step of the data (its unit)
    centres: np.ndarray | None = field(repr=False, default=None)
    frequency: np.ndarray | None = field(repr=False, default=None)  #: counts per unit of x
    fitted: np.ndarray | None = field(repr=False, default=None)
    n: int = 0


def _quantise(x, quantum):
    return np.round(np.asarray(x, float) / quantum) * quantum


def weibull_curve_fit(x, quantum: float | None = None, max_bins: int = 60) -> WeibullCurveFit:
    """Fit the thesis's Weibull curve to the histogram of quantised data (Paper I, Fig. 6.2).

    Parameters
    ----------
    x : array
        Non-negative distances (e.g. mm from the centre point).
    quantum : float, optional
        Quantisation step (the tracker's resolution). Default: the range split into about
        ``max_bins`` steps, rounded to 1, 2 or 5 times a power of ten.

    Notes
    -----
    Values are quantised to :math:`q \\cdot \\mathrm{round}(x/q)`; each quantised value
    :math:`j q` is a histogram bin whose observed frequency is its count divided by the width
    of the interval that rounds to it (:math:`q`, or :math:`q/2` for :math:`j = 0`), so the
    frequencies are counts per unit of x and :math:`A \\approx N`. The curve is evaluated at
    the midpoint of each interval (:math:`q/4` for the zero bin) and fitted by unweighted least
    squares (``scipy.optimize.curve_fit``, Levenberg-Marquardt) from moment-based starting
    values. ``r`` is the Pearson correlation of fitted and observed frequencies, the
    goodness of fit shown in the thesis's Figure 6.2.
    """
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 10 or (x < 0).any():
        raise InputError(
            f"Weibull curve fit needs >= 10 non-negative values; got {len(x)}"
            f"{' with negatives' if (x < 0).any() else ''}",
            key="x",
        )
    if quantum is None:
        raw = (x.max() - x.min()) / max_bins if x.max() > x.min() else 1.0
        e = 10 ** np.floor(np.log10(raw))
        quantum = float(min((m * e for m in (1, 2, 5, 10) if m * e >= raw), default=10 * e))
    q = _quantise(x, quantum)
    j = np.round(q / quantum).astype(int)
    counts = np.bincount(j)
    idx = np.arange(len(counts))
    width = np.where(idx == 0, quantum / 2, quantum)
    centres = np.where(idx == 0, quantum / 4, idx * quantum)
    freq = counts / width
    # starting values from the moments of log x (Weibull: sd(ln X) = pi / (alpha sqrt 6))
    pos = x[x > 0]
    a0 = (
        float(np.clip(np.pi / (np.sqrt(6) * np.std(np.log(pos))), 0.3, 10)) if len(pos) > 2 else 2.0
    )
    b0 = float(np.mean(pos**a0) ** (1 / a0)) if len(pos) else 1.0
    p0 = [len(x), a0, b0]
    popt, pcov = optimize.curve_fit(
        weibull_pdf_curve,
        centres,
        freq,
        p0=p0,
        maxfev=20000,
        bounds=([0, 0.05, 1e-12], [np.inf, 50, np.inf]),
    )
    fitted = weibull_pdf_curve(centres, *popt)
    r = float(np.corrcoef(fitted, freq)[0, 1])
    se = np.sqrt(np.diag(pcov)) if np.all(np.isfinite(pcov)) else np.full(3, np.nan)
    return WeibullCurveFit(
        alpha=float(popt[1]),
        beta=float(popt[2]),
        A=float(popt[0]),
        r=r,
        alpha_se=float(se[1]),
        beta_se=float(se[2]),
        A_se=float(se[0]),
        quantum=float(quantum),
        centres=centres,
        frequency=freq,
        fitted=fitted,
        n=len(x),
    )


# ----------------------------------------------------------------------------- MLE
def weibull_mle_params(x, tol: float = 1e-10, max_iter: int = 100) -> tuple[float, float]:
    """Maximum-likelihood (α, β) of a two-parameter Weibull (location 0).

    Notes
    -----
    α solves the profile-likelihood equation
    :math:`\\frac{\\sum x_i^\\alpha \\ln x_i}{\\sum x_i^\\alpha} - \\frac1\\alpha -
    \\overline{\\ln x} = 0` (increasing in α; Newton's method from the moment estimate
    :math:`\\pi / (\\sqrt6\\, \\mathrm{sd}(\\ln x))`, bisection-safeguarded), and
    :math:`\\hat\\beta = (\\overline{x^{\\hat\\alpha}})^{1/\\hat\\alpha}` (Cohen 1965,
    Technometrics 7, 579-588). Equal to ``scipy.stats.weibull_min.fit(x, floc=0)``.
    """
    x = np.asarray(x, dtype=float)
    s = np.mean(x)
    y = x / s  # scale-free: avoids overflow of x**alpha
    ly = np.log(y)
    mly = ly.mean()
    sd = ly.std()
    if not np.isfinite(sd) or sd <= 0:
        return float("nan"), float("nan")

    def g(a):
        w = np.exp(a * (ly - ly.max()))
        sw = w.sum()
        m1 = (w * ly).sum() / sw
        m2 = (w * ly * ly).sum() / sw
        return m1 - 1 / a - mly, (m2 - m1 * m1) + 1 / a**2

    a = float(np.pi / (np.sqrt(6) * sd))
    lo, hi = 1e-3, 1e3
    for _ in range(max_iter):
        f, d = g(a)
        if f > 0:
            hi = min(hi, a)
        else:
            lo = max(lo, a)
        step = f / d
        a_new = a - step
        if not (lo < a_new < hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - a) < tol * a:
            a = a_new
            break
        a = a_new
    beta = s * float(np.mean(y**a) ** (1 / a))
    return float(a), beta


def anderson_darling_weibull(x, alpha, beta) -> float:
    """Anderson-Darling statistic of ``x`` against Weibull(α, β, loc 0).

    :math:`A^2 = -n - \\frac1n \\sum_{i=1}^n (2i-1)[\\ln F(x_{(i)}) + \\ln(1 - F(x_{(n+1-i)}))]`
    with :math:`F(x) = 1 - e^{-(x/\\beta)^\\alpha}` (Anderson & Darling 1954; Stephens 1974).
    """
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    z = (x / beta) ** alpha
    logF = np.log(-np.expm1(-z))  # ln(1 - e^{-z})
    logS = -z  # ln(1 - F)
    i = np.arange(1, n + 1)
    return float(-n - np.sum((2 * i - 1) * (logF + logS[::-1])) / n)


def rayleigh_mle(x) -> tuple[float, float]:
    """Rayleigh MLE :math:`\\hat\\sigma^2 = \\sum x_i^2 / (2n)` and its log-likelihood
    :math:`\\sum [\\ln x_i - 2\\ln\\hat\\sigma - x_i^2/(2\\hat\\sigma^2)]` (location 0)."""
    x = np.asarray(x, dtype=float)
    s2 = float(np.sum(x**2) / (2 * len(x)))
    ll = float(np.sum(np.log(x)) - len(x) * np.log(s2) - np.sum(x**2) / (2 * s2))
    return float(np.sqrt(s2)), ll


def _weibull_loglik(x, a, b):
    z = x / b
    return float(np.sum(np.log(a / b) + (a - 1) * np.log(z) - z**a))


@dataclass
class WeibullMLE:
    alpha: float
    beta: float
    alpha_ci: tuple
    beta_ci: tuple
    ci_level: float
    ad_statistic: float
    ad_p: float  #: parametric-bootstrap p-value of the AD statistic
    loglik: float
    aic: float
    rayleigh_sigma: float
    rayleigh_loglik: float
    rayleigh_aic: float
    delta_aic: float  #: AIC(Rayleigh) - AIC(Weibull); > 0 favours the Weibull
    n: int
    n_dropped_nonpositive: int
    n_boot: int
    ci_method: str
    seed: object = None
    n_eff: int = 0  #: values the AD test and the AIC used (thinned), see ``segments``
    thin_lag_median: float = 1.0  #: median thinning lag (samples) over segments


def weibull_mle(
    x,
    *,
    groups=None,
    segments=None,
    n_boot: int = 500,
    n_ad_boot: int = 500,
    seed=0,
    ci_level: float = 0.95,
) -> WeibullMLE:
    """Weibull MLE (location 0) with bootstrap CIs, a parametric-bootstrap Anderson-Darling
    p-value and an AIC comparison with the Rayleigh distribution.

    Parameters
    ----------
    x : array
        Positive distances; non-positive values (exact zeros of quantised data) are dropped and
        counted in ``n_dropped_nonpositive``.
    groups : array, optional
        Cluster label per value (subject): the CIs then resample whole clusters, which respects
        the autocorrelation of samples within a subject's recording. Without it values are
        resampled individually.
    segments : array, optional
        Series label per value (trial), values in time order within a segment. The
        goodness-of-fit test and the AIC comparison then use an effective sample: each
        segment thinned to every ``ceil(τ)``-th value, ``τ`` its integrated autocorrelation
        time (:func:`pipeline.stats.autocorrelation.thin`), refitted; ``n_eff`` says how many
        values that left. Autocorrelated values counted as independent make the AD test
        reject a true model and the AIC difference grow with the sampling rate. The point
        estimates use every value.

    Notes
    -----
    AD p-value: :math:`p = (1 + \\#\\{A^{2*}_b \\ge A^2\\}) / (B + 1)` over B samples of size
    n drawn from the fitted Weibull, each refitted before its statistic is computed (the
    procedure of ``scipy.stats.goodness_of_fit``). AIC :math:`= 2k - 2\\ln L` with k = 2
    (Weibull) and k = 1 (Rayleigh); with ``segments`` both on the effective (thinned) sample.
    """
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    g = None if groups is None else np.asarray(groups)[ok]
    sg = None if segments is None else np.asarray(segments)[ok]
    x = x[ok]
    pos = x > 0
    dropped = int((~pos).sum())
    x = x[pos]
    if g is not None:
        g = g[pos]
    if sg is not None:
        sg = sg[pos]
    n = len(x)
    if n < 10:
        raise InputError(f"Weibull MLE needs >= 10 positive values; got {n}", key="x")
    a, b = weibull_mle_params(x)
    ll = _weibull_loglik(x, a, b)
    sig, llr = rayleigh_mle(x)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    s_ci, s_ad = ss.spawn(2)
    rng = np.random.default_rng(s_ci)
    draws = []
    if g is not None:
        labels, inv = np.unique(g, return_inverse=True)
        members = [np.flatnonzero(inv == i) for i in range(len(labels))]
        for _ in range(n_boot):
            pick = rng.integers(0, len(labels), len(labels))
            draws.append(weibull_mle_params(x[np.concatenate([members[i] for i in pick])]))
        method = f"percentile bootstrap over {len(labels)} clusters"
    else:
        for _ in range(n_boot):
            draws.append(weibull_mle_params(x[rng.integers(0, n, n)]))
        method = "percentile bootstrap over values"
    boot = np.array(draws).reshape(-1, 2)
    q = [(1 - ci_level) / 2, 1 - (1 - ci_level) / 2]
    aci = tuple(np.quantile(boot[:, 0], q)) if n_boot else (np.nan, np.nan)
    bci = tuple(np.quantile(boot[:, 1], q)) if n_boot else (np.nan, np.nan)
    if sg is not None:
        from .autocorrelation import thin

        xe, lags = thin(x, sg)
        lag_med = float(np.median(lags))
    else:
        xe, lag_med = x, 1.0
    ne = len(xe)
    if ne < 10:
        raise InputError(
            f"Weibull goodness of fit needs >= 10 effective values; thinning at "
            f"the autocorrelation time left {ne}",
            key="x",
        )
    ae, be = (a, b) if sg is None else weibull_mle_params(xe)
    ad = anderson_darling_weibull(xe, ae, be)
    rng = np.random.default_rng(s_ad)
    exceed = 0
    for _ in range(n_ad_boot):
        xs = be * rng.weibull(ae, ne)
        ab, bb = weibull_mle_params(xs)
        exceed += anderson_darling_weibull(xs, ab, bb) >= ad
    p = (1 + exceed) / (n_ad_boot + 1) if n_ad_boot else float("nan")
    lle = ll if sg is None else _weibull_loglik(xe, ae, be)
    llre = llr if sg is None else rayleigh_mle(xe)[1]
    aic_w, aic_r = 4 - 2 * lle, 2 - 2 * llre
    return WeibullMLE(
        alpha=a,
        beta=b,
        alpha_ci=tuple(map(float, aci)),
        beta_ci=tuple(map(float, bci)),
        ci_level=ci_level,
        ad_statistic=ad,
        ad_p=float(p),
        loglik=ll,
        aic=aic_w,
        rayleigh_sigma=sig,
        rayleigh_loglik=llr,
        rayleigh_aic=aic_r,
        delta_aic=aic_r - aic_w,
        n=n,
        n_dropped_nonpositive=dropped,
        n_boot=n_boot,
        ci_method=method,
        seed=seed_text(seed),
        n_eff=int(ne),
        thin_lag_median=lag_med,
    )
