"""Repeated-measures inference with the subject as the unit of analysis.

Tidy DataFrames in (``data, dv, within, subject``, as in pingouin); repetitions of a cell are
averaged per subject before any test, so N is the number of subjects.

- :func:`rm_anova`: repeated-measures ANOVA on subject x cell means (``pingouin.rm_anova``,
  or ``pingouin.mixed_anova`` with a between-subjects factor), Greenhouse-Geisser corrected
  degrees of freedom and p, Mauchly's test, generalized eta squared.
- :func:`two_stage_trend`: each subject's own polynomial trend over an ordered within factor
  (time bins), then a one-sample t test of the coefficients across subjects with n - 1 df
  (the "summary statistics" approach; Holmes & Friston 1998).
- :func:`random_slopes_trend`: the same trend as a linear mixed model with a random intercept
  and random slopes per subject (statsmodels ``mixedlm``), t tests with the between-subject
  n - 1 df; it says whether it converged, so a caller can fall back on the two-stage test.

References
----------
Greenhouse, S. W., & Geisser, S. (1959). On methods in the analysis of profile data.
Psychometrika 24, 95-112.
Olejnik, S., & Algina, J. (2003). Generalized eta and omega squared statistics. Psychological
Methods 8, 434-447.
Bakeman, R. (2005). Recommended effect size statistics for repeated measures designs.
Behavior Research Methods 37, 379-384.
Holmes, A. P., & Friston, K. J. (1998). Generalisability, random effects and population
inference. NeuroImage 7, S754.
Barr, D. J., Levy, R., Scheepers, C., & Tily, H. J. (2013). Random effects structure for
confirmatory hypothesis testing: keep it maximal. J. Mem. Lang. 68, 255-278.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ..lazy import module

if TYPE_CHECKING:
    from scipy import stats as sst
else:
    sst = module("scipy.stats", __name__, "sst")  # imported on first use

from ..errors import InputError
from .apa import apa_coefficient, apa_effect, apa_f, format_number, format_p
from .result import TestResult

__all__ = ["cell_means", "rm_anova", "two_stage_trend", "random_slopes_trend"]


def _cols(data: pd.DataFrame, *cols):
    if not isinstance(data, pd.DataFrame):
        raise InputError(
            "data must be a pandas DataFrame (tidy, one row per observation)", key="data"
        )
    for c in cols:
        if c is not None and c not in data.columns:
            raise InputError(
                f"column {c!r} not in data; columns are {', '.join(map(str, data.columns))}", key=c
            )


def cell_means(
    data: pd.DataFrame, dv: str, within, subject: str, between: str | None = None
) -> tuple[pd.DataFrame, int]:
    """Mean ``dv`` per subject and cell of the ``within`` factors, complete subjects only.

    Returns ``(means, n_dropped)``: a tidy frame ``subject, *within, [between], dv`` and the
    number of subjects left out because they miss a cell (listwise, as pingouin does).
    """
    within = [within] if isinstance(within, str) else list(within)
    _cols(data, dv, subject, between, *within)
    keys = [subject, *within] + ([between] if between else [])
    d = data[keys + [dv]].dropna()
    m = d.groupby(keys, observed=True, sort=True)[dv].mean().reset_index()
    n_cells = int(np.prod([d[w].nunique() for w in within]))
    per = m.groupby(subject, observed=True)[dv].count()
    full = per.index[per.to_numpy() == n_cells]
    dropped = int(d[subject].nunique() - len(full))
    return m[m[subject].isin(full)].reset_index(drop=True), dropped


def _norm(df: pd.DataFrame) -> pd.DataFrame:
    """pingouin's column names without the version differences (``p-unc`` vs ``p_unc``)."""
    return df.rename(columns=lambda c: str(c).replace("-", "_"))


def huynh_feldt_epsilon(eps_gg: float, n: int, df1: float, groups: int = 1) -> float:
    """Huynh-Feldt epsilon from the Greenhouse-Geisser one, with Lecoutre's (1991)
    correction: ``min(1, ((n - g + 1) p ε_GG - 2) / (p (n - g - p ε_GG)))``, ``p`` the
    effect's numerator df, ``g`` the number of between-subject groups (``pingouin.epsilon``
    with ``correction="hf"`` for g = 1)."""
    p = float(df1)
    num = (n - groups + 1) * p * eps_gg - 2.0
    den = p * (n - groups - p * eps_gg)
    return float(min(1.0, num / den)) if den > 0 else 1.0


def rm_anova(
    data: pd.DataFrame,
    dv: str,
    within,
    subject: str,
    *,
    between: str | None = None,
    name: str | None = None,
    dv_label: str | None = None,
) -> list[TestResult]:
    """Repeated-measures ANOVA of ``dv`` over one or two ``within`` factors (subject means).

    Notes
    -----
    Each subject contributes one mean per cell (repetitions averaged), so the error term of an
    effect is its interaction with subjects: :math:`F = MS_{effect} / MS_{effect \\times S}`
    with df :math:`(k - 1, (k - 1)(n - 1))`. Sphericity: an epsilon multiplies both df and the
    p is read from the corrected F distribution (a two-level factor has
    :math:`\\varepsilon = 1`): the Huynh-Feldt :math:`\\tilde\\varepsilon_{HF} = \\min(1,
    ((n - g + 1) p \\hat\\varepsilon_{GG} - 2) / (p (n - g - p \\hat\\varepsilon_{GG})))`
    (p the effect's df, g the number of groups; Huynh & Feldt 1976 with Lecoutre's 1991
    correction, as ``pingouin.epsilon(correction="hf")`` for g = 1), with the
    Greenhouse-Geisser :math:`\\hat\\varepsilon_{GG}` in the note. With a dozen subjects and
    an effect of many df :math:`\\hat\\varepsilon_{GG}` is biased low even when sphericity
    holds, so GG, alone or by Girden's (1992) rule (GG below 0.75), rejected .015-.018 of the
    null 5 x 3 interactions of the head-aiming design at alpha .05; HF held .04-.07 there and
    under spread that grows with azimuth (bench/stats_calibration.py). Mauchly's W is in the note.
    Effect size the generalized eta squared :math:`\\eta^2_G = SS_{effect} / (SS_{effect} +
    \\sum SS_{error\\ terms} + SS_{subjects})` (Olejnik & Algina 2003; Bakeman 2005). All by
    ``pingouin.rm_anova`` (``pingouin.mixed_anova`` when ``between`` is given, one within
    factor), whose F and p agree with ``statsmodels.stats.anova.AnovaRM``.

    Returns
    -------
    list of TestResult, one per effect (main effects, then the interaction), ``p`` the
    sphericity-corrected p (GG or HF, named in ``test``), ``df`` the corrected ``[df1, df2]``.
    """
    import pingouin as pg

    within = [within] if isinstance(within, str) else list(within)
    if not 1 <= len(within) <= 2 or (between and len(within) != 1):
        raise InputError(
            "rm_anova takes one or two within factors, or one within factor with a between factor",
            key="within",
        )
    m, dropped = cell_means(data, dv, within, subject, between)
    n = int(m[subject].nunique())
    levels = {w: list(pd.unique(m[w])) for w in within}
    within = [w for w in within if len(levels[w]) >= 2]
    if n < 2 or not within:
        raise InputError(
            f"repeated-measures ANOVA of {dv!r} needs >= 2 complete subjects and "
            f"a factor with >= 2 levels; got {n} subjects",
            key=subject,
        )

    def fit(correction):
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            if between:
                return _norm(
                    pg.mixed_anova(
                        data=m,
                        dv=dv,
                        within=within[0],
                        between=between,
                        subject=subject,
                        correction=correction,
                        effsize="ng2",
                    )
                )
            return _norm(
                pg.rm_anova(
                    data=m,
                    dv=dv,
                    within=within if len(within) > 1 else within[0],
                    subject=subject,
                    correction=correction,
                    detailed=True,
                    effsize="ng2",
                )
            )

    no_eps = ""
    try:
        aov = fit(True)
    except (ZeroDivisionError, ValueError, np.linalg.LinAlgError):
        # too few subjects for Mauchly's test and the Greenhouse-Geisser epsilon (e.g. 2):
        # the uncorrected F of statsmodels' AnovaRM, said so
        if between:
            raise
        from statsmodels.stats.anova import AnovaRM

        t = AnovaRM(m, dv, subject, within=within).fit().anova_table
        aov = pd.DataFrame(
            {
                "Source": [str(i).replace(":", " * ") for i in t.index],
                "F": t["F Value"].to_numpy(float),
                "ddof1": t["Num DF"].to_numpy(float),
                "ddof2": t["Den DF"].to_numpy(float),
                "p_unc": t["Pr > F"].to_numpy(float),
            }
        )
        no_eps = (
            "; Greenhouse-Geisser epsilon not computable with these subjects (uncorrected, "
            "statsmodels AnovaRM)"
        )
    label = dv_label or dv
    cells = " x ".join(f"{len(levels[w])} {w}" for w in within)
    unit = (
        f"subject means ({n} subjects x {cells}{', repetitions averaged' if len(data) > len(m) else ''})"
        + (f"; {dropped} incomplete subjects left out" if dropped else "")
    )
    out = []
    df_err = {}
    if "Error" in set(aov["Source"]):  # one-way detailed: df of the error row
        df_err = {"*": float(aov.loc[aov["Source"] == "Error", "DF"].iloc[0])}
    for r in aov.to_dict("records"):
        src = str(r["Source"])
        if src in ("Error", "Residual") or not np.isfinite(r.get("F", np.nan)):
            continue
        df1 = float(r.get("ddof1", r.get("DF", r.get("DF1", np.nan))))
        df2 = float(r.get("ddof2", r.get("DF2", df_err.get("*", np.nan))))
        eps_gg = float(r.get("eps", 1.0)) if np.isfinite(r.get("eps", np.nan)) else 1.0
        p_unc = float(r["p_unc"])
        corrected = src not in (between,) and eps_gg < 1 and np.isfinite(r.get("p_GG_corr", np.nan))
        kind: str | None = None
        eps = 1.0
        if corrected:
            groups = int(m[between].nunique()) if between else 1
            eps_hf = huynh_feldt_epsilon(eps_gg, n, df1, groups)
            kind, eps = "HF", eps_hf
        d1, d2 = (df1 * eps, df2 * eps) if corrected else (df1, df2)
        p = float(sst.f.sf(float(r["F"]), d1, d2)) if corrected else p_unc
        eta = float(r.get("ng2", r.get("np2", np.nan)))
        eff = apa_effect("η²G", eta)
        sph = ""
        if "W_spher" in r and np.isfinite(r.get("W_spher", np.nan)):
            sph = (
                f"; Mauchly's W = {format_number(r['W_spher'], None, False)}, "
                f"{format_p(r['p_spher'])}"
            )
        effect = src.replace(" * ", " x ")
        out.append(
            TestResult(
                name=name.format(effect=effect) if name else f"{label}: effect of {effect}",
                test="repeated-measures ANOVA"
                + ({"GG": " (Greenhouse-Geisser)", "HF": " (Huynh-Feldt)"}.get(kind or "", "")),
                statistic=float(r["F"]),
                statistic_name="F",
                df=[d1, d2],
                p=p,
                n=n,
                effect_size=eta,
                effect_size_name="generalized eta squared",
                apa=apa_f(r["F"], d1, d2, p, eff, kind),
                unit=unit,
                note=(
                    f"epsilon_GG = {format_number(eps_gg)}, epsilon_HF = "
                    f"{format_number(huynh_feldt_epsilon(eps_gg, n, df1, groups))} (used), "
                    f"uncorrected F({df1:g}, {df2:g}) {format_p(p_unc)}{sph}"
                    if corrected
                    else f"uncorrected F({df1:g}, {df2:g}){sph}"
                )
                + (no_eps or "; pingouin"),
            )
        )
    return out


def _design_matrix(t: np.ndarray, degree: int, centre: float) -> np.ndarray:
    x = np.asarray(t, float) - centre
    return np.vander(x, degree + 1, increasing=True)


TERMS = ("intercept", "linear", "quadratic", "cubic")


#: seed of the random sign patterns of :func:`sign_flip_p` above ``max_exact`` subjects
SIGN_FLIP_SEED = 19350101


def sign_flip_p(x, max_exact: int = 16, draws: int = 65536, seed: int = SIGN_FLIP_SEED) -> float:
    """Two-sided sign-flip permutation p of the one-sample t statistic of ``x`` against 0.

    Under H0 each subject's value is symmetric about 0 (independent, not necessarily
    identically distributed), so every pattern of signs is equally likely and the p
    ``#{patterns: |t*| >= |t|} / #patterns`` is exact (Fisher 1935; Good 2005, ch. 3), for any
    spread of the subjects' values; the t test's level relies on their normality and is
    conservative with heavy tails (the subjects' own trend coefficients are such a case:
    .020-.025 at alpha .05 in bench/stats_calibration.py). All ``2^n`` patterns up to
    ``max_exact`` values, else ``draws`` seeded random patterns plus the observed one.
    """
    x = np.asarray(x, float)
    n = len(x)
    if n < 2:
        return float("nan")
    if n <= max_exact:
        signs = ((np.arange(2**n)[:, None] >> np.arange(n)) & 1) * 2.0 - 1.0
    else:
        rng = np.random.default_rng(seed)
        signs = np.vstack([np.ones(n), rng.choice([-1.0, 1.0], size=(draws, n))])
    xs = signs * x
    mean = xs.mean(axis=1)
    sd = xs.std(axis=1, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(sd > 0, mean / (sd / np.sqrt(n)), np.where(mean == 0, 0.0, np.inf))
    m0 = x.mean()
    s0 = x.std(ddof=1)
    t0 = abs(m0 / (s0 / np.sqrt(n))) if s0 > 0 else (0.0 if m0 == 0 else np.inf)
    return float(np.mean(np.abs(t) >= t0 * (1 - 1e-12)))


def two_stage_trend(
    data: pd.DataFrame,
    dv: str,
    time: str,
    subject: str,
    *,
    degree: int = 2,
    unit: str = "",
    name: str | None = None,
) -> dict:
    """Each subject's polynomial trend over ``time``, tested across subjects (n - 1 df).

    Notes
    -----
    Stage 1: per subject, the OLS fit :math:`y_{ij} = \\beta_{0i} + \\beta_{1i} c_j +
    \\beta_{2i} c_j^2 + e_{ij}` on the subject's cell means, with :math:`c_j` the time value
    centred on the mean of the time levels. Stage 2: for each term, the one-sample t of the
    n coefficients against 0, :math:`t = \\bar\\beta / (s_\\beta / \\sqrt n)` with n - 1 df
    (``scipy.stats.ttest_1samp``), its p from the sign-flip permutation distribution
    (:func:`sign_flip_p`; exact under symmetric subject coefficients, which subjects whose
    curves differ in depth and timing give heavy-tailed); the t-distribution p is in the note.
    Subject-specific curves are allowed to differ, so a test does not mistake their spread
    for a fixed effect.

    Returns
    -------
    dict with ``centre``, ``coefficients`` (subjects x terms DataFrame), ``mean``, ``se``,
    ``t``, ``p`` (dicts per term), ``n``, and ``tests`` (TestResult per non-intercept term).
    """
    m, dropped = cell_means(data, dv, time, subject)
    levels = np.unique(m[time].to_numpy(float))  # sorted
    if len(levels) < degree + 1:
        raise InputError(
            f"a degree-{degree} trend needs >= {degree + 1} levels of {time!r}", key=time
        )
    centre = float(levels.mean())
    rows = {}
    for s, g in m.groupby(subject, observed=True, sort=True):
        X = _design_matrix(g[time].astype(float).to_numpy(), degree, centre)
        beta = np.linalg.lstsq(X, g[dv].to_numpy(float), rcond=None)[0]
        rows[s] = beta
    coef = pd.DataFrame.from_dict(rows, orient="index", columns=list(TERMS[: degree + 1]))
    n = len(coef)
    if n < 2:
        raise InputError(
            f"the two-stage trend test needs >= 2 complete subjects, got {n}", key=subject
        )
    out: dict[str, Any] = {
        "centre": centre,
        "coefficients": coef,
        "n": n,
        "mean": {},
        "se": {},
        "t": {},
        "p": {},
        "tests": [],
    }
    u = (
        f"subjects' own coefficients ({n} subjects, {len(levels)} {time} levels, "
        f"repetitions averaged)" + (f"; {dropped} incomplete subjects left out" if dropped else "")
    )
    for k, term in enumerate(TERMS[1 : degree + 1], start=1):
        b = coef[term].to_numpy(float)
        res = sst.ttest_1samp(b, 0.0)
        p_flip = sign_flip_p(b)
        se = float(b.std(ddof=1) / np.sqrt(n))
        out["mean"][term], out["se"][term] = float(b.mean()), se
        out["t"][term], out["p"][term] = float(res.statistic), p_flip
        per = f" per {time}{'²' if k == 2 else '³' if k == 3 else ''}"
        out["tests"].append(
            TestResult(
                name=(name or "{dv}: {term} {time} term").format(dv=dv, term=term, time=time),
                test="two-stage trend (per-subject OLS, one-sample t, sign-flip p)",
                statistic=float(res.statistic),
                statistic_name="t",
                df=n - 1,
                p=p_flip,
                n=n,
                apa=apa_coefficient(
                    f"{term} term",
                    b.mean(),
                    se,
                    res.statistic,
                    p_flip,
                    (unit + per).strip(),
                    "t",
                    n - 1,
                ),
                unit=u,
                note=f"{time} centred on {centre:g}; p by sign flips "
                f"({'all 2^' + str(n) if n <= 16 else '65,536 seeded'} patterns); "
                f"t-distribution {format_p(res.pvalue)}",
            )
        )
    return out


def random_slopes_trend(
    data: pd.DataFrame,
    dv: str,
    time: str,
    subject: str,
    *,
    degree: int = 2,
    unit: str = "",
    name: str | None = None,
) -> dict:
    """Polynomial trend as a linear mixed model with random intercept and slopes (REML).

    Notes
    -----
    :math:`y_{ij} = (\\beta_0 + u_{0i}) + (\\beta_1 + u_{1i}) c_j + (\\beta_2 + u_{2i}) c_j^2
    + \\varepsilon_{ij}` with :math:`u_i \\sim N(0, \\Sigma)` unstructured (the maximal
    structure of Barr et al. 2013), fitted with ``statsmodels.formula.api.mixedlm`` on the
    subject x time cell means. The fixed effects are tested with t on n - 1 df (the
    between-subject df of a slope that varies by subject) instead of the Wald z. The fit is
    ``converged`` when the optimiser says so, the random-effects covariance is positive
    definite and every SE is finite; a caller should otherwise use :func:`two_stage_trend`.

    Returns
    -------
    dict with ``converged``, ``centre``, ``coef``, ``se``, ``t``, ``p`` per term, ``fitted``
    (mean curve at the time levels), ``levels``, ``n``, ``n_obs``, ``tests``.
    """
    import statsmodels.formula.api as smf

    m, dropped = cell_means(data, dv, time, subject)
    levels = np.unique(m[time].to_numpy(float))  # sorted
    centre = float(levels.mean())
    d = pd.DataFrame({"_y": m[dv].to_numpy(float), "_g": m[subject].astype(str).to_numpy()})
    c = m[time].astype(float).to_numpy() - centre
    terms = []
    for k in range(1, degree + 1):
        d[f"_b{k}"] = c**k
        terms.append(f"_b{k}")
    n = int(d["_g"].nunique())
    rhs = " + ".join(terms)
    converged = False
    fit = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fit = smf.mixedlm(f"_y ~ {rhs}", d, groups=d["_g"], re_formula=f"~{rhs}").fit(reml=True)
            ev = np.linalg.eigvalsh(np.asarray(fit.cov_re, float))
            converged = bool(
                fit.converged
                and ev.min() > 1e-8 * max(ev.max(), 1e-300)
                and np.all(np.isfinite(fit.bse[["Intercept", *terms]]))
            )
        except (np.linalg.LinAlgError, ValueError):
            converged = False
    out = {
        "converged": converged,
        "centre": centre,
        "levels": levels.tolist(),
        "n": n,
        "n_obs": int(len(d)),
        "coef": {},
        "se": {},
        "t": {},
        "p": {},
        "tests": [],
    }
    if fit is None:
        return out
    fe = fit.fe_params
    curve = np.full(len(levels), float(fe["Intercept"]))
    for k, tm in enumerate(terms, start=1):
        curve = curve + float(fe[tm]) * (levels - centre) ** k
    out["fitted"] = curve.tolist()
    out["intercept"] = float(fe["Intercept"])
    u = (
        f"subjects ({n} subjects x {len(levels)} {time} levels, repetitions averaged; "
        f"random intercept and slopes)"
        + (f"; {dropped} incomplete subjects left out" if dropped else "")
    )
    for k, tm in enumerate(terms, start=1):
        term = TERMS[k]
        b, se = float(fe[tm]), float(fit.bse[tm])
        t = b / se if se > 0 else float("nan")
        p = float(2 * sst.t.sf(abs(t), n - 1)) if np.isfinite(t) else float("nan")
        out["coef"][term], out["se"][term], out["t"][term], out["p"][term] = b, se, t, p
        per = f" per {time}{'²' if k == 2 else '³' if k == 3 else ''}"
        out["tests"].append(
            TestResult(
                name=(name or "{dv}: {term} {time} term").format(dv=dv, term=term, time=time),
                test="linear mixed model, random slopes (REML, t on n - 1 df)",
                statistic=t,
                statistic_name="t",
                df=n - 1,
                p=p,
                n=n,
                apa=apa_coefficient(f"{term} term", b, se, t, p, (unit + per).strip(), "t", n - 1),
                unit=u,
                note=f"{time} centred on {centre:g}; {len(d)} observations; "
                f"{'converged' if converged else 'did not converge'}; statsmodels",
            )
        )
    return out
