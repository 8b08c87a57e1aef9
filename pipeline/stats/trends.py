"""Settling trend of precision over a trial (Paper I, thesis ch. 6.1.2 and Figure 6.1).

The 30 s recording is split into 10 bins of 3 s and the Distance from Center Point computed
per bin. The thesis compared the bins with a non-parametric ANOVA (Kruskal-Wallis, bins as
independent groups) and fitted a quadratic trend. Bins of one trial are repeated measures of a
subject, so the inference here is within subjects: Friedman across bins, and the linear and
quadratic trend with random slopes per subject (or each subject's own coefficients); the
Kruskal-Wallis test is kept as a labelled replication of the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pandas as pd

from ..lazy import module

if TYPE_CHECKING:
    from scipy import stats as sst
else:
    sst = module("scipy.stats", __name__, "sst")  # imported on first use

from ..errors import InputError
from .groups import _check, _ss, friedman, kruskal, wide_within

__all__ = ["SettlingTrend", "settling_trend", "quadratic_mixed_model"]


@dataclass
class SettlingTrend:
    """Everything :func:`settling_trend` finds; ``tests`` are ready for an AnalysisResult."""

    per_bin: pd.DataFrame  #: bin, mean, sd, median, n, ci_low, ci_high
    tests: list = field(default_factory=list)
    best_bin: int = 0  #: bin (1-based) of the lowest mean dv
    best_bin_ci: tuple = (np.nan, np.nan)  #: percentile interval of the best bin over subjects
    best_bin_share: float = np.nan  #: share of bootstrap resamples choosing ``best_bin``
    best_value: float = np.nan  #: mean dv in the best bin
    first_value: float = np.nan  #: mean dv in bin 1
    improvement: float = np.nan  #: cross-fitted improvement over bin 1 (see Notes)
    improvement_ci: tuple = (np.nan, np.nan)  #: t interval of the cross-fitted improvement
    improvement_naive: float = np.nan  #: first_value - best_value (same data chose the bin)
    lmm: dict = field(default_factory=dict)  #: trend: coefficients, SEs, p, fitted curve, vertex
    n_subjects: int = 0


def quadratic_mixed_model(data: pd.DataFrame, dv: str, bin: str, subject: str) -> dict:
    """Linear mixed model ``dv ~ b + b²`` with a random intercept per subject (REML).

    ``b`` is the bin number centred on the mean bin, so the linear and quadratic terms are
    nearly orthogonal. Fitted with ``statsmodels.formula.api.mixedlm``.

    Notes
    -----
    :math:`y_{ij} = \\beta_0 + \\beta_1 b_j + \\beta_2 b_j^2 + u_i + \\varepsilon_{ij}`,
    :math:`u_i \\sim N(0, \\sigma_u^2)`. The vertex :math:`b^* = -\\beta_1 / (2 \\beta_2)` is
    the bin of the quadratic's minimum when :math:`\\beta_2 > 0`.
    """
    import statsmodels.formula.api as smf

    d = data[[dv, bin, subject]].dropna().copy()
    centre = float(np.mean(np.unique(d[bin].to_numpy(float))))
    d["_b"] = d[bin].astype(float) - centre
    d["_b2"] = d["_b"] ** 2
    d["_g"] = d[subject].astype(str)
    model = smf.mixedlm(f"Q('{dv}') ~ _b + _b2", d, groups=d["_g"])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = model.fit(reml=True)
    fe = fit.fe_params
    b0, b1, b2 = float(fe.iloc[0]), float(fe["_b"]), float(fe["_b2"])
    vertex = centre - b1 / (2 * b2) if b2 > 0 else float("nan")
    bins = np.sort(np.unique(d[bin].to_numpy(float)))
    curve = b0 + b1 * (bins - centre) + b2 * (bins - centre) ** 2
    return {
        "centre": centre,
        "intercept": b0,
        "linear": b1,
        "quadratic": b2,
        "linear_se": float(fit.bse["_b"]),
        "quadratic_se": float(fit.bse["_b2"]),
        "linear_z": float(fit.tvalues["_b"]),
        "quadratic_z": float(fit.tvalues["_b2"]),
        "linear_p": float(fit.pvalues["_b"]),
        "quadratic_p": float(fit.pvalues["_b2"]),
        "group_var": float(fit.cov_re.iloc[0, 0]),
        "resid_var": float(fit.scale),
        "vertex_bin": float(vertex),
        "bins": bins.tolist(),
        "fitted": curve.tolist(),
        "n_obs": int(fit.nobs),
        "n_groups": int(d["_g"].nunique()),
        "converged": bool(fit.converged),
    }


def _cross_fitted_improvement(x: np.ndarray, bins: np.ndarray, ci_level: float) -> dict:
    """Improvement over bin 1 at the best bin, the bin chosen without the subject it is
    evaluated on (leave one subject out), with a t interval over subjects."""
    n = x.shape[0]
    total = x.sum(axis=0)
    imp, chosen = np.empty(n), np.empty(n, dtype=int)
    for i in range(n):
        j = int(np.argmin((total - x[i]) / (n - 1)))
        chosen[i] = bins[j]
        imp[i] = x[i, 0] - x[i, j]
    m, se = float(imp.mean()), float(imp.std(ddof=1) / np.sqrt(n))
    q = float(sst.t.ppf(0.5 + ci_level / 2, n - 1))
    res = sst.ttest_1samp(imp, 0.0)
    return {
        "improvement": m,
        "ci": (m - q * se, m + q * se),
        "se": se,
        "t": float(res.statistic),
        "p": float(res.pvalue),
        "per_subject": imp,
        "chosen_bins": chosen,
    }


def settling_trend(
    data: pd.DataFrame,
    dv: str,
    bin: str,
    subject: str,
    *,
    unit: str = "",
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
    random_slopes: bool = True,
) -> SettlingTrend:
    r"""Bins compared within subjects (Friedman), the settling curve as subjects' trends, the
    best bin with a bootstrap interval, the improvement over bin 1 without selection bias, and
    the thesis's Kruskal-Wallis over bins as a labelled replication.

    Parameters
    ----------
    data : DataFrame
        Tidy, one row per subject x bin (x trial: trials are averaged per subject and bin).
    dv : str
        The precision measure, e.g. Distance from Center Point in mm (lower is better).
    bin : str
        Bin number, 1-based (bin 5 of 3 s bins is 12-15 s).

    Notes
    -----
    Trend: linear and quadratic terms of the centred bin number as a mixed model with random
    intercept and slopes (:func:`pipeline.stats.repeated.random_slopes_trend`) when it
    converges (and ``random_slopes`` is true), otherwise the two-stage test of each subject's own coefficients
    (:func:`pipeline.stats.repeated.two_stage_trend`), which is then the primary inference and
    the mixed model is not reported. A random-intercept model with Wald z tests would count
    the subjects' differing curves as evidence for a fixed trend.

    Best bin :math:`\hat b = \arg\min_b \bar y_b` of the subject-mean profile, with the
    percentile interval of :math:`\hat b` over ``n_boot`` resamples of subjects (seeded).
    Improvement :math:`\bar y_1 - \bar y_{\hat b}` is biased upwards when the same data
    choose :math:`\hat b` (with a flat profile it is still positive), so it is cross-fitted:
    subject i's improvement is read at the bin that minimises the other subjects' mean, and
    the n values get a t interval (thesis ch. 6.1.2: "6 mm improved precision compared to an
    immediate reading in the time period 0-3 s").
    """
    from .repeated import random_slopes_trend, two_stage_trend

    _check(data, dv, bin, subject)
    w = wide_within(data, dv, bin, subject)
    w = w.reindex(columns=sorted(w.columns))
    x = w.to_numpy(float)
    n, k = x.shape
    if n < 2 or k < 3:
        raise InputError(
            f"settling trend needs >= 2 complete subjects and >= 3 bins; got {n} x {k}", key=bin
        )
    bins = np.array(w.columns, dtype=int)
    ss = _ss(seed)
    s_fr, s_kw, s_best, s_ci = ss.spawn(4)
    long = cast(pd.Series, w.stack()).rename(dv).reset_index()  # one column level: a Series
    fr = friedman(
        long,
        dv,
        bin,
        subject,
        n_boot=n_boot,
        seed=s_fr,
        ci_level=ci_level,
        name=f"{dv} across {k} bins (within subjects)",
    )
    kw = kruskal(
        long,
        dv,
        bin,
        n_boot=n_boot,
        seed=s_kw,
        ci_level=ci_level,
        name=f"{dv} across {k} bins (bins as independent groups, as in the thesis)",
    )
    kw.role = "replication"
    two = two_stage_trend(long, dv, bin, subject, degree=2, unit=unit, name="{dv}: {term} bin term")
    rs: dict[str, Any] = (
        random_slopes_trend(
            long, dv, bin, subject, degree=2, unit=unit, name="{dv}: {term} bin term"
        )
        if random_slopes
        else {"converged": False}
    )
    tests = [fr]
    src: dict[str, Any]
    if rs["converged"]:
        tests += rs["tests"]
        for t in two["tests"]:
            t.role = "secondary"
        tests += two["tests"]
        src = {
            "model": "linear mixed model, random intercept and slopes",
            "coef": rs["coef"],
            "se": rs["se"],
            "t": rs["t"],
            "p": rs["p"],
            "intercept": rs["intercept"],
        }
    else:
        tests += two["tests"]
        c = two["coefficients"].mean()
        src = {
            "model": "two-stage (per-subject OLS coefficients, t with sign-flip p)",
            "coef": two["mean"],
            "se": two["se"],
            "t": two["t"],
            "p": two["p"],
            "intercept": float(c["intercept"]),
        }
    tests.append(kw)
    centre = two["centre"]
    b0, b1, b2 = src["intercept"], src["coef"]["linear"], src["coef"]["quadratic"]
    curve = b0 + b1 * (bins - centre) + b2 * (bins - centre) ** 2
    lmm = {
        "model": src["model"],
        "converged": bool(rs["converged"]),
        "centre": centre,
        "intercept": b0,
        "linear": b1,
        "quadratic": b2,
        "vertex_bin": float(centre - b1 / (2 * b2)) if b2 > 0 else float("nan"),
        "bins": bins.tolist(),
        "fitted": curve.tolist(),
        "n_groups": n,
        "n_obs": int(n * k),
    }
    for term in ("linear", "quadratic"):
        lmm[f"{term}_se"], lmm[f"{term}_t"], lmm[f"{term}_p"] = (
            src["se"][term],
            src["t"][term],
            src["p"][term],
        )
    mean = x.mean(axis=0)
    ib = int(np.argmin(mean))
    rng = np.random.default_rng(s_best)
    idx = rng.integers(0, n, size=(n_boot, n))
    boot_best = bins[np.argmin(x[idx].mean(axis=1), axis=1)] if n_boot else np.array([bins[ib]])
    a = (1 - ci_level) / 2
    lo, hi = np.quantile(boot_best, [a, 1 - a], method="inverted_cdf")
    cf = _cross_fitted_improvement(x, bins, ci_level)
    # per-bin summary with percentile bootstrap CI of the mean over subjects
    rng2 = np.random.default_rng(s_ci)
    bm = x[rng2.integers(0, n, size=(n_boot, n))].mean(axis=1) if n_boot else x[None].mean(1)
    ci = np.quantile(bm, [a, 1 - a], axis=0)
    per_bin = pd.DataFrame(
        {
            bin: bins,
            "mean": mean,
            "sd": x.std(axis=0, ddof=1),
            "median": np.median(x, axis=0),
            "n": n,
            "ci_low": ci[0],
            "ci_high": ci[1],
            "trend_fitted": curve,
        }
    )
    return SettlingTrend(
        per_bin=per_bin,
        tests=tests,
        best_bin=int(bins[ib]),
        best_bin_ci=(int(lo), int(hi)),
        best_bin_share=float(np.mean(boot_best == bins[ib])),
        best_value=float(mean[ib]),
        first_value=float(mean[0]),
        improvement=cf["improvement"],
        improvement_ci=cf["ci"],
        improvement_naive=float(mean[0] - mean[ib]),
        lmm=lmm,
        n_subjects=n,
    )
