"""The runner: manifests, skipping what is up to date, --only, failures, list, new-study."""

from __future__ import annotations

import json
import os

import pytest
from runner_fixtures import fixed_code_versions, install, write_demo

from pipeline import __version__, run
from pipeline.errors import StudyError
from pipeline.run import cli as run_cli
from pipeline.run import graph
from pipeline.run.hashing import clear_caches
from pipeline.study import all_studies, new_study
from pipeline.validate import check_study


@pytest.fixture
def demo(project, monkeypatch, tmp_path):
    write_demo(project)
    write_demo(project, name="other", seed=9)
    mod_file = install(monkeypatch, tmp_path)
    fixed_code_versions(monkeypatch, tmp_path)
    return project, mod_file


def _status(name="demo", **kw):
    return run.run_study(name, **kw).status


def test_second_run_skips_everything(demo):
    assert _status() == {"ingest": "ran", "analysis:demo_sway": "ran", "report": "ran"}
    assert _status() == {"ingest": "skipped", "analysis:demo_sway": "skipped", "report": "skipped"}
    man = json.loads((demo[0] / "data/demo/manifests/ingest.json").read_text())
    # six raw files hashed, each with a 64-hex sha256; the package version recorded
    raw = [k for k in man["inputs"] if k.startswith("studies/demo/raw/")]
    assert len(raw) == 6 and all(len(v) == 64 for v in man["inputs"].values())
    assert man["version"] == __version__ and len(man["code_version"]) == 64


def test_changed_raw_file_reruns_only_its_study(demo):
    root, _ = demo
    run.run_all(["demo", "other"])
    f = root / "studies/demo/raw/sub-02/EyesOpen.csv"
    text = f.read_text().splitlines()
    text[5] = text[5][:-1] + ("1" if text[5][-1] != "1" else "2")  # change one digit
    f.write_text("\n".join(text) + "\n")
    assert _status("demo") == {"ingest": "ran", "analysis:demo_sway": "ran", "report": "ran"}
    assert set(_status("other").values()) == {"skipped"}


def test_touch_without_change_reruns_nothing(demo):
    root, _ = demo
    _status()
    f = root / "studies/demo/raw/sub-01/EyesClosed.csv"
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    assert set(_status().values()) == {"skipped"}


def test_parameter_change_reruns_analysis_not_ingest(demo):
    root, _ = demo
    _status()
    toml = root / "studies/demo/study.toml"
    toml.write_text(toml.read_text().replace("scale = 1.0", "scale = 2.0"))
    rows = dict(run.study_status("demo"))
    assert rows["ingest"] == "up to date"
    assert rows["analysis:demo_sway"] == "parameters changed"
    assert rows["report"] != "up to date"
    before = json.loads((root / "data/demo/results/demo_sway.json").read_text())
    assert _status() == {"ingest": "skipped", "analysis:demo_sway": "ran", "report": "ran"}
    after = json.loads((root / "data/demo/results/demo_sway.json").read_text())
    # the estimate is a sum of distances times `scale`: doubling the scale doubles it
    assert after["estimates"]["sway_path_mean_mm"] == pytest.approx(
        2 * before["estimates"]["sway_path_mean_mm"], rel=1e-12
    )


def test_code_change_reruns_analysis(demo, tmp_path):
    _, mod_file = demo
    _status()
    mod_file.write_text(mod_file.read_text() + "\n# changed\n")
    clear_caches()
    st = _status()
    assert st["analysis:demo_sway"] == "ran" and st["ingest"] == "skipped"
    # the results came out the same, but the report prints each stage's code version: it is
    # rendered again and shows the new one
    root = demo[0]
    html = (root / "reports/demo/index.html").read_text()
    man = json.loads((root / "data/demo/manifests/analysis-demo_sway.json").read_text())
    assert st["report"] == "ran" and man["code_version"] in html
    # a change to the ingest code re-runs ingest; its output is the same bytes, so the
    # analysis (whose inputs are content hashes) stays up to date, and the report shows the
    # new ingest code version
    (tmp_path / "code/ingest.py").write_text("# ingest changed\n")
    clear_caches()
    st = _status()
    assert st["ingest"] == "ran" and st["analysis:demo_sway"] == "skipped"
    man = json.loads((root / "data/demo/manifests/ingest.json").read_text())
    assert st["report"] == "ran"
    assert man["code_version"] in (root / "reports/demo/index.html").read_text()
    assert set(_status().values()) == {"skipped"}


def test_missing_figure_reruns_analysis(demo):
    root, _ = demo
    _status()
    (root / "reports/demo/figures/demo_sway_path.png").unlink()
    assert _status()["analysis:demo_sway"] == "ran"
    assert (root / "reports/demo/figures/demo_sway_path.png").exists()


def test_only_forces_one_analysis(demo):
    _status()
    st = _status(only="demo_sway")
    assert st["analysis:demo_sway"] == "ran" and st["ingest"] == "skipped"
    with pytest.raises(StudyError, match="not an analysis of demo"):
        run.run_study("demo", only="nope")


def test_only_runs_stale_prerequisites(project, monkeypatch, tmp_path):
    write_demo(project)
    install(monkeypatch, tmp_path)
    st = _status(only="demo_sway")
    assert st == {"ingest": "ran", "analysis:demo_sway": "ran", "report": "ran"}


def test_failing_analysis_is_reported_and_retried(demo, monkeypatch):
    root, _ = demo
    import sys

    mod = sys.modules["analyses.demo_sway"]
    good = mod.run
    monkeypatch.setattr(mod, "run", lambda study, params, inputs: 1 / 0)
    with pytest.raises(run.RunError, match="demo/demo_sway") as err:
        run.run_all(["demo"])
    assert "ZeroDivisionError" in err.value.runs[0].failures["analysis:demo_sway"]
    html = (root / "reports/demo/index.html").read_text()
    assert "ZeroDivisionError" in html
    assert not (root / "data/demo/manifests/analysis-demo_sway.json").exists()
    monkeypatch.setattr(mod, "run", good)
    runs = run.run_all(["demo"])
    assert runs[0].status["analysis:demo_sway"] == "ran"
    assert runs[0].status["report"] == "ran"
    assert "ZeroDivisionError" not in (root / "reports/demo/index.html").read_text()


def test_unknown_analysis_fails_with_known_names(demo):
    root, _ = demo
    toml = root / "studies/demo/study.toml"
    toml.write_text(toml.read_text() + '\n[[analysis]]\nname = "no_such"\n')
    with pytest.raises(run.RunError, match="demo/no_such") as err:
        run.run_all(["demo"])
    msg = err.value.runs[0].failures["analysis:no_such"]
    assert "unknown analysis 'no_such'" in msg and "demo_sway" in msg
    assert err.value.runs[0].status["analysis:demo_sway"] == "ran"  # the others still ran


def test_list_marks_stale(demo, capsys):
    root, _ = demo
    _status()
    run_cli._list(None)
    out = capsys.readouterr().out
    assert "demo: Demo study" in out
    assert "* ingest" in out.split("other:")[1]  # other never ran
    lines = out.split("other:")[0]
    assert "* " not in lines.split("\n", 1)[1].split("analyses available")[0]


def test_new_study_from_template(project):
    write_demo(project, name="template")
    dst = new_study("pilot")
    from pipeline.study import load_study

    st = load_study("pilot")
    assert st.name == "pilot" and (dst / "raw/sub-01/EyesOpen.csv").exists()
    assert "template" not in all_studies()
    with pytest.raises(StudyError, match="already exists"):
        new_study("pilot")
    with pytest.raises(StudyError, match="no template or study 'nope'"):
        new_study("x", "nope")
    with pytest.raises(StudyError):
        new_study("../evil")


def test_validate_lists_every_problem(demo):
    root, _ = demo
    toml = root / "studies/demo/study.toml"
    text = toml.read_text().replace('format = "table"', 'format = "tabel"')
    text = text.replace('source = "test fixture"', 'source = "test fixture"\ncolour = "blue"')
    toml.write_text(text)
    st, problems, _ = check_study("demo")
    assert st is None and len(problems) == 2
    assert any("tracker.format: expected one of" in p and "'tabel'" in p for p in problems)
    assert any("unknown key 'colour'" in p for p in problems)


def test_validate_names_missing_cell_and_unknown_analysis(demo):
    root, _ = demo
    (root / "studies/demo/raw/sub-03/EyesClosed.csv").unlink()
    toml = root / "studies/demo/study.toml"
    toml.write_text(toml.read_text() + '\n[[analysis]]\nname = "no_such"\n')
    st, problems, _ = check_study("demo")
    assert st is not None and len(problems) == 2
    assert any(
        "design cell (subject=03, viewing=EyesClosed) has no raw file" in p for p in problems
    )
    assert any("unknown analysis 'no_such'" in p for p in problems)
    from pipeline.cli import main

    assert main(["validate", "demo"]) == 2


def test_samples_of_many_trials_concatenate():
    """More than 127 one-trial frames (pandas gives int8 codes for one category) unify into
    one table; the trial ids survive (compared with the list built here)."""
    import numpy as np
    import pandas as pd

    from pipeline.ingest.stage import _samples_table

    frames = [
        pd.DataFrame(
            {
                "trial": pd.Categorical.from_codes(np.zeros(2, np.int32), [f"t{i}"]),
                "x_m": [0.0, 1.0],
            }
        )
        for i in range(300)
    ]
    t = _samples_table(frames)
    trials = t.column("trial").to_pylist()
    assert trials == [f"t{i}" for i in range(300) for _ in range(2)]


def test_stale_reason_names_the_changed_file(demo):
    root, _ = demo
    _status()
    f = root / "studies/demo/raw/sub-03/EyesOpen.csv"
    f.write_text(f.read_text().replace("0.0,", "0.0,1", 1))
    rows = dict(run.study_status("demo"))
    assert rows["ingest"] == "inputs changed (studies/demo/raw/sub-03/EyesOpen.csv)"
    assert rows["analysis:demo_sway"] == "stale after ingest"


def test_another_studys_results_as_input(demo, monkeypatch):
    root, _ = demo
    real = graph.analysis_needs
    # both studies run demo_sway; pretend it reads demo's demo_sway envelope (as an analysis
    # of one study may read another study's results)
    monkeypatch.setattr(
        graph,
        "analysis_needs",
        lambda name: ["ingested", "demo/demo_sway"] if name == "demo_sway" else real(name),
    )
    # alone and first, `other` runs with the input absent, and is then up to date
    assert _status("other")["analysis:demo_sway"] == "ran"
    assert _status("other")["analysis:demo_sway"] == "skipped"
    man = json.loads((root / "data/other/manifests/analysis-demo_sway.json").read_text())
    assert man["inputs"]["data/demo/results/demo_sway.json"] == "absent"
    # run_all orders demo before other, whatever order it is given
    runs = run.run_all(["other", "demo"])
    assert [r.study for r in runs] == ["demo", "other"]
    assert runs[1].status["analysis:demo_sway"] == "ran"  # its input appeared
    assert set(run.run_all(["other", "demo"])[1].status.values()) == {"skipped"}


def test_study_declares_another_studys_results(demo):
    # the same dependency declared as data, in study.toml ([[analysis]] needs = [...]):
    # run_all orders the studies by it and the manifest records the input
    root, _ = demo
    toml = root / "studies/other/study.toml"
    toml.write_text(
        toml.read_text().replace(
            'name = "demo_sway"\n', 'name = "demo_sway"\nneeds = ["demo/demo_sway"]\n'
        )
    )
    assert run.study_order(["other", "demo"]) == ["demo", "other"]
    runs = run.run_all(["other", "demo"])
    assert [r.study for r in runs] == ["demo", "other"]
    man = json.loads((root / "data/other/manifests/analysis-demo_sway.json").read_text())
    assert man["inputs"]["data/demo/results/demo_sway.json"] != "absent"


def test_ingest_and_convert_give_the_same_bytes_again(demo, monkeypatch):
    """Re-ingesting a study, one or two threads building the samples, gives byte-identical
    Parquet files; so does converting one raw file twice (compared here byte by byte)."""
    import pipeline.ingest.recording as recording
    from pipeline.ingest.stage import convert_file, ingest_study

    root, _ = demo
    first = ingest_study("demo", quiet=True)
    b_samples, b_trials = first["samples"].read_bytes(), first["trials"].read_bytes()
    monkeypatch.setattr(recording, "PARALLEL_ROWS", 0)  # threads and per-sensor release
    again = ingest_study("demo", quiet=True)
    assert again["samples"].read_bytes() == b_samples
    assert again["trials"].read_bytes() == b_trials
    raw = sorted((root / "studies/demo/raw").rglob("*.csv"))[0]
    a, b = root / "a.parquet", root / "b.parquet"
    convert_file(raw, "table", a, {"columns": {"t": "t", "x": "x", "y": "y"}, "axes": "RA"})
    convert_file(raw, "table", b, {"columns": {"t": "t", "x": "x", "y": "y"}, "axes": "RA"})
    assert a.read_bytes() == b.read_bytes() and len(a.read_bytes()) > 0


def test_misspelt_parameter_is_refused_before_anything_runs(demo):
    root, _ = demo
    toml = root / "studies/demo/study.toml"
    toml.write_text(toml.read_text().replace("scale = 1.0", 'scal = 1.0\nn_boot = "many"'))
    with pytest.raises(StudyError) as err:
        run.run_study("demo")
    msg = str(err.value)
    assert "analysis.0.scal: unknown parameter of demo_sway; did you mean 'scale'?" in msg
    assert "analysis.0.n_boot: unknown parameter of demo_sway" in msg
    assert not (root / "data/demo/ingested").exists()  # nothing was computed


def test_command_line_parameter_reruns_and_is_recorded(demo):
    root, _ = demo
    _status()
    before = json.loads((root / "data/demo/results/demo_sway.json").read_text())
    st = _status(overrides={"demo_sway": {"scale": 3.0}})
    assert st["analysis:demo_sway"] == "ran" and st["ingest"] == "skipped"
    after = json.loads((root / "data/demo/results/demo_sway.json").read_text())
    # the estimate is proportional to the scale (hand calculation: 3 x the scale-1 value)
    assert after["estimates"]["sway_path_mean_mm"] == pytest.approx(
        3 * before["estimates"]["sway_path_mean_mm"], rel=1e-12
    )
    assert after["provenance"]["parameters"]["scale"] == 3.0
    with pytest.raises(StudyError, match="expected float, got str 'x'"):
        run.run_study("demo", overrides={"demo_sway": {"scale": "x"}})
    assert run_cli.parse_overrides(["demo_sway.scale=2", "n=1"], only="demo_sway") == {
        "demo_sway": {"scale": 2, "n": 1}
    }


def test_hash_cache_notices_an_edit_that_keeps_size_and_mtime(tmp_path):
    import hashlib

    p = tmp_path / "a.csv"
    p.write_bytes(b"1,2,3\n")
    cache = run.HashCache(tmp_path / "hashes.json")
    assert cache.sha(p) == hashlib.sha256(b"1,2,3\n").hexdigest()
    st = p.stat()
    p.write_bytes(b"1,2,4\n")  # same size ...
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # ... and mtime, as cp -p leaves them
    assert p.stat().st_size == st.st_size and p.stat().st_mtime_ns == st.st_mtime_ns
    assert cache.sha(p) == hashlib.sha256(b"1,2,4\n").hexdigest()
