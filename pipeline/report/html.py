"""HTML reports: ``reports/<study>/index.html`` per study and ``reports/index.html``.

The pages are rendered from ``pipeline/report/templates/`` with Jinja2, autoescaping on, so a
title, factor name or caption containing markup appears as text. They need nothing but the
files beside them (CSS inline, no scripts, figures embedded by relative path), so a report
folder opens offline and can be zipped and handed in. Nothing time-dependent is written: the
same results give the same bytes.

A study report shows

- the fidelity table: each claim of the thesis the study declares (``[[report.fidelity]]``,
  :mod:`pipeline.report.fidelity`), the thesis's value, the value computed here, and whether
  it lies within the thesis's tolerance (also ``tables/fidelity.csv``),
- the study design (title, source, subjects, factors and levels, tracker, frames, simulation seed),
- data quality from ``trials.parquet`` (files, samples read, kept, dropped, flagged) and the
  repairs counted by preprocessing,
- each analysis of the study: its figures with captions, its tests as APA text and as a table
  (statistic, df, p, effect size with CI, N), its named estimates, links to its CSV tables, and
  its provenance (inputs and hashes, parameters, seed, package version),
- the stage manifests (code version of each stage).

``reports/<study>/results.json`` collects every analysis envelope of the study as
``{"study", "title", "version", "analyses": [envelope, ...], "failed": {stage: message}}``
(``data_schema/results.schema.json``), with ``"fidelity": [row, ...]`` when the study declares
claims.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

from .. import __version__, paths
from ..stats.apa import _finite, format_cell, format_ci, format_df, format_p_value
from ..store import atomic_write_text, read_parquet, read_provenance, write_json
from ..study import Study, load_study
from .fidelity import FIDELITY_COLUMNS, study_fidelity
from .fidelity import summary as fidelity_summary
from .tables import GZIP_OVER_BYTES, estimates_frame, save_table, tests_frame

__all__ = ["render_study", "render_index", "format_number", "format_p", "format_df"]

TEMPLATES = Path(__file__).resolve().parent / "templates"

#: trials.parquet count columns shown under data quality: column -> label
COUNT_COLUMNS = {
    "rows_read": "samples read",
    "rows_kept": "samples kept",
    "dropouts": "dropped (missing or all-zero rows)",
    "partial": "kept, flagged partial (some values missing)",
    "duplicate_timestamps": "flagged: duplicate timestamp",
    "nonmonotonic_timestamps": "flagged: timestamp earlier than previous",
    "out_of_range": "flagged: out of range",
    "truncated": "files whose cut last line was dropped",
}


# --------------------------------------------------------------------------- formatting
# every number rule lives in pipeline.stats.apa; the report only picks the cell forms


def format_number(x, digits: int = 3) -> str:
    """A table cell: integers whole, else ``digits`` significant digits, ``–`` when missing."""
    return format_cell(x, digits)


def format_p(p) -> str:
    """A p cell: ``.043``, ``< .001``, ``> .999`` (:func:`pipeline.stats.apa.format_p_value`)."""
    return format_p_value(p)


def format_test_ci(t: dict) -> str:
    """The CI of a test dict, ``95% CI [.31, .80]`` or stated degenerate."""
    return format_ci(t.get("ci_low"), t.get("ci_high"), t.get("ci_level") or 0.95)


@cache
def _env():
    """The templates' environment, one per process: each template is compiled once (a
    compile is about 0.3 s), not once per report; Jinja reloads a template whose file
    changed."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        autoescape=True,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters.update(
        num=format_number,
        pval=format_p,
        dfmt=format_df,
        ci=format_test_ci,
        pretty=lambda o: json.dumps(o, indent=2, sort_keys=True, ensure_ascii=False, default=str),
    )
    return env


# --------------------------------------------------------------------------- content


def _table(path: Path):
    """A Parquet table for the report, without the provenance that :func:`read_parquet` puts
    in ``attrs``: pandas deep-copies ``attrs`` into every frame derived from it (each
    selection, ``fillna``, group), and the provenance of an ingested table lists every raw
    file; the report reads the provenance with :func:`read_provenance` where it prints it."""
    df = read_parquet(path)
    df.attrs = {}
    return df


def data_quality(st: Study) -> dict:
    """Counts from ``trials.parquet`` and the preprocessing provenance, for the report."""
    p = paths.ingested_dir(st.name) / "trials.parquet"
    if not p.exists():
        return {"available": False}
    trials = _table(p)
    totals = [("raw files", len(trials))]
    for c, label in COUNT_COLUMNS.items():
        if c in trials.columns:
            totals.append((label, int(trials[c].fillna(0).sum())))
    per_subject = []
    if "subject" in trials.columns and trials["subject"].astype(str).str.len().gt(0).any():
        cols = [c for c in COUNT_COLUMNS if c in trials.columns]
        g = trials.groupby("subject", sort=True, observed=True)
        for subj, d in g:
            row = {"subject": str(subj), "files": len(d)}
            row.update({c: int(d[c].fillna(0).sum()) for c in cols})
            per_subject.append(row)
    rates = []
    for c, label in (
        ("nominal_rate_hz", "nominal sampling rate (Hz)"),
        ("effective_rate_hz", "effective sampling rate (Hz)"),
    ):
        if c in trials.columns and trials[c].notna().any():
            rates.append((label, round(float(trials[c].median()), 3)))
    keep = [
        c
        for c in [
            "subject",
            "session",
            "trial",
            *st.factors,
            "source",
            "sha256",
            "nominal_rate_hz",
            "effective_rate_hz",
            *COUNT_COLUMNS,
        ]
        if c in trials.columns
    ]
    table = save_table(trials[keep], st.name, "data_quality")
    repaired, seen, warnings = [], [], []
    pre = paths.preprocessed_dir(st.name)
    for f in sorted(pre.glob("*.parquet")) if pre.is_dir() else []:
        prov = read_provenance(f)
        warnings += [w for w in prov.get("warnings") or [] if w not in warnings]
        counts = prov.get("counts") or {}
        if not isinstance(counts, dict) or counts in seen:  # one table per set of counts
            continue
        seen.append(counts)
        for k, v in sorted(counts.items()):
            if _finite(v):
                repaired.append((f"{f.stem}: {k.replace('_', ' ')}", v))
    return {
        "available": True,
        "totals": totals,
        "per_subject": per_subject,
        "count_columns": [c for c in COUNT_COLUMNS if c in trials.columns],
        "count_labels": COUNT_COLUMNS,
        "rates": rates,
        "repaired": repaired,
        "warnings": warnings,
        "table": table,
    }


def figure_caption(study: str, rel_path: str) -> str:
    """Caption stored by :func:`pipeline.report.style.save_figure` ('' if none); read here
    without importing matplotlib."""
    p = paths.reports_dir(study) / Path(rel_path).with_suffix(".json")
    try:
        with open(p, encoding="utf-8") as f:
            return str(json.load(f).get("caption", ""))
    except (OSError, ValueError):
        return ""


def _figures(st: Study, env: dict) -> list[dict]:
    """Figures of an envelope grouped by stem: png shown, svg linked, caption from style."""
    by_stem: dict[str, dict] = {}
    for rel in env.get("figures", []):
        stem = rel.rsplit(".", 1)[0]
        f = by_stem.setdefault(stem, {"stem": stem, "png": None, "svg": None, "other": []})
        ext = rel.rsplit(".", 1)[-1].lower()
        if ext in ("png", "svg"):
            f[ext] = rel
        else:
            f["other"].append(rel)
    out = []
    for f in by_stem.values():
        img = f["png"] or f["svg"]
        f["img"] = img
        f["exists"] = bool(img) and (paths.reports_dir(st.name) / img).exists()
        f["caption"] = figure_caption(st.name, img) if img else ""
        out.append(f)
    return out


def _analysis_section(st: Study, spec: dict, failures: dict) -> dict:
    name = spec["name"]
    sec = {
        "name": name,
        "params": spec,
        "failure": failures.get(f"analysis:{name}"),
        "envelope": None,
        "figures": [],
        "tables": {},
    }
    jp = paths.results_dir(st.name) / f"{name}.json"
    if not jp.exists():
        return sec
    with open(jp, encoding="utf-8") as f:
        env = json.load(f)
    sec["envelope"] = env
    sec["figures"] = _figures(st, env)
    # the inference and its checks here; the thesis's independent-trial analyses apart
    sec["tests"] = [t for t in env.get("tests", []) if t.get("role") != "replication"]
    sec["replications"] = [t for t in env.get("tests", []) if t.get("role") == "replication"]
    pq_path = paths.results_dir(st.name) / f"{name}.parquet"
    pt_path = paths.results_dir(st.name) / f"{name}.trials.parquet"
    df = _table(pq_path) if pq_path.exists() else None
    pt = _table(pt_path) if pt_path.exists() else None
    if df is not None:
        sec["rows"] = len(df)
    if df is not None and pt is not None and same_table(df, pt):
        # one CSV, linked twice: the tidy table is the per-trial table, columns reordered
        rel = save_table(pt, st.name, f"{name}_trials")
        for old in (f"{name}.csv", f"{name}.csv.gz"):  # a copy an earlier report wrote
            if (paths.tables_dir(st.name) / old).is_file():
                (paths.tables_dir(st.name) / old).unlink()
        sec["tables"]["tidy table (the per-trial table)"] = rel
        sec["tables"]["per trial"] = rel
    else:
        if df is not None:
            sec["tables"]["tidy table"] = save_table(df, st.name, name)
        if pt is not None:
            sec["tables"]["per trial"] = save_table(pt, st.name, f"{name}_trials")
    if pt is not None:
        sec["per_trial"] = per_trial_html(pt)
    if env.get("tests"):
        sec["tables"]["tests"] = save_table(tests_frame(env["tests"]), st.name, f"{name}_tests")
    if env.get("estimates"):
        sec["tables"]["estimates"] = save_table(
            estimates_frame(env["estimates"]), st.name, f"{name}_estimates"
        )
    return sec


def same_table(a, b) -> bool:
    """Whether two frames hold the same columns (in any order) and the same rows, value for
    value (NaN equal to NaN): then the report writes one CSV for both."""
    if len(a) != len(b) or set(a.columns) != set(b.columns) or len(a.columns) != len(b.columns):
        return False
    a = a.reset_index(drop=True)
    b = b[list(a.columns)].reset_index(drop=True)
    return all(a[c].dtype == b[c].dtype for c in a.columns) and a.equals(b)


def per_trial_html(df, max_rows: int = 100) -> dict:
    """The per-trial table for the report: column names, formatted rows (the first
    ``max_rows``, a preview: the CSV linked beside it has them all, and the page says how many
    rows it leaves out)."""
    cols = [str(c) for c in df.columns]
    rows = []
    for r in df.head(max_rows).itertuples(index=False):
        vals = [v.item() if hasattr(v, "item") else v for v in r]
        rows.append(
            [
                format_number(v)
                if isinstance(v, (int, float)) and not isinstance(v, bool)
                else str(v)
                for v in vals
            ]
        )
    return {"columns": cols, "rows": rows, "omitted": max(0, len(df) - max_rows)}


def _manifests(st: Study) -> list[dict]:
    out = []
    d = paths.data_dir(st.name) / "manifests"
    for p in sorted(d.glob("*.json")) if d.is_dir() else []:
        try:
            with open(p, encoding="utf-8") as f:
                m = json.load(f)
        except (OSError, ValueError):
            continue
        if m.get("stage") == "report":
            continue
        out.append(
            {
                "stage": m.get("stage", p.stem),
                "code_version": m.get("code_version", ""),
                "version": m.get("version", ""),
                "inputs": len(m.get("inputs") or {}),
            }
        )
    return out


def render_study(study: Study | str, failures: dict | None = None) -> Path:
    """Write ``reports/<study>/index.html``, ``results.json`` and ``tables/*.csv`` (a table
    over :data:`~pipeline.report.tables.GZIP_OVER_BYTES` as ``.csv.gz``, and the page says so).

    Parameters
    ----------
    study : Study or str
    failures : dict, optional
        Stage name -> error message of stages that failed in this run (shown in the report).

    Returns
    -------
    Path of the study's index.html.
    """
    import pandas as pd

    st = study if isinstance(study, Study) else load_study(study)
    failures = dict(failures or {})
    sections = [_analysis_section(st, a, failures) for a in st.analyses]
    envelopes = [s["envelope"] for s in sections if s["envelope"] is not None]
    fidelity = study_fidelity(st, failures)
    out = paths.reports_dir(st.name)
    collected = {
        "study": st.name,
        "title": st.config["study"].get("title", st.name),
        "version": __version__,
        "analyses": envelopes,
        "failed": failures,
    }
    fidelity_table = None
    if fidelity:
        collected["fidelity"] = fidelity
        fidelity_table = save_table(
            pd.DataFrame(fidelity, columns=FIDELITY_COLUMNS), st.name, "fidelity"
        )
    else:  # claims since removed
        for old in ("fidelity.csv", "fidelity.csv.gz"):
            if (paths.tables_dir(st.name) / old).is_file():
                (paths.tables_dir(st.name) / old).unlink()
    write_json(out / "results.json", collected)
    ctx = {
        "st": st,
        "cfg": st.config,
        "meta": st.config["study"],
        "title": st.config["study"].get("title") or st.name,
        "design": st.design,
        "factors": st.factors,
        "subjects": st.subjects,
        "tracker": st.tracker,
        "simulate": st.config.get("simulate"),
        "quality": data_quality(st),
        "sections": sections,
        "fidelity": fidelity,
        "fidelity_table": fidelity_table,
        "fidelity_summary": fidelity_summary(fidelity),
        "gzip_over_kib": GZIP_OVER_BYTES // 1024,
        "failures": failures,
        "stage_failures": {k: v for k, v in failures.items() if not k.startswith("analysis:")},
        "manifests": _manifests(st),
        "version": __version__,
        "replications": [(s["name"], s["replications"]) for s in sections if s.get("replications")],
    }
    quality = ctx["quality"]
    linked = [quality.get("table"), fidelity_table] + [
        rel for s in sections for rel in s["tables"].values()
    ]
    ctx["gz_tables"] = sorted({r for r in linked if r and r.endswith(".csv.gz")})
    html = _env().get_template("study.html").render(**ctx)
    atomic_write_text(out / "index.html", html)
    return out / "index.html"


def render_index() -> Path:
    """Write ``reports/index.html`` linking every study under studies/ (template excluded)."""
    from ..study import all_studies

    rows = []
    for n in all_studies():
        row = {
            "name": n,
            "title": n,
            "source": "",
            "built": False,
            "error": None,
            "analyses": 0,
            "failed": 0,
        }
        try:
            st = load_study(n)
            row["title"] = st.config["study"].get("title") or n
            row["source"] = st.config["study"].get("source", "")
            row["analyses"] = len(st.analyses)
        except Exception as e:  # an invalid study is listed with its problem
            row["error"] = str(e)
        rj = paths.reports_dir(n) / "results.json"
        if (paths.reports_dir(n) / "index.html").exists() and rj.exists():
            row["built"] = True
            try:
                with open(rj, encoding="utf-8") as f:
                    row["failed"] = len(json.load(f).get("failed") or {})
            except (OSError, ValueError):
                pass
        rows.append(row)
    html = _env().get_template("index.html").render(studies=rows, version=__version__)
    p = paths.reports_dir() / "index.html"
    atomic_write_text(p, html)
    return p
