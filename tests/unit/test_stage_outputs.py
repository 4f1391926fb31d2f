"""The runner's handling of logs and of outputs a stage no longer writes (issue 12)."""

from __future__ import annotations

import json

import pandas as pd

from design.params import load_config
from verify.pipeline import runner as pipeline

STUDY = load_config("tests/data/reduced.toml")


def _fake(outputs):
    def run(ctx):
        return dict(outputs)
    return run


def test_logs_are_written_but_not_stamped_and_dropped_outputs_are_removed(tmp_path, monkeypatch):
    import verify.pipeline.stages.model as sm

    first = {"tables/a.csv": pd.DataFrame({"x": [1.0]}), "tables/proofs/p.json": "{}\n",
             "logs/model.log": "solver said 0.1234567890123\n"}
    monkeypatch.setattr(sm, "run", _fake(first))
    assert pipeline.run_stage("model", STUDY, tmp_path)
    stamp = json.loads((tmp_path / ".stamps" / "model.json").read_text())
    assert set(stamp["outputs"]) == {"tables/a.csv", "tables/proofs/p.json"}  # no log
    assert (tmp_path / "logs" / "model.log").read_text().startswith("solver said")
    # a log that differs (another machine) or is gone does not make the stage out of date
    (tmp_path / "logs" / "model.log").unlink()
    assert not pipeline.run_stage("model", STUDY, tmp_path)
    # the next run no longer writes the proof: the file goes with it
    second = {"tables/a.csv": pd.DataFrame({"x": [2.0]}), "logs/model.log": "again\n"}
    monkeypatch.setattr(sm, "run", _fake(second))
    assert pipeline.run_stage("model", STUDY, tmp_path, force=True)
    assert not (tmp_path / "tables" / "proofs" / "p.json").exists()
    assert (tmp_path / "tables" / "a.csv").exists()
    stamp = json.loads((tmp_path / ".stamps" / "model.json").read_text())
    assert set(stamp["outputs"]) == {"tables/a.csv"}


def test_a_stamp_never_removes_files_outside_the_report(tmp_path, monkeypatch):
    import verify.pipeline.stages.model as sm

    out = tmp_path / "report"
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    monkeypatch.setattr(sm, "run", _fake({"tables/a.csv": pd.DataFrame({"x": [1.0]})}))
    pipeline.run_stage("model", STUDY, out)
    st = out / ".stamps" / "model.json"
    stamp = json.loads(st.read_text())
    stamp["outputs"]["../victim.txt"] = "0" * 64  # a hand-edited (or hostile) stamp
    st.write_text(json.dumps(stamp))
    pipeline.run_stage("model", STUDY, out, force=True)
    assert victim.read_text() == "keep me"
