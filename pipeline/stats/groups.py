"""Group comparisons of the thesis's viewing conditions, non-parametric (Papers I-II).

Tidy DataFrame in (``data, dv, within | between, subject``, as in pingouin), a
:class:`pipeline.results.TestResult` (or a tidy DataFrame for pairwise tests) out, each with
the statistic, df, p, an effect size with a seeded percentile-bootstrap confidence interval, N
and an APA string.

Repeated observations of one subject in one cell (several trials) are averaged before a
within-subject test, so each subject contributes one value per level.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd

from ..lazy import module

if TYPE_CHECKING:
    from scipy import stats as sst
else:
    sst = module("scipy.stats", __name__, "sst")  # imported on first use

from ..errors import InputError
from .apa import apa_chi2, apa_effect, apa_h, apa_signed_rank, apa_u, format_p, seed_text
from .result import TestResult

__all__ = [
    "friedman",
    "kruskal",
    "kendall_w",
    "epsilon_squared",
    "pairwise_nonparametric",
    "holm",
    "bootstrap_ci",
    "bootstrap_ci_groups",
    "pairwise_to_tests",
    "wide_within",
    "compare_within",
]


# ----------------------------------------------------------------------------- helpers
def _ss(seed) -> np.random.SeedSequence:
    """A SeedSequence from an int, a sequence of ints or a SeedSequence."""
    return seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)


def _check(data: pd.DataFrame, *cols):
    if not isinstance(data, pd.DataFrame):
        raise InputError(
            "data must be a pandas DataFrame (tidy, one row per observation)", key="data"
        )
    for c in cols:
        if c is not None and c not in data.columns:
            raise InputError(
                f"column {c!r} not in data; columns are {', '.join(map(str, data.columns))}", key=c
            )


def _levels(s: pd.Series) -> list:
    if isinstance(s.dtype, pd.CategoricalDtype):
        present = set(s.dropna().unique())
        return [c for c in s.cat.categories if c in present]
    return list(pd.unique(s.dropna()))


def wide_within(data: pd.DataFrame, dv: str, within: str, subject: str) -> pd.DataFrame:
    """Subjects x levels table of the mean ``dv`` per cell, complete subjects only.

    Subjects missing any level are dropped (listwise), as in pingouin.
    """
    _check(data, dv, within, subject)
    levels = _levels(data[within])
    w = data.groupby([subject, within], observed=True)[dv].mean().unstack(within)
    w = w.reindex(columns=levels).dropna()
    return w


def holm(p) -> np.ndarray:
    """Holm (1979) step-down adjusted p-values.

    Notes
    -----
    With the m p-values sorted ascending, :math:`\\tilde p_{(i)} = \\max_{j \\le i}
    \\min(1, (m - j + 1) p_{(j)})`; NaN p-values are left out and stay NaN.

    References
    ----------
    Holm, S. (1979). A simple sequentially rejective multiple test procedure. Scand. J. Stat.
    6, 65-70.
    """
    p = np.asarray(p, dtype=float)
    out = np.full_like(p, np.nan)
    ok = np.isfinite(p)
    q = p[ok]
    m = len(q)
    if m == 0:
        return out
    order = np.argsort(q, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * q[order]))
    res = np.empty(m)
    res[order] = adj
    out[ok] = res
    return out


def _interval(draws, lo, hi, value=None):
    """(low, high) of a bootstrap, or (v, v) when every resample gave the same value."""
    ok = np.asarray(draws, float)
    ok = ok[np.isfinite(ok)]
    if len(ok) and np.ptp(ok) == 0:
        return float(ok[0]), float(ok[0])
    return float(lo), float(hi)


def _bootstrap(data, statistic, vectorized: bool, n_boot: int, ci_level: float, method, rng):
    """``scipy.stats.bootstrap`` with warnings silenced (a degenerate resample is handled by
    the caller)."""
    import warnings

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return sst.bootstrap(
            data,
            statistic,
            n_resamples=n_boot,
            vectorized=vectorized,
            confidence_level=ci_level,
            method=method,
            rng=rng,
        )


def _ci(res, ci_level: float):
    """(low, high, draws) of a bootstrap result: the percentile interval of the finite draws
    when the method's interval is not finite, (v, v) when every resample gave v."""
    draws = np.asarray(res.bootstrap_distribution, float)
    lo, hi = res.confidence_interval
    if not (np.isfinite(lo) and np.isfinite(hi)):
        ok = draws[np.isfinite(draws)]
        if len(ok) == 0:
            return float("nan"), float("nan"), draws
        a = (1 - ci_level) / 2
        lo, hi = np.quantile(ok, [a, 1 - a])
    lo, hi = _interval(draws, lo, hi)
    return lo, hi, draws


def bootstrap_ci(
    fn,
    n: int,
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
    method: Literal["BCa", "percentile", "basic"] = "BCa",
    *,
    vectorized: bool = False,
):
    """Bootstrap interval of ``fn(idx)`` over ``n`` resampled units (subjects).

    ``fn`` receives an index array (resampled with replacement) and returns a float. The
    interval is bias-corrected and accelerated (``method="BCa"``, Efron 1987; the right
    choice for bounded, skewed effect sizes such as Kendall's W, whose percentile interval
    misses above the truth) or the plain percentile interval (``"percentile"``), both computed
    by ``scipy.stats.bootstrap`` from ``default_rng(SeedSequence(seed))``, so reproducible.
    When every resample gives the same value the interval is that value at both ends
    (degenerate; the report says so). Returns ``(low, high, draws)``.

    ``vectorized=True``: ``fn`` takes an integer index array of shape ``(..., n)`` (one
    resample per row: all bootstrap resamples at once, the jackknife resamples of BCa with
    ``n - 1`` columns, the original ``(n,)``) and returns the statistic of every row, shape
    ``(...)``. The resamples are the same draws as with a scalar ``fn`` (scipy draws the
    indices before it calls the statistic), so the interval is the same; only the
    per-resample Python calls are gone.

    References
    ----------
    Efron, B. (1987). Better bootstrap confidence intervals. JASA 82, 171-185.
    """
    if n_boot <= 0 or n < 2:
        return float("nan"), float("nan"), np.array([])
    rng = np.random.default_rng(_ss(seed))

    def stat(i, axis=-1):  # axis: scipy's vectorised call names it (always the last)
        i = np.asarray(i).astype(np.intp)
        return np.asarray(fn(i), float) if vectorized else fn(i)

    res = _bootstrap((np.arange(n),), stat, vectorized, n_boot, ci_level, method, rng)
    return _ci(res, ci_level)


def bootstrap_ci_groups(
    fn, groups, n_boot: int = 2000, seed=0, ci_level: float = 0.95, *, vectorized: bool = False
):
    """BCa interval of ``fn(*groups)`` resampling within each independent group
    (``scipy.stats.bootstrap`` with several samples). Returns ``(low, high)``.

    ``vectorized=True``: ``fn`` takes the groups as arrays of shape ``(..., n_j)`` (equal
    leading shapes, one resample per row) and returns the statistic of every row; the draws
    are the same as with a scalar ``fn``."""
    if n_boot <= 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(_ss(seed))
    if vectorized:

        def stat(*g, axis=-1):
            return np.asarray(fn(*g), float)

    else:
        stat = fn
    res = _bootstrap(tuple(groups), stat, vectorized, n_boot, ci_level, "BCa", rng)
    lo, hi, _ = _ci(res, ci_level)
    return lo, hi


# ----------------------------------------------------------------------------- Friedman
def kendall_w(x: np.ndarray) -> float:
    """Kendall's coefficient of concordance W of an (n subjects, k levels) array, tie-corrected.

    Notes
    -----
    With within-subject ranks :math:`R_{ij}` and rank sums :math:`R_j`,
    :math:`W = \\frac{12 \\sum_j R_j^2 - 3 n^2 k (k+1)^2}{n^2 k (k^2 - 1) - n \\sum T}`, with
    :math:`T = \\sum (t^3 - t)` over tied groups within a subject. The Friedman statistic is
    :math:`Q = n (k - 1) W`.

    References
    ----------
    Kendall, M. G., & Babington Smith, B. (1939). The problem of m rankings. Ann. Math. Stat.
    10, 275-287.
    """
    x = np.asarray(x, dtype=float)
    n, k = x.shape
    r = sst.rankdata(x, axis=1)
    ssbn = (r.sum(axis=0) ** 2).sum()
    eq = (x[:, :, None] == x[:, None, :]).sum(axis=2)
    ties = float((eq**2 - 1).sum())
    den = n**2 * k * (k - 1) * (k + 1) - n * ties
    return float((12 * ssbn - 3 * n**2 * k * (k + 1) ** 2) / den) if den > 0 else float("nan")


def _kendall_w_rows(x: np.ndarray) -> np.ndarray:
    """:func:`kendall_w` of every (n, k) matrix of an (..., n, k) array, in one pass.

    The same sums as :func:`kendall_w`: the ranks are half-integers, so their sums and the
    tie counts are exact and every W equals the scalar function's bit for bit. The size t of
    the tie group of each value is its max rank - min rank + 1, so :math:`\\sum (t^3 - t)`
    is the sum of :math:`t^2 - 1` over the values, without a (k, k) comparison per row.
    """
    x = np.asarray(x, dtype=float)
    n, k = x.shape[-2:]
    lo = sst.rankdata(x, method="min", axis=-1)
    hi = sst.rankdata(x, method="max", axis=-1)
    r = (lo + hi) / 2
    ssbn = (r.sum(axis=-2) ** 2).sum(axis=-1)
    t = hi - lo + 1
    ties = (t**2 - 1).sum(axis=(-2, -1))
    den = n**2 * k * (k - 1) * (k + 1) - n * ties
    with np.errstate(all="ignore"):
        w = (12 * ssbn - 3 * n**2 * k * (k + 1) ** 2) / den
    return np.where(den > 0, w, np.nan)


def friedman(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    *,
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
    name: str | None = None,
) -> TestResult:
    """Friedman test of ``dv`` across the levels of ``within``, with Kendall's W.

    Notes
    -----
    :math:`Q = n (k - 1) W \\sim \\chi^2_{k-1}` (tie-corrected, equal to
    ``scipy.stats.friedmanchisquare`` and ``pingouin.friedman``). The CI of W is a percentile
    bootstrap over subjects.

    References
    ----------
    Friedman, M. (1937). The use of ranks to avoid the assumption of normality implicit in the
    analysis of variance. JASA 32, 675-701.
    """
    w = wide_within(data, dv, within, subject)
    x = w.to_numpy()
    n, k = x.shape
    if n < 2 or k < 2:
        raise InputError(
            f"Friedman needs >= 2 complete subjects and >= 2 levels of {within!r}; got {n} x {k}",
            key=within,
        )
    W = kendall_w(x)
    Q = n * (k - 1) * W
    p = float(sst.chi2.sf(Q, k - 1))
    lo, hi, _ = bootstrap_ci(
        lambda i: _kendall_w_rows(x[i]), n, n_boot, seed, ci_level, vectorized=True
    )
    eff = apa_effect("W", W, lo, hi, ci_level)
    reps = len(data.dropna(subset=[dv])) > n * k
    return TestResult(
        name=name or f"{dv} across {within}",
        test="Friedman",
        statistic=Q,
        statistic_name="chi2",
        df=k - 1,
        p=p,
        n=n,
        effect_size=W,
        effect_size_name="Kendall's W",
        ci_low=lo,
        ci_high=hi,
        ci_level=ci_level,
        apa=apa_chi2(Q, k - 1, n, p, eff),
        unit=f"subject means ({n} subjects x {k} {within} levels"
        f"{', repetitions averaged' if reps else ''})",
        note=f"levels: {', '.join(map(str, w.columns))}; W CI: BCa bootstrap over "
        f"subjects ({n_boot} resamples, seed {seed_text(seed)})",
    )


# ----------------------------------------------------------------------------- Kruskal
def epsilon_squared(H: float, n: int) -> float:
    """Epsilon squared of a Kruskal-Wallis H: :math:`\\varepsilon^2 = H (n + 1) / (n^2 - 1)
    = H / (n - 1)` (Tomczak & Tomczak 2014, Trends Sport Sci. 21, 19-25)."""
    return float(H / (n - 1)) if n > 1 else float("nan")


def _kw_h(groups) -> float:
    try:
        return float(sst.kruskal(*groups).statistic)
    except ValueError:
        return float("nan")


def _kw_epsilon_rows(*groups, n: int) -> np.ndarray:
    """ε² of the tie-corrected H of every row of the groups (arrays of shape (..., n_j)):
    ``scipy.stats.kruskal`` along the last axis, the same arithmetic as one call per row."""
    with np.errstate(all="ignore"):
        h = np.asarray(sst.kruskal(*groups, axis=-1).statistic, float)
        return h / (n - 1) if n > 1 else np.full(h.shape, np.nan)


def kruskal(
    data: pd.DataFrame,
    dv: str,
    between: str,
    *,
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
    name: str | None = None,
) -> TestResult:
    """Kruskal-Wallis H test of ``dv`` across the groups of ``between``, with epsilon squared.

    Every row is an independent observation (the thesis's analysis of the viewing conditions
    and of the time bins). H is tie-corrected (``scipy.stats.kruskal``); the CI of ε² is a
    percentile bootstrap resampling within each group.

    References
    ----------
    Kruskal, W. H., & Wallis, W. A. (1952). Use of ranks in one-criterion variance analysis.
    JASA 47, 583-621.
    """
    _check(data, dv, between)
    d = data[[dv, between]].dropna()
    levels = _levels(d[between])
    groups = [d.loc[d[between] == g, dv].to_numpy(float) for g in levels]
    groups = [g for g in groups if len(g)]
    k = len(groups)
    N = int(sum(len(g) for g in groups))
    if k < 2:
        raise InputError(f"Kruskal-Wallis needs >= 2 groups of {between!r}; got {k}", key=between)
    res = sst.kruskal(*groups)
    H, p = float(res.statistic), float(res.pvalue)
    eps = epsilon_squared(H, N)
    lo, hi = bootstrap_ci_groups(
        lambda *g: _kw_epsilon_rows(*g, n=N), groups, n_boot, seed, ci_level, vectorized=True
    )
    eff = apa_effect("ε²", eps, lo, hi, ci_level)
    return TestResult(
        name=name or f"{dv} across {between}",
        test="Kruskal-Wallis",
        statistic=H,
        statistic_name="H",
        df=k - 1,
        p=p,
        n=N,
        effect_size=eps,
        effect_size_name="epsilon squared",
        ci_low=float(lo),
        ci_high=float(hi),
        ci_level=ci_level,
        apa=apa_h(H, k - 1, N, p, eff),
        unit=f"observations treated as independent ({N} in {k} {between} groups)",
        note=f"groups: {', '.join(map(str, levels))}; ε² CI: BCa bootstrap "
        f"within groups ({n_boot} resamples, seed {seed_text(seed)})",
    )


# ----------------------------------------------------------------------------- pairwise
def _rbc_paired(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation (Kerby 2014): (R+ - R-) / (R+ + R-)."""
    d = d[d != 0]
    if len(d) == 0:
        return float("nan")
    r = sst.rankdata(np.abs(d))
    return float((r[d > 0].sum() - r[d < 0].sum()) / r.sum())


def _rbc_paired_rows(d: np.ndarray) -> np.ndarray:
    """:func:`_rbc_paired` of every row of an (..., n) array of differences.

    Zeros are the smallest |d|, so a nonzero difference's rank among the nonzero ones is its
    rank among all minus the number of zeros; R+ + R- is the sum of those ranks. The ranks are
    half-integers, the sums exact, so every value equals the scalar function's bit for bit
    (NaN when a row has no nonzero difference).
    """
    d = np.asarray(d, float)
    r = sst.rankdata(np.abs(d), axis=-1) - (d == 0).sum(axis=-1, keepdims=True)
    rp = np.where(d > 0, r, 0.0).sum(axis=-1)
    rm = np.where(d < 0, r, 0.0).sum(axis=-1)
    with np.errstate(all="ignore"):
        return (rp - rm) / (rp + rm)


def _rbc_independent(x: np.ndarray, y: np.ndarray) -> float:
    """Rank-biserial correlation of two independent samples: 2 U_x / (n_x n_y) - 1, positive
    when x tends to exceed y (Glass 1965; Kerby 2014)."""
    u = sst.mannwhitneyu(x, y, alternative="two-sided").statistic
    return float(2 * u / (len(x) * len(y)) - 1)


def _rbc_independent_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`_rbc_independent` of every row of (..., n_x) and (..., n_y) arrays:
    :math:`U_x = R_x - n_x (n_x + 1) / 2` from the average ranks of the pooled row, as
    ``scipy.stats.mannwhitneyu`` computes it (half-integer sums: exact, the same bits)."""
    nx, ny = x.shape[-1], y.shape[-1]
    r = sst.rankdata(np.concatenate([x, y], axis=-1), axis=-1)
    u = r[..., :nx].sum(axis=-1) - nx * (nx + 1) / 2
    return 2 * u / (nx * ny) - 1


def pairwise_nonparametric(
    data: pd.DataFrame,
    dv: str,
    *,
    within: str | None = None,
    between: str | None = None,
    subject: str | None = None,
    padjust: str = "holm",
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
) -> pd.DataFrame:
    """Post-hoc pairwise tests with Holm-adjusted p-values and rank-biserial effect sizes.

    ``within`` (with ``subject``): Wilcoxon signed-rank tests on subject means
    (``scipy.stats.wilcoxon``, two-sided); effect size the matched-pairs rank-biserial
    correlation :math:`r_{rb} = (R_+ - R_-)/(R_+ + R_-)` of A - B. ``between``: Mann-Whitney U
    tests (``scipy.stats.mannwhitneyu``); :math:`r_{rb} = 2U_A/(n_A n_B) - 1`. CIs are
    percentile bootstraps over subjects (paired) or within groups.

    Returns
    -------
    DataFrame with columns ``A, B, test, statistic, statistic_name, n, n_a, n_b, p_unc, p_adj,
    padjust, effect_size, effect_size_name, ci_low, ci_high, ci_level, apa``.

    References
    ----------
    Kerby, D. S. (2014). The simple difference formula: an approach to teaching nonparametric
    correlation. Comprehensive Psychology 3, 11.IT.3.1.
    """
    if (within is None) == (between is None):
        raise InputError("give exactly one of within= or between=", key="within")
    if padjust not in ("holm", "none"):
        raise InputError(f"padjust must be 'holm' or 'none', got {padjust!r}", key="padjust")
    rows = []
    ss = _ss(seed)
    if within is not None:
        if subject is None:
            raise InputError("within= needs subject=", key="subject")
        w = wide_within(data, dv, within, subject)
        pairs = list(itertools.combinations(w.columns, 2))
        children = ss.spawn(len(pairs))
        for (a, b), child in zip(pairs, children):
            d = (w[a] - w[b]).to_numpy(float)
            res = sst.wilcoxon(w[a].to_numpy(float), w[b].to_numpy(float))
            r = _rbc_paired(d)
            lo, hi, _ = bootstrap_ci(
                lambda i, d=d: _rbc_paired_rows(d[i]),
                len(d),
                n_boot,
                child,
                ci_level,
                vectorized=True,
            )
            rows.append(
                dict(
                    A=a,
                    B=b,
                    test="Wilcoxon signed-rank",
                    statistic=float(res.statistic),
                    statistic_name="T",
                    n=len(d),
                    n_a=len(d),
                    n_b=len(d),
                    p_unc=float(res.pvalue),
                    effect_size=r,
                    ci_low=lo,
                    ci_high=hi,
                )
            )
    else:
        _check(data, dv, between)
        d0 = data[[dv, between]].dropna()
        levels = _levels(d0[between])
        pairs = list(itertools.combinations(levels, 2))
        children = ss.spawn(len(pairs))
        for (a, b), child in zip(pairs, children):
            x = d0.loc[d0[between] == a, dv].to_numpy(float)
            y = d0.loc[d0[between] == b, dv].to_numpy(float)
            mw = sst.mannwhitneyu(x, y, alternative="two-sided")
            r = float(2 * mw.statistic / (len(x) * len(y)) - 1)
            lo, hi = bootstrap_ci_groups(
                _rbc_independent_rows, (x, y), n_boot, child, ci_level, vectorized=True
            )
            rows.append(
                dict(
                    A=a,
                    B=b,
                    test="Mann-Whitney U",
                    statistic=float(mw.statistic),
                    statistic_name="U",
                    n=len(x) + len(y),
                    n_a=len(x),
                    n_b=len(y),
                    p_unc=float(mw.pvalue),
                    effect_size=r,
                    ci_low=float(lo),
                    ci_high=float(hi),
                )
            )
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    df["p_adj"] = holm(df["p_unc"]) if padjust == "holm" else df["p_unc"]
    df["padjust"] = padjust
    df["effect_size_name"] = "rank-biserial r"
    df["ci_level"] = ci_level
    adj = "holm" if padjust == "holm" else None
    apa = []
    row: Any  # a row of df (columns as attributes)
    for row in df.itertuples():
        eff = apa_effect("r_rb", row.effect_size, row.ci_low, row.ci_high, ci_level)
        if row.statistic_name == "T":
            apa.append(apa_signed_rank(row.statistic, row.n, row.p_adj, eff, adj))
        else:
            apa.append(apa_u(row.statistic, row.n_a, row.n_b, row.p_adj, eff, adj))
    df["apa"] = apa
    return df


def pairwise_to_tests(df: pd.DataFrame, dv: str, factor: str) -> list[TestResult]:
    """One :class:`TestResult` per row of :func:`pairwise_nonparametric` (p is the adjusted p)."""
    out = []
    r: Any  # a row of df (columns as attributes)
    for r in df.itertuples():
        out.append(
            TestResult(
                name=f"{dv}: {r.A} vs {r.B} ({factor})",
                test=f"{r.test} ({r.padjust})" if r.padjust != "none" else r.test,
                statistic=r.statistic,
                statistic_name=r.statistic_name,
                df=None,
                p=r.p_adj,
                n=int(r.n),
                effect_size=r.effect_size,
                effect_size_name=r.effect_size_name,
                ci_low=r.ci_low,
                ci_high=r.ci_high,
                ci_level=r.ci_level,
                apa=r.apa,
                unit=(
                    f"subject means ({int(r.n)} subjects, paired)"
                    if r.statistic_name == "T"
                    else f"independent groups (n = {int(r.n_a)} and {int(r.n_b)})"
                ),
                note=f"unadjusted {format_p(r.p_unc)}",
            )
        )
    return out


def compare_within(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    *,
    n_boot: int = 2000,
    seed=0,
    ci_level: float = 0.95,
    name: str | None = None,
    posthoc: bool = True,
) -> list[TestResult]:
    """One within-subject comparison of ``dv`` across ``within`` on subject means.

    Three or more levels: the Friedman test, then Holm-adjusted Wilcoxon signed-rank pairs
    (``posthoc=False``: the Friedman test alone, the same value: the pairs draw from their own
    seed). Two levels: the Wilcoxon signed-rank test alone - one test for one question (a
    Friedman test of two levels is a sign test and would disagree with it).
    """
    ss = _ss(seed)
    a, b = ss.spawn(2)
    levels = wide_within(data, dv, within, subject).columns
    if len(levels) < 2:
        return []
    if len(levels) == 2:
        pw = pairwise_nonparametric(
            data,
            dv,
            within=within,
            subject=subject,
            padjust="none",
            n_boot=n_boot,
            seed=b,
            ci_level=ci_level,
        )
        out = pairwise_to_tests(pw, dv, within)
        if name:
            out[0].name = f"{name}: {out[0].name.split(': ', 1)[-1]}"
        return out
    out = [
        friedman(
            data,
            dv,
            within,
            subject,
            n_boot=n_boot,
            seed=a,
            ci_level=ci_level,
            name=name or f"{dv} across {within}",
        )
    ]
    if not posthoc:
        return out
    pw = pairwise_nonparametric(
        data, dv, within=within, subject=subject, n_boot=n_boot, seed=b, ci_level=ci_level
    )
    tests = pairwise_to_tests(pw, dv, within)
    for t in tests:
        t.role = "secondary"
    return out + tests
