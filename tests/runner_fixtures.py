"""A tiny study for the runner and report tests: CSV logs of two subjects x two conditions,
read by a minimal CSV reader (patched in, so these tests do not depend on any one tracker
format) and one small analysis registered for the duration of a test."""

from __future__ import annotations

import sys
import textwrap
import types

import numpy as np
import pandas as pd

STUDY_TOML = """\
[study]
name = "{name}"
title = {title}
source = "test fixture"

[design]
subjects = ["01", "02", "03"]
factors = {{ {factor} = ["EyesOpen", "EyesClosed"] }}

[tracker]
format = "table"
files = "raw/sub-{{subject}}/{{{factor}}}.csv"
position_unit = "m"

[[analysis]]
name = "demo_sway"
scale = 1.0
"""


def write_demo(root, title='"Demo study"', factor="viewing", seed=5, name="demo"):
    """studies/<name> with 3 subjects x 2 conditions of 200 samples each."""
    st = root / "studies" / name
    st.mkdir(parents=True, exist_ok=True)
    (st / "study.toml").write_text(STUDY_TOML.format(title=title, factor=factor, name=name))
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    for s in ["01", "02", "03"]:
        d = st / "raw" / f"sub-{s}"
        d.mkdir(parents=True, exist_ok=True)
        for i, c in enumerate(["EyesOpen", "EyesClosed"]):
            n = 200
            t = np.arange(n) / 50.0
            xy = np.cumsum(rng.normal(scale=0.001 * (1 + i), size=(n, 2)), axis=0)
            pd.DataFrame({"t": t, "x": xy[:, 0], "y": xy[:, 1]}).to_csv(d / f"{c}.csv", index=False)
    return st


def fake_read(path, format=None, **options):
    """Minimal CSV reader: t, x, y columns -> build_samples (planar position)."""
    from pipeline.ingest.recording import build_samples

    df = pd.read_csv(path)
    return build_samples(
        path,
        df["t"].to_numpy(),
        {"cop": {"position": df[["x", "y"]].to_numpy(), "quaternion": None}},
        reader="table",
        position_unit=options.get("position_unit", "m"),
        axes="RA",
    )


ANALYSIS_SRC = textwrap.dedent('''
    """Sway path per trial, and a Wilcoxon signed-rank test of the two conditions."""
    import numpy as np
    import pandas as pd
    from pipeline.contract import Param
    NAME = "demo_sway"
    INPUTS = ["ingested"]
    PARAMETERS = (Param("scale", float, 1.0, "multiplies every sway path"),)

    def run(study, params, inputs):
        from scipy import stats
        from pipeline import paths
        from pipeline.store import read_parquet, sha256_file
        from pipeline.results import AnalysisResult, TestResult
        from pipeline.report.style import new_figure, save_figure, axis_label
        ing = paths.ingested_dir(study.name)
        s = inputs.table("ingested/samples.parquet")
        tr = inputs.table("ingested/trials.parquet")
        fac = list(study.factors)[0]
        rows = []
        for trial, d in s.groupby("trial", observed=True):
            xy = d[["x_m", "y_m"]].to_numpy()
            path_mm = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)) * 1000 * params["scale"])
            info = tr.set_index("trial").loc[str(trial)]
            rows.append({"subject": info["subject"], "condition": info[fac], "sway_path_mm": path_mm})
        table = pd.DataFrame(rows).sort_values(["subject", "condition"]).reset_index(drop=True)
        wide = table.pivot(index="subject", columns="condition", values="sway_path_mm")
        w = stats.wilcoxon(wide["EyesClosed"], wide["EyesOpen"])
        test = TestResult(name="EyesClosed vs EyesOpen <b>", test="Wilcoxon signed-rank",
                          statistic=float(w.statistic), p=float(w.pvalue), n=len(wide),
                          apa=f"W = {w.statistic:.1f}, p = {w.pvalue:.3f}", statistic_name="W",
                          effect_size=0.5, effect_size_name="r", ci_low=0.1, ci_high=0.9)
        fig, ax = new_figure()
        ax.bar(list(wide.columns), wide.mean().to_numpy())
        ax.set_ylabel(axis_label("Sway path", "mm"))
        figs = save_figure(fig, study.name, "demo_sway_path", caption="Sway path by <i>condition</i>")
        return AnalysisResult(analysis=NAME, study=study.name, table=table, tests=[test],
                              estimates={"sway_path_mean_mm": float(table["sway_path_mm"].mean())},
                              parameters=dict(params),
                              inputs=[{"path": "ingested/samples.parquet",
                                       "sha256": sha256_file(ing / "samples.parquet")}],
                              seed=None, figures=figs)
''')


def register_analysis(monkeypatch, tmp_path, name: str, src: str):
    """Write ``src`` as analyses/<name>.py under ``tmp_path / "src"``, import it as
    ``analyses.<name>`` and register it, so the runner finds it and its code version covers the
    file. Returns the file."""
    import analyses
    import pipeline.run.graph as graph

    pkg = tmp_path / "src"
    (pkg / "analyses").mkdir(parents=True, exist_ok=True)
    mod_file = pkg / "analyses" / f"{name}.py"
    mod_file.write_text(src)
    mod = types.ModuleType(f"analyses.{name}")
    mod.__file__ = str(mod_file)
    exec(compile(src, str(mod_file), "exec"), mod.__dict__)
    monkeypatch.setitem(sys.modules, f"analyses.{name}", mod)
    monkeypatch.setitem(analyses.REGISTRY, name, name)
    real = graph.analysis_module_path
    monkeypatch.setattr(graph, "analysis_module_path", lambda n: mod_file if n == name else real(n))
    return mod_file


def fixed_code_versions(monkeypatch, tmp_path) -> None:
    """The stages' code versions from fixed files, so edits elsewhere in the source tree do not
    interfere; the hash caches cleared."""
    import pipeline.run.graph as graph
    from pipeline.run.hashing import clear_caches

    code = tmp_path / "code"
    code.mkdir()
    for k in graph.STAGE_MODULES:
        (code / f"{k}.py").write_text(f"# {k}\n")
    monkeypatch.setattr(
        graph, "STAGE_MODULES", {k: (str(code / f"{k}.py"),) for k in graph.STAGE_MODULES}
    )
    clear_caches()


def install(monkeypatch, tmp_path):
    """Patch in the CSV reader and register the demo analysis (as a real module file, so the
    runner's code version covers it)."""
    import pipeline.ingest.stage as stage

    monkeypatch.setattr(stage, "read", fake_read)
    return register_analysis(monkeypatch, tmp_path, "demo_sway", ANALYSIS_SRC)
