"""The HTML report: content checked against the results it shows, escaping, determinism,
and rendering in headless Chromium (every figure loads, no console error)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pandas as pd
import pytest
from runner_fixtures import install, write_demo

from pipeline import run
from pipeline.report.html import format_df, format_number, format_p

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"

EVIL_TITLE = "<script>alert(1)</script> Demo"
EVIL_FACTOR = "<script>bad()</script>"


@pytest.fixture
def built(project, monkeypatch, tmp_path):
    write_demo(project, title=json.dumps(EVIL_TITLE))
    toml = project / "studies/demo/study.toml"
    toml.write_text(
        toml.read_text().replace(
            'factors = { viewing = ["EyesOpen", "EyesClosed"] }',
            f'factors = {{ viewing = ["EyesOpen", "EyesClosed"], {json.dumps(EVIL_FACTOR)} = '
            f'["<img src=x onerror=alert(2)>"] }}',
        )
    )
    install(monkeypatch, tmp_path)
    run.run_all(["demo"])
    return project


def test_number_formats():
    # APA 7 (section 6.36): p without leading zero, exact to three decimals, "< .001" below
    assert format_p(0.0234) == ".023" and format_p(0.0004) == "< .001" and format_p(1.0) == "> .999"
    assert format_p(None) == "–" and format_p(float("nan")) == "–"
    assert format_number(14.0) == "14" and format_number(2.345) == "2.35"
    assert format_number(0.12345) == "0.123" and format_number(123.45) == "123"
    assert format_df([2, 33.5]) == "2, 33.50" and format_df(None) == "–"


def test_report_shows_the_results(built):
    root = built
    rep = root / "reports/demo"
    html = (rep / "index.html").read_text()
    env = json.loads((root / "data/demo/results/demo_sway.json").read_text())
    # results.json collects the envelope unchanged
    coll = json.loads((rep / "results.json").read_text())
    assert coll["study"] == "demo" and coll["analyses"] == [env]
    # the tidy table CSV recomputes to the test in the envelope (scipy Wilcoxon signed-rank)
    from scipy import stats

    tidy = pd.read_csv(rep / "tables/demo_sway.csv", dtype={"subject": str})
    wide = tidy.pivot(index="subject", columns="condition", values="sway_path_mm")
    w = stats.wilcoxon(wide["EyesClosed"], wide["EyesOpen"])
    tests = pd.read_csv(rep / "tables/demo_sway_tests.csv")
    assert tests.loc[0, "statistic"] == pytest.approx(w.statistic)
    assert tests.loc[0, "p"] == pytest.approx(w.pvalue)
    assert tests.loc[0, "n"] == 3
    est = pd.read_csv(rep / "tables/demo_sway_estimates.csv")
    assert est.loc[0, "value"] == pytest.approx(tidy["sway_path_mm"].mean(), rel=1e-12)
    # APA text, p in APA form and N in the table, the figure and its caption (escaped)
    assert env["tests"][0]["apa"] in html
    assert f">{format_p(w.pvalue)}<" in html
    assert '<img src="figures/demo_sway_path.png"' in html
    assert "Sway path by &lt;i&gt;condition&lt;/i&gt;" in html
    # data quality: 3 subjects x 2 files x 200 rows (hand count of the fixture)
    m = re.search(r"samples read</th><td class=\"n\">(\d+)<", html)
    assert m and int(m.group(1)) == 1200
    dq = pd.read_csv(rep / "tables/data_quality.csv")
    assert len(dq) == 6 and dq["rows_kept"].sum() == 1200
    # provenance: the input hash of the analysis equals the file's sha256
    import hashlib

    sha = hashlib.sha256((root / "data/demo/ingested/samples.parquet").read_bytes()).hexdigest()
    assert sha in html
    top = (root / "reports/index.html").read_text()
    assert 'href="demo/index.html"' in top


def test_markup_in_names_is_text(built):
    for page in (built / "reports/demo/index.html", built / "reports/index.html"):
        html = page.read_text()
        assert "<script" not in html and "onerror=alert" not in html.replace(
            "onerror=alert(2)&gt;", ""
        )
        assert "&lt;script&gt;alert(1)&lt;/script&gt; Demo" in html
    html = (built / "reports/demo/index.html").read_text()
    assert "&lt;script&gt;bad()&lt;/script&gt;" in html
    assert "&lt;img src=x onerror=alert(2)&gt;" in html


def test_same_results_same_report_bytes(built):
    rep = built / "reports/demo"
    files = sorted(p for p in rep.rglob("*") if p.is_file())
    first = {p: p.read_bytes() for p in files}
    from pipeline.report.html import render_study

    render_study("demo")
    assert {p: p.read_bytes() for p in files} == first


# --------------------------------------------------------------------------- Chromium

CHECK_SCRIPT = """<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  window.__errors.push(String(e.message || (e.target && (e.target.src || e.target.href)) || 'error'));
}, true);
var __ce = console.error;
console.error = function () {
  window.__errors.push('console.error: ' + Array.prototype.join.call(arguments, ' '));
  __ce.apply(console, arguments);
};
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var r = {images: imgs.length,
           broken: imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                       .map(function (i) { return i.getAttribute('src'); }),
           errors: window.__errors, scripts: document.scripts.length,
           text: document.body.innerText};
  var pre = document.createElement('pre');
  pre.id = '__check';
  pre.textContent = JSON.stringify(r);
  document.body.appendChild(pre);
});
</script>"""

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-logging=stderr",
    "--v=0",
    "--virtual-time-budget=10000",
]


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed; .ci/run installs it (apt-get install chromium)")
        pytest.skip(
            "chromium not installed (apt-get install chromium); the report is not "
            "rendered in a browser"
        )
    return exe


def render_in_chromium(page: Path, screenshot: Path | None = None) -> tuple[dict, list[str]]:
    """Load ``page`` with a check script injected; return its record and console lines."""
    exe = chromium()
    html = page.read_text(encoding="utf-8")
    probe = page.with_name("_chromium_check.html")
    probe.write_text(html.replace("<head>", "<head>\n" + CHECK_SCRIPT, 1), encoding="utf-8")
    with tempfile.TemporaryDirectory() as ud:
        flags = CHROMIUM_FLAGS + [f"--user-data-dir={ud}"]
        r = subprocess.run(
            [exe, *flags, "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120
        )
        if screenshot is not None:
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            subprocess.run(
                [
                    exe,
                    *flags,
                    f"--screenshot={screenshot}",
                    "--window-size=1280,2400",
                    page.as_uri(),
                ],
                capture_output=True,
                text=True,
                timeout=120,
            )
    probe.unlink()
    m = re.search(r'<pre id="__check">(.*?)</pre>', r.stdout, re.S)
    assert m, f"the check script did not run; chromium said: {r.stderr[-2000:]}"
    import html as _html

    record = json.loads(_html.unescape(m.group(1)))
    console = [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]
    return record, console


def test_report_renders_in_chromium(built):
    page = built / "reports/demo/index.html"
    shot = ARTIFACTS / "report_demo.png"
    record, console = render_in_chromium(page, shot)
    assert record["images"] >= 1
    assert record["broken"] == [], f"figures that did not load: {record['broken']}"
    assert record["errors"] == [] and console == [], (record["errors"], console)
    # the only script on the page is the injected check: the title's <script> is text
    assert record["scripts"] == 1
    assert EVIL_TITLE in record["text"] and EVIL_FACTOR in record["text"]
    # a real PNG screenshot was kept
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_chromium_check_catches_a_broken_figure(built):
    """The check itself can fail: a missing figure is reported as broken."""
    (built / "reports/demo/figures/demo_sway_path.png").unlink()
    record, console = render_in_chromium(built / "reports/demo/index.html")
    assert record["broken"] == ["figures/demo_sway_path.png"]
    assert any("demo_sway_path.png" in e for e in record["errors"])


def test_repairs_counted_in_preprocessing_are_shown(built):
    from pipeline.report.html import render_study
    from pipeline.store import provenance, write_parquet

    pre = built / "data/demo/preprocessed"
    counts = {"spikes": 7, "samples_in": 1200}
    write_parquet(pd.DataFrame({"t_s": [0.0]}), pre / "eye.parquet", provenance(counts=counts))
    write_parquet(pd.DataFrame({"t_s": [0.0]}), pre / "trials.parquet", provenance(counts=counts))
    html = render_study("demo").read_text()
    assert re.search(r"eye: spikes</th><td class=\"n\">7<", html)
    assert "trials: spikes" not in html  # the same counts are shown once


def test_thesis_replications_are_shown_apart_with_unit_and_n(built):
    from pipeline.report.html import render_study

    p = built / "data/demo/results/demo_sway.json"
    env = json.loads(p.read_text())
    env["tests"][0]["unit"] = "subject means (3 subjects x 2 condition levels)"
    env["tests"].append(
        {
            **env["tests"][0],
            "name": "REPLICATED-AS-IN-THESIS",
            "role": "replication",
            "test": "Kruskal-Wallis",
            "apa": "H(1, N = 6) = 1.23, p = .267",
            "unit": "observations treated as independent (6 in 2 groups)",
            "n": 6,
        }
    )
    p.write_text(json.dumps(env))
    html = render_study("demo").read_text()
    head, _, rest = html.partition('<h2 id="replication">')
    assert rest, "no replication section"
    # the replication appears once, in its own section; the primary test stays in its analysis
    assert "REPLICATED-AS-IN-THESIS" not in head and rest.count("REPLICATED-AS-IN-THESIS") == 1
    assert "observations treated as independent (6 in 2 groups)" in rest
    assert "Unit: subject means (3 subjects x 2 condition levels); N = 3." in head


def test_same_table_links_one_csv_only_for_identical_content():
    """The report writes one CSV for a tidy table that is the per-trial table with its
    columns reordered, and two when a single value, a row or a column differs."""
    import numpy as np
    import pandas as pd

    from pipeline.report.html import same_table

    a = pd.DataFrame({"trial": ["t1", "t2"], "x": [1.0, np.nan], "n": [3, 4]})
    b = a[["n", "trial", "x"]].copy()
    assert same_table(a, b)
    c = b.copy()
    c.loc[1, "x"] = 0.5
    assert not same_table(a, c)
    assert not same_table(a, b.iloc[:1])
    assert not same_table(a, b.assign(extra=1))
    assert not same_table(a, b.astype({"n": float}))


def test_templates_are_compiled_once_per_process():
    """The second report of a process reuses the compiled template (the same object), and it
    renders the same text as a template compiled afresh in a new environment."""
    import jinja2

    from pipeline.report import html

    first = html._env().get_template("index.html")
    assert html._env().get_template("index.html") is first
    fresh = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(html.TEMPLATES)),
        autoescape=True,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    ).get_template("index.html")
    assert first.render(studies=[], version="0") == fresh.render(studies=[], version="0")
