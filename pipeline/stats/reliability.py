"""Test-retest reliability of a measure across repetitions, and equivalence tests.

Tidy DataFrame in (``data, dv, subject, repetition``, as in pingouin), complete results out.

Reliability
-----------
From the two-way ANOVA of the n subjects x k repetitions table (one value per cell; several
trials of one subject in one repetition are averaged first), with mean squares for subjects
(rows) :math:`MS_R`, repetitions (columns) :math:`MS_C` and error :math:`MS_E`
(Shrout & Fleiss 1979; McGraw & Wong 1996):

- ICC(2,1), two-way random effects, absolute agreement, single measurement:
  :math:`\\frac{MS_R - MS_E}{MS_R + (k-1) MS_E + \\frac{k}{n}(MS_C - MS_E)}`;
- ICC(3,1), two-way mixed effects, consistency, single measurement:
  :math:`\\frac{MS_R - MS_E}{MS_R + (k-1) MS_E}`;
- ICC(3,k), the same for the mean of the k repetitions: :math:`\\frac{MS_R - MS_E}{MS_R}`;

the ICCs, F tests and p values by ``pingouin.intraclass_corr``, each with its 95 % confidence
interval from the F distribution (McGraw & Wong 1996; pingouin's own are rounded to two
decimals, these are not); :func:`reliabilities` gives the same values, bit for bit, for
many measures in one pass (pingouin's arithmetic applied to all their columns at once).
ICC(2,1) counts a systematic
change between repetitions (learning, fatigue) against reliability, ICC(3,1) does not; the
difference between them is that change.

The standard error of measurement is :math:`SEM = \\sqrt{MS_E}`, the within-subject SD that
is independent of the ICC form (Weir 2005; the alternative :math:`SD\\sqrt{1 - ICC}` depends
on the sample's spread and on which ICC), and the minimal detectable change at 95 % is
:math:`MDC_{95} = 1.96 \\sqrt 2\\, SEM` (a change between two measurements of one subject
larger than this is, with 95 % confidence, not measurement error; Weir 2005).

Equivalence
-----------
:func:`equivalence`: two one-sided tests (Schuirmann 1987; ``pingouin.tost``) of whether two
conditions (or repetitions) differ by less than ``margin``, in the measure's unit: the
difference is declared equivalent when both one-sided p are below alpha, i.e. the
(1 - 2 alpha) confidence interval of the difference lies inside (-margin, margin). The margin
is a choice of the researcher and is reported with the result; the MDC95 is a defensible one.

References
----------
Shrout, P. E., & Fleiss, J. L. (1979). Intraclass correlations: uses in assessing rater
reliability. Psychol. Bull. 86(2), 420-428.
McGraw, K. O., & Wong, S. P. (1996). Forming inferences about some intraclass correlation
coefficients. Psychol. Methods 1(1), 30-46.
Weir, J. P. (2005). Quantifying test-retest reliability using the intraclass correlation
coefficient and the SEM. J. Strength Cond. Res. 19(1), 231-240.
Koo, T. K., & Li, M. Y. (2016). A guideline of selecting and reporting intraclass correlation
coefficients for reliability research. J. Chiropr. Med. 15(2), 155-163.
Schuirmann, D. J. (1987). A comparison of the two one-sided tests procedure and the power
approach for assessing the equivalence of average bioavailability. J. Pharmacokinet.
Biopharm. 15(6), 657-680.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..errors import InputError
from .apa import format_number, format_p
from .result import TestResult

__all__ = [
    "anova_mean_squares",
    "reliability",
    "reliabilities",
    "reliability_tests",
    "equivalence",
    "icc_label",
]

_FORMS = {"ICC2": "ICC(2,1)", "ICC3": "ICC(3,1)", "ICC3k": "ICC(3,k)"}


def icc_label(icc: float) -> str:
    """Koo & Li's (2016) reading of an ICC's point estimate: poor (< .5), moderate (.5-.75),
    good (.75-.9), excellent (> .9); they advise reading the 95 % interval the same way."""
    if not np.isfinite(icc):
        return "undefined"
    return (
        "poor" if icc < 0.5 else "moderate" if icc < 0.75 else "good" if icc < 0.9 else "excellent"
    )


def _wide(data: pd.DataFrame, dv: str, subject: str, repetition: str):
    if not isinstance(data, pd.DataFrame):
        raise InputError(
            "data must be a pandas DataFrame (tidy, one row per observation)", key="data"
        )
    for c in (dv, subject, repetition):
        if c not in data.columns:
            raise InputError(
                f"column {c!r} not in data; columns are {', '.join(map(str, data.columns))}", key=c
            )
    w = data.groupby([subject, repetition], observed=True)[dv].mean().unstack(repetition)
    n_all = len(w)
    w = w.dropna()
    return w, n_all - len(w)


def anova_mean_squares(wide: pd.DataFrame) -> dict:
    """Two-way ANOVA (no interaction term, one value per cell) of a subjects x repetitions
    table: ``{"ms_rows", "ms_cols", "ms_error", "df_rows", "df_cols", "df_error", "n", "k"}``.

    :math:`SS_R = k\\sum_i(\\bar x_{i\\cdot} - \\bar x)^2`, :math:`SS_C = n\\sum_j(\\bar
    x_{\\cdot j} - \\bar x)^2`, :math:`SS_E = SS_T - SS_R - SS_C`, each divided by its df
    (n - 1, k - 1, (n - 1)(k - 1))."""
    x = np.asarray(wide, dtype=float)
    n, k = x.shape
    g = x.mean()
    ss_r = k * ((x.mean(axis=1) - g) ** 2).sum()
    ss_c = n * ((x.mean(axis=0) - g) ** 2).sum()
    ss_e = ((x - g) ** 2).sum() - ss_r - ss_c
    df_r, df_c, df_e = n - 1, k - 1, (n - 1) * (k - 1)
    return {
        "ms_rows": ss_r / df_r,
        "ms_cols": ss_c / df_c,
        "ms_error": ss_e / df_e,
        "df_rows": df_r,
        "df_cols": df_c,
        "df_error": df_e,
        "n": n,
        "k": k,
    }


def _intervals(ms: dict, icc: dict, ci_level: float) -> dict:
    """Confidence intervals of the three ICCs from the F distribution (McGraw & Wong 1996,
    cases 2A, 3 and 3k; Shrout & Fleiss 1979), at full precision (pingouin prints them
    rounded to two decimals)."""
    from scipy import stats as sst

    n, k = ms["n"], ms["k"]
    msr, msc, mse = ms["ms_rows"], ms["ms_cols"], ms["ms_error"]
    q = 1 - (1 - ci_level) / 2
    df_r, df_e = n - 1, (n - 1) * (k - 1)
    out = {}
    f0 = msr / mse
    fl = f0 / sst.f.ppf(q, df_r, df_e)
    fu = f0 * sst.f.ppf(q, df_e, df_r)
    out["ICC(3,1)"] = ((fl - 1) / (fl + k - 1), (fu - 1) / (fu + k - 1))
    out["ICC(3,k)"] = (1 - 1 / fl, 1 - 1 / fu)
    r = icc["ICC(2,1)"]
    fj = msc / mse
    a = k * r / (n * (1 - r))
    b = 1 + k * r * (n - 1) / (n * (1 - r))
    v = (a * fj + b) ** 2 / ((a * fj) ** 2 / (k - 1) + b**2 / df_e)
    fl2 = sst.f.ppf(q, df_r, v)
    fu2 = sst.f.ppf(q, v, df_r)
    c = k * msc + (k * n - k - n) * mse
    out["ICC(2,1)"] = (
        n * (msr - fl2 * mse) / (fl2 * c + n * msr),
        n * (fu2 * msr - mse) / (c + n * fu2 * msr),
    )
    return out


#: pingouin's names of the three forms: >= 0.6 (McGraw & Wong letters) and before
_PG_NAMES = {
    "ICC(2,1)": ("ICC(A,1)", "ICC2"),
    "ICC(3,1)": ("ICC(C,1)", "ICC3"),
    "ICC(3,k)": ("ICC(C,k)", "ICC3k"),
}


def reliability(
    data: pd.DataFrame,
    dv: str,
    subject: str = "subject",
    repetition: str = "repetition",
    ci_level: float = 0.95,
) -> dict:
    """Test-retest reliability of ``dv`` across the levels of ``repetition``.

    Returns ``{"icc": DataFrame (form, icc, ci_low, ci_high, F, df1, df2, p, label),
    "sem", "mdc95", "n", "k", "n_dropped", "mean_squares", "dv", "ci_level"}``. The ICCs, F
    and p are ``pingouin.intraclass_corr``'s; the intervals follow McGraw & Wong (1996) at
    full precision. Subjects lacking a repetition are dropped (listwise, counted in
    ``n_dropped``). Needs at least 2 complete subjects and 2 repetitions."""
    import pingouin as pg

    if not 0 < float(ci_level) < 1:
        raise InputError(f"ci_level must be in (0, 1), got {ci_level!r}", key="ci_level")
    w, dropped = _wide(data, dv, subject, repetition)
    n, k = w.shape
    if n < 2 or k < 2:
        raise InputError(
            f"reliability of {dv!r} needs at least 2 subjects with every "
            f"repetition and 2 repetitions; have {n} complete subjects, {k} "
            f"repetitions",
            key=repetition,
        )
    ms = anova_mean_squares(w)
    long = w.rename_axis(index="_s", columns="_r").stack().rename("_v").reset_index()
    long["_s"] = long["_s"].astype(str)
    long["_r"] = long["_r"].astype(str)
    res = pg.intraclass_corr(data=long, targets="_s", raters="_r", ratings="_v")
    res = res.set_index("Type")
    rows = {}
    for label, names in _PG_NAMES.items():
        r = res.loc[next(nm for nm in names if nm in res.index)]
        rows[label] = {
            "form": label,
            "icc": float(r["ICC"]),
            "F": float(r["F"]),
            "df1": float(r["df1"]),
            "df2": float(r["df2"]),
            "p": float(r["pval"]),
            "label": icc_label(float(r["ICC"])),
        }
    return _summary(rows, ms, n, k, dropped, dv, ci_level)


def reliabilities(
    data: pd.DataFrame,
    dvs,
    subject: str = "subject",
    repetition: str = "repetition",
    ci_level: float = 0.95,
) -> dict:
    """:func:`reliability` of each measure in ``dvs``: ``{dv: result}`` with the values
    :func:`reliability` gives, bit for bit, for every measure it accepts (a measure it
    refuses with an :class:`InputError` is left out).

    The measures whose complete subjects are the same share one pass: their ICCs, F and p
    are computed as ``pingouin.intraclass_corr`` computes them (its balanced two-way ANOVA:
    the data in its long order, subjects then repetitions sorted as text, the grand mean
    and total sum of squares as numpy sums, the subject and repetition means by one pandas
    group mean, the mean squares, ICC(A,1), ICC(C,1), ICC(C,k) and the F test), each
    operation applied to all the measures' columns at once, so that one pandas call serves
    every measure instead of one ``intraclass_corr`` call each. A measure with fewer than 5
    values or a non-finite one goes through :func:`reliability` itself (tests compare every
    value with pingouin's)."""
    from scipy.stats import f as f_dist

    if not 0 < float(ci_level) < 1:
        raise InputError(f"ci_level must be in (0, 1), got {ci_level!r}", key="ci_level")
    dvs = list(dict.fromkeys(dvs))
    if not dvs:
        return {}
    for c in (subject, repetition, *dvs):
        if c not in data.columns:
            raise InputError(
                f"column {c!r} not in data; columns are {', '.join(map(str, data.columns))}", key=c
            )
    means = data.groupby([subject, repetition], observed=True)[dvs].mean()
    out: dict = {}
    batches: dict = {}
    for dv in dvs:
        full = means[dv].unstack(repetition)
        w = full.dropna()
        n, k = w.shape
        x = w.to_numpy(dtype=float)
        if n < 2 or k < 2 or n * k < 5 or not np.isfinite(x).all():
            try:
                out[dv] = reliability(data, dv, subject, repetition, ci_level)
            except InputError:
                pass
            continue
        key = (tuple(w.index), tuple(w.columns))
        batches.setdefault(key, []).append((dv, w, len(full) - len(w)))
    for (rows, cols), items in batches.items():
        # pingouin's long order: repetitions (as text, sorted) outer, subjects (sorted) inner
        r_order = np.argsort(np.asarray([str(v) for v in rows]), kind="stable")
        c_order = np.argsort(np.asarray([str(v) for v in cols]), kind="stable")
        n, k = len(rows), len(cols)
        vals = np.stack([w.to_numpy(dtype=float)[r_order][:, c_order] for _, w, _ in items])
        long = np.ascontiguousarray(vals.transpose(0, 2, 1).reshape(len(items), n * k))
        subj = np.tile(np.arange(n), k)
        reps = np.repeat(np.arange(k), n)
        mu = long.sum(axis=1) / (n * k)
        ss_tot = ((long - mu[:, None]) ** 2).sum(axis=1)
        ss_resid = ((long - long) ** 2).sum(axis=1)  # one value per cell: its own mean
        frame = pd.DataFrame(long.T)
        ss = []
        for lab in (subj, reps):
            grp = frame.groupby(lab)
            gm = grp.mean().to_numpy()  # (levels, measures)
            cnt = grp.size().to_numpy()
            ss.append(np.ascontiguousarray(((gm - mu) ** 2 * cnt[:, None]).T).sum(axis=1))
        ss_int = ss_tot - (ss_resid + (ss[0] + ss[1]))
        msb = ss[0] / (n - 1)
        msj = ss[1] / (k - 1)
        mse = ss_int / ((n - 1) * (k - 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            icc2 = (msb - mse) / (msb + (k - 1) * mse + k * (msj - mse) / n)
            icc3 = (msb - mse) / (msb + (k - 1) * mse)
            icc3k = (msb - mse) / msb
            f2k = msb / mse
        df1, df2 = n - 1, (n - 1) * (k - 1)
        p2k = f_dist.sf(f2k, df1, df2)
        for j, (dv, w, dropped) in enumerate(items):
            forms = {"ICC(2,1)": icc2[j], "ICC(3,1)": icc3[j], "ICC(3,k)": icc3k[j]}
            out[dv] = _result(dv, w, dropped, forms, f2k[j], df1, df2, p2k[j], ci_level)
    return {dv: out[dv] for dv in dvs if dv in out}


def _result(dv, w, dropped, forms, F, df1, df2, p, ci_level) -> dict:
    """The result dict of :func:`reliability` from the ICCs and the F test."""
    n, k = w.shape
    ms = anova_mean_squares(w)
    rows = {
        label: {
            "form": label,
            "icc": float(v),
            "F": float(F),
            "df1": float(df1),
            "df2": float(df2),
            "p": float(p),
            "label": icc_label(float(v)),
        }
        for label, v in forms.items()
    }
    return _summary(rows, ms, n, k, dropped, dv, ci_level)


def reliability_tests(rel: dict, name: str, unit: str = "") -> list[TestResult]:
    """The ICCs of :func:`reliability` as :class:`TestResult` rows (F test of ICC = 0), each
    APA-formatted, e.g. ``ICC(2,1) = .82, 95% CI [.61, .93], F(11, 11) = 10.1, p < .001``."""
    out = []
    u = f" {unit}" if unit else ""
    for r in rel["icc"].itertuples():
        apa = (
            f"{r.form} = {format_number(r.icc, 2, False)}, "
            f"{round(rel['ci_level'] * 100):d}% CI "
            f"[{format_number(r.ci_low, 2, False)}, {format_number(r.ci_high, 2, False)}], "
            f"F({format_number(r.df1, 0)}, {format_number(r.df2, 0)}) = "
            f"{format_number(r.F)}, {format_p(r.p)}"
        )
        out.append(
            TestResult(
                name=f"{name}: {r.form}",
                test=f"intraclass correlation {r.form}",
                statistic=r.F,
                statistic_name="F",
                df=[r.df1, r.df2],
                p=r.p,
                n=rel["n"],
                effect_size=r.icc,
                effect_size_name=r.form,
                ci_low=r.ci_low,
                ci_high=r.ci_high,
                apa=apa,
                unit=f"subjects ({rel['n']}, {rel['k']} repetitions each)",
                note=(
                    f"unit of analysis: subject (N = {rel['n']}, k = {rel['k']} "
                    f"repetitions, {rel['n_dropped']} incomplete dropped); "
                    f"{r.label} (Koo & Li 2016); SEM = {rel['sem']:.4g}{u}, "
                    f"MDC95 = {rel['mdc95']:.4g}{u}"
                ),
            )
        )
    return out


def tost_paired_p(x, y, bound: float):
    """The p of ``pingouin.tost(x, y, bound, paired=True)``, without importing pingouin
    (about half a CPU second): the larger of the p of the one-sided paired t-tests of
    ``x + bound`` > ``y`` and ``x - bound`` < ``y`` (``scipy.stats.ttest_rel``, the calls
    pingouin's ``ttest`` makes, in its order), on the pairs without a missing value; a shifted
    series equal to ``y`` gives NaN, as in pingouin."""
    from scipy import stats as sst

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    up, down = x + bound, x - bound
    p_up = np.nan if np.array_equal(up, y) else sst.ttest_rel(up, y, alternative="greater").pvalue
    p_down = (
        np.nan if np.array_equal(down, y) else sst.ttest_rel(down, y, alternative="less").pvalue
    )
    return max(p_up, p_down)


def equivalence(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    margin: float,
    levels=None,
    alpha: float = 0.05,
    name: str | None = None,
) -> TestResult:
    """Paired two one-sided tests (TOST; ``pingouin.tost``'s p, :func:`tost_paired_p`) that
    two levels of ``within`` differ in ``dv`` by less than ``margin`` (in the unit of ``dv``).

    Each subject contributes one value per level (trials averaged); subjects missing a level
    are dropped. ``levels``: the two levels compared (default: the first two present). The
    p value is the larger of the two one-sided p; equivalence is declared when p < alpha.
    The effect size is the mean difference (B - A) with its (1 - 2 alpha) interval."""
    from scipy import stats as sst

    if not (np.isfinite(margin) and margin > 0):
        raise InputError(
            f"margin must be a positive number in the unit of {dv!r}, got {margin!r}", key="margin"
        )
    w, _ = _wide(data, dv, subject, within)
    lv = list(levels) if levels is not None else list(w.columns[:2])
    if len(lv) != 2 or any(v not in w.columns for v in lv):
        raise InputError(
            f"equivalence needs two levels of {within!r} present in the data; "
            f"got {lv!r} of {list(w.columns)}",
            key=within,
        )
    a, b = w[lv[0]].to_numpy(float), w[lv[1]].to_numpy(float)
    n = len(a)
    if n < 3:
        raise InputError(f"equivalence needs at least 3 complete subjects, have {n}", key=subject)
    p = float(tost_paired_p(b, a, float(margin)))
    d = b - a
    se = d.std(ddof=1) / math.sqrt(n)
    tq = sst.t.ppf(1 - alpha, n - 1)
    lo, hi = d.mean() - tq * se, d.mean() + tq * se
    verdict = "equivalent" if p < alpha else "not shown equivalent"
    lvl = round((1 - 2 * alpha) * 100)
    apa = (
        f"TOST: mean difference = {format_number(d.mean(), 3)}, {lvl}% CI "
        f"[{format_number(lo, 3)}, {format_number(hi, 3)}], margin ±{margin:g}, "
        f"t({n - 1}), {format_p(p)}: {verdict}"
    )
    return TestResult(
        name=name or f"{dv}: {lv[1]} vs {lv[0]} equivalent within ±{margin:g}",
        test="two one-sided tests (TOST, paired)",
        statistic=float(d.mean()),
        statistic_name="mean difference",
        df=float(n - 1),
        p=p,
        n=n,
        effect_size=float(d.mean()),
        effect_size_name="mean difference",
        ci_low=float(lo),
        ci_high=float(hi),
        ci_level=1 - 2 * alpha,
        apa=apa,
        unit=f"subjects ({n}, paired)",
        note=f"margin ±{margin:g} in the unit of {dv}; alpha = {alpha:g}; unit of analysis: "
        f"subject (N = {n}); {verdict}",
    )


def _summary(rows: dict, ms: dict, n, k, dropped, dv, ci_level) -> dict:
    """The result of :func:`reliability` from its ICC rows (form -> icc, F, df1, df2, p,
    label) and mean squares: each form's interval (McGraw & Wong), the SEM sqrt(MS_error) and
    MDC95 = 1.96 sqrt(2) SEM."""
    ci = _intervals(ms, {lb: v["icc"] for lb, v in rows.items()}, float(ci_level))
    for lb, (lo, hi) in ci.items():
        rows[lb]["ci_low"], rows[lb]["ci_high"] = float(lo), float(hi)
    cols = ["form", "icc", "ci_low", "ci_high", "F", "df1", "df2", "p", "label"]
    sem = math.sqrt(max(ms["ms_error"], 0.0))
    return {
        "icc": pd.DataFrame(list(rows.values()))[cols],
        "sem": sem,
        "mdc95": 1.96 * math.sqrt(2) * sem,
        "n": int(n),
        "k": int(k),
        "n_dropped": int(dropped),
        "mean_squares": ms,
        "dv": dv,
        "ci_level": float(ci_level),
    }
