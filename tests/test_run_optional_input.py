"""An optional analysis input (``INPUTS`` entry ``"<analysis>?"``): the runner makes the reader
depend on that analysis, hashes its envelope and table, and lets it read them, when the study
runs that analysis before it; otherwise the entry is dropped and the reader runs alone."""

from __future__ import annotations

import json
import textwrap

import pandas as pd
import pytest
from runner_fixtures import fixed_code_versions, install, register_analysis, write_demo

from pipeline import run
from pipeline.run import graph
from pipeline.study import load_study

READER_SRC = textwrap.dedent('''
    """Total sway path of demo_sway's table when the study runs demo_sway first."""
    import pandas as pd
    from pipeline.results import AnalysisResult

    NAME = "demo_reader"
    INPUTS = ["ingested", "demo_sway?"]

    def run(study, params, inputs):
        trials = inputs.table("ingested/trials.parquet")
        if "demo_sway" in inputs.entries():
            t = inputs.table("results/demo_sway.parquet")
            est = {"read": 1.0, "total_mm": float(t["sway_path_mm"].sum())}
        else:
            est = {"read": 0.0}
        return AnalysisResult(analysis=NAME, study=study.name,
                              table=pd.DataFrame({"n_trials": [len(trials)]}), estimates=est,
                              parameters=dict(params))
''')


@pytest.fixture
def two(project, monkeypatch, tmp_path):
    write_demo(project)  # demo_sway, then demo_reader
    toml = project / "studies/demo/study.toml"
    toml.write_text(toml.read_text() + '\n[[analysis]]\nname = "demo_reader"\n')
    write_demo(project, name="solo", seed=9)  # demo_reader alone
    solo = project / "studies/solo/study.toml"
    solo.write_text(
        solo.read_text().replace('name = "demo_sway"\nscale = 1.0', 'name = "demo_reader"')
    )
    install(monkeypatch, tmp_path)
    register_analysis(monkeypatch, tmp_path, "demo_reader", READER_SRC)
    fixed_code_versions(monkeypatch, tmp_path)
    return project


def _estimates(root, study):
    return json.loads((root / f"data/{study}/results/demo_reader.json").read_text())["estimates"]


def _total(root, study="demo"):
    # demo_sway's table read on its own (pandas): the sum the reader must report
    return float(
        pd.read_parquet(root / f"data/{study}/results/demo_sway.parquet")["sway_path_mm"].sum()
    )


def test_optional_input_is_a_dependency_when_the_study_runs_it(two):
    root = two
    stage = graph.build_stages(load_study("demo"))["analysis:demo_reader"]
    assert "analysis:demo_sway" in stage.deps and "demo_sway" in stage.declared
    assert {p.name for p in stage.inputs()} >= {"demo_sway.json", "demo_sway.parquet"}
    status = run.run_study("demo").status
    assert status["analysis:demo_reader"] == "ran"
    est = _estimates(root, "demo")
    assert est["read"] == 1.0 and est["total_mm"] == _total(root)
    man = json.loads((root / "data/demo/manifests/analysis-demo_reader.json").read_text())
    assert "data/demo/results/demo_sway.parquet" in man["inputs"]
    assert set(run.run_study("demo").status.values()) == {"skipped"}
    # a changed parameter of the analysis read re-runs the reader, which reads the new table
    toml = root / "studies/demo/study.toml"
    toml.write_text(toml.read_text().replace("scale = 1.0", "scale = 2.0"))
    status = run.run_study("demo").status
    assert status["analysis:demo_sway"] == "ran" and status["analysis:demo_reader"] == "ran"
    assert _estimates(root, "demo")["total_mm"] == _total(root) == 2 * est["total_mm"]


def test_optional_input_is_dropped_when_the_study_does_not_run_it(two):
    root = two
    stage = graph.build_stages(load_study("solo"))["analysis:demo_reader"]
    assert stage.deps == ["ingest"] and "demo_sway" not in stage.declared
    assert not stage.problem
    assert run.run_study("solo").status["analysis:demo_reader"] == "ran"
    assert _estimates(root, "solo") == {"read": 0.0}
