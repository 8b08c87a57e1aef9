"""Which test a design allows: the one place that picks a test from the shape of the data.

An analysis hands over a tidy frame (one row per trial), the measure, the factor whose levels
it compares and the columns naming the subject and, where there are any, the between-subjects
factors. :func:`design_of` says what the data are (a single trial, one subject with repeated
trials, many subjects with the factor within or between subjects, or mixed), and
:func:`compare` runs the tests that design allows:

=====================  ======================  ===============================================
design                 unit of analysis        test of the factor's levels
=====================  ======================  ===============================================
single trial           -                       none (descriptives only)
single subject         trials                  Mann-Whitney U (2 levels) or Kruskal-Wallis
                                               with Holm-adjusted Mann-Whitney pairs, over the
                                               trials of the one subject: single-subject
                                               inference (it generalises to no population)
within subjects        subjects                Wilcoxon signed-rank (2 levels) or Friedman
                                               with Holm-adjusted Wilcoxon pairs on the
                                               subject means per level
between subjects       subjects                Mann-Whitney U (2 groups) or Kruskal-Wallis with
                                               Holm-adjusted Mann-Whitney pairs on the subject
                                               means
=====================  ======================  ===============================================

Repetitions of one unit in one cell are averaged before any test, so every unit contributes
one value per level; a factor is *within* when some subject was measured at two of its
levels and *between* when every subject has one level. When a design cannot be tested (one
trial per level of a single subject, fewer than two complete subjects) :func:`compare` returns
no test and the reason, which the analysis writes into its results as not applicable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from .groups import _check, _ss, compare_within, kruskal, pairwise_nonparametric, pairwise_to_tests

__all__ = ["Design", "Comparison", "design_of", "unit_means", "compare", "factor_role", "describe"]

SINGLE_TRIAL = "single trial"
SINGLE_SUBJECT = "single subject"
WITHIN = "within subjects"
BETWEEN = "between subjects"
MIXED = "mixed"


@dataclass
class Design:
    """The shape of a tidy frame: what its rows can support."""

    kind: str  #: single trial | single subject | within subjects | ...
    unit: str  #: "subject" or "trial": what a test counts as independent
    n_subjects: int
    n_trials: int
    within: list = field(default_factory=list)  #: factors varied within subjects
    between: list = field(default_factory=list)  #: factors varied between subjects

    @property
    def n_units(self) -> int:
        return self.n_trials if self.unit == "trial" else self.n_subjects

    def label(self) -> str:
        """One sentence for a report."""
        if self.kind == SINGLE_TRIAL:
            return "one trial: descriptive measures only, no test"
        if self.kind == SINGLE_SUBJECT:
            return (
                f"one subject, {self.n_trials} trials: the trials are the units "
                f"(single-subject inference)"
            )
        parts = [f"{self.n_subjects} subjects ({self.n_trials} trials) are the units"]
        if self.within:
            parts.append(f"within: {', '.join(self.within)}")
        if self.between:
            parts.append(f"between: {', '.join(self.between)}")
        return f"{self.kind}; " + "; ".join(parts)

    def as_dict(self) -> dict:
        return {
            "kind": self.kind,
            "unit": self.unit,
            "n_units": self.n_units,
            "n_subjects": self.n_subjects,
            "n_trials": self.n_trials,
            "within": list(self.within),
            "between": list(self.between),
            "label": self.label(),
        }


@dataclass
class Comparison:
    """What :func:`compare` ran: its tests, the design and, when nothing could run, why."""

    tests: list
    design: Design
    factor: str
    role: str  #: "within", "between", "trials" or "" (not tested)
    reason: str | None = None  #: why no test ran (None when tests ran)


def _present(data: pd.DataFrame, col) -> bool:
    return col is not None and col in data.columns


def _levels_per_subject(data: pd.DataFrame, factor: str, subject: str) -> pd.Series:
    return data.groupby(subject, observed=True)[factor].nunique()


def factor_role(data: pd.DataFrame, factor: str, subject: str = "subject") -> str:
    """``"within"`` when some subject was measured at two or more levels of ``factor``,
    ``"between"`` when every subject has one level and the factor has two or more,
    ``"constant"`` when the factor has one level (or is absent)."""
    if not _present(data, factor) or data[factor].nunique() < 2:
        return "constant"
    if not _present(data, subject) or data[subject].nunique() < 2:
        return "within"
    return "within" if (_levels_per_subject(data, factor, subject) > 1).any() else "between"


def design_of(
    data: pd.DataFrame, subject: str = "subject", factors=(), trial: str = "trial"
) -> Design:
    """The design of a tidy frame of trials: its kind, unit of analysis and factor roles.

    ``factors`` are the design factors the analysis knows of; those with one level are left
    out. Rows are trials (``trial`` column) or, without it, one row per trial.
    """
    n_trials = int(data[trial].nunique()) if _present(data, trial) else int(len(data))
    n_sub = int(data[subject].nunique()) if _present(data, subject) else 1
    roles = {f: factor_role(data, f, subject) for f in factors if _present(data, f)}
    within = [f for f, r in roles.items() if r == "within"]
    between = [f for f, r in roles.items() if r == "between"]
    if n_trials <= 1:
        kind, unit = SINGLE_TRIAL, "trial"
    elif n_sub <= 1:
        kind, unit = SINGLE_SUBJECT, "trial"
    elif within and between:
        kind, unit = MIXED, "subject"
    elif between:
        kind, unit = BETWEEN, "subject"
    else:
        kind, unit = WITHIN, "subject"
    return Design(kind, unit, n_sub, n_trials, within, between)


def unit_means(data: pd.DataFrame, dv: str, unit: str, factors) -> pd.DataFrame:
    """Mean ``dv`` per unit and cell of ``factors`` (repetitions averaged), tidy."""
    keys = [unit, *[f for f in factors if f != unit]]
    return data.groupby(keys, observed=True, sort=False)[dv].mean().reset_index()


def _label(t, unit_text: str, note: str):
    t.unit = unit_text
    t.note = f"{note}; {t.note}" if t.note else note
    return t


def _independent(
    data, dv, factor, units, n_boot, seed, name, unit_text, note, posthoc=True
) -> list:
    """Mann-Whitney (2 groups) or Kruskal-Wallis plus Holm pairs (``posthoc``), one value per
    unit."""
    k = data[factor].nunique()
    s1, s2 = _ss(seed).spawn(2)
    tests = []
    if k >= 3:
        tests.append(kruskal(data, dv, factor, n_boot=n_boot, seed=s1, name=f"{name} ({units})"))
        if not posthoc:
            return [_label(t, unit_text, note) for t in tests]
    pw = pairwise_nonparametric(
        data, dv, between=factor, n_boot=n_boot, seed=s2, padjust="holm" if k >= 3 else "none"
    )
    for t in pairwise_to_tests(pw, dv, factor):
        if k < 3:
            t.name = f"{name} ({units})"
        tests.append(t)
    return [_label(t, unit_text, note) for t in tests]


def compare(
    data: pd.DataFrame,
    dv: str,
    factor: str,
    *,
    subject: str = "subject",
    between=(),
    trial: str = "trial",
    n_boot: int = 2000,
    seed=0,
    name: str | None = None,
    posthoc: bool = True,
) -> Comparison:
    """Test ``dv`` across the levels of ``factor`` as the design of ``data`` allows.

    Parameters
    ----------
    data : DataFrame
        Tidy, one row per trial, with ``subject``, ``factor`` and ``dv`` columns.
    between : sequence of str
        The study's between-subjects factors (so that a mixed design is named as such).
    posthoc : bool
        False: with three or more levels only the omnibus test (its value does not change:
        the pairs draw from their own seed).

    Returns
    -------
    Comparison
        ``tests`` (each :class:`~pipeline.results.TestResult` names its unit and N in
        ``unit``), the :class:`Design` and, when no test could run, ``reason``.

    Notes
    -----
    See the module docstring for the test of each design; every test is on one value per
    unit and level (the mean of the unit's repetitions in that cell).
    """
    _check(data, dv, factor)
    d = data.dropna(subset=[dv]).copy()
    design = design_of(d, subject, [factor, *[b for b in between if b != factor]], trial)
    name = name or f"{dv} across {factor}"
    levels = d[factor].nunique() if len(d) else 0

    def none(reason: str) -> Comparison:
        return Comparison([], design, factor, "", reason)

    if design.kind == SINGLE_TRIAL:
        return none("one trial: descriptive measures only")
    if levels < 2:
        return none(
            f"{factor!r} has one level here ({', '.join(map(str, d[factor].unique()))})"
            if levels
            else f"no values of {dv}"
        )
    seed = _ss(seed)
    if design.kind == SINGLE_SUBJECT:
        unit_col = trial if _present(d, trial) else None
        m = unit_means(d, dv, unit_col, [factor]) if unit_col else d[[factor, dv]]
        per = m.groupby(factor, observed=True)[dv].size()
        if (per < 2).any():
            return none(
                f"one subject with {int(per.min())} trial(s) at a level of {factor!r}: "
                f"a test needs >= 2 trials per level; descriptive only"
            )
        n = int(len(m))
        tests = _independent(
            m,
            dv,
            factor,
            "single-subject inference, trials as units",
            n_boot,
            seed,
            name,
            f"trials of one subject (N = {n})",
            f"single-subject inference: the {n} trials of one subject are "
            f"the units; it does not generalise to a population",
            posthoc,
        )
        return Comparison(tests, design, factor, "trials")
    role = factor_role(d, factor, subject)
    if role == "between":
        m = unit_means(d, dv, subject, [factor])
        groups = m.groupby(factor, observed=True)[dv].size()
        if (groups < 2).any() or len(groups) < 2:
            return none(
                f"between-subjects {factor!r} needs >= 2 subjects in each of >= 2 "
                f"groups; got {', '.join(f'{k}: {v}' for k, v in groups.items())}"
            )
        n = int(len(m))
        tests = _independent(
            m,
            dv,
            factor,
            "between subjects, subject means",
            n_boot,
            seed,
            name,
            f"subjects (N = {n})",
            f"between subjects: one mean per subject (repetitions averaged), N = {n}",
            posthoc,
        )
        return Comparison(tests, design, factor, "between")
    m = unit_means(d, dv, subject, [factor])
    w = m.pivot_table(index=subject, columns=factor, values=dv, observed=True)
    n = int(w.dropna().shape[0])
    if n < 2:
        return none(
            f"within-subjects {factor!r} needs >= 2 subjects measured at every level; got {n}"
        )
    note = (
        f"within subjects: one mean per subject and level (repetitions averaged), "
        f"N = {n} complete subjects"
    )
    tests = compare_within(
        m,
        dv,
        factor,
        subject,
        n_boot=n_boot,
        seed=seed,
        name=f"{name} (within subjects)",
        posthoc=posthoc,
    )
    return Comparison(
        [_label(t, f"subjects (N = {n})", note) for t in tests], design, factor, "within"
    )


def describe(data: pd.DataFrame, dv: str, by, unit: str | None = None) -> pd.DataFrame:
    """Mean, SD, median, min, max and N of ``dv`` per cell of ``by`` (after averaging per
    ``unit`` when given): the descriptive table every design gets."""
    by = [b for b in ([by] if isinstance(by, str) else list(by)) if b in data.columns]
    d = unit_means(data, dv, unit, by) if unit and unit in data.columns else data
    if not by:
        d = d.assign(_all="all")
        by = ["_all"]
    g = d.groupby(by, observed=True, sort=False)[dv]
    out = g.agg(["mean", "std", "median", "min", "max", "size"]).reset_index()
    out = out.rename(columns={"std": "sd", "size": "n"})
    out["measure"] = dv
    return out.drop(columns=["_all"], errors="ignore")
