"""Two runs on one report directory, and stamps that do not describe their outputs (issue 22).

The audit ran ``make report`` twice on the same REPORTS: one run deleted the
other's in-flight temporary file, or unlinked a stamp the other needed (exit 2).
Each stage now holds a lock (:func:`verify.pipeline.runner.stage_locks`): a second run
waits, with a message, for a stage the first is writing, then finds it up to
date. The first test runs every stage of the pipeline as a fast stand-in (each
sleeps, reads its upstream tables and writes one) in two ``python -m verify all``
at once; the second runs the real model stage twice at once.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from design.params import load_config
from verify.pipeline import runner as pipeline

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"

# Every stage replaced by one that takes 0.4 s, reads its upstream stages' tables and writes
# a table computed from them (so a stage reading a half-replaced upstream would show).
CHILD = textwrap.dedent("""
    import sys, time
    import pandas as pd
    from verify.pipeline import runner as pipeline
    from verify.__main__ import _exit, main

    def fake(name):
        def run(ctx):
            total = 1
            for u in pipeline.STAGES[name].upstream:
                total += int(ctx.table(f"tables/{u}.csv")["value"].sum())
            time.sleep(0.4)
            return {f"tables/{name}.csv": pd.DataFrame({"stage": [name], "value": [total]})}
        return run

    pipeline._load = lambda target: fake(next(n for n, s in pipeline.STAGES.items() if s.target == target))
    _exit(main(sys.argv[1:]))
""")


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "CI": "1", "FLEXSTUDY_SCHEDULER": "serial"}


def _tables(d: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((d / "tables").glob("*.csv"))}


def test_two_runs_of_every_stage_at_once_both_succeed_with_identical_tables(tmp_path):
    out = tmp_path / "rep"
    cmd = [sys.executable, "-c", CHILD, "all", "--config", str(REDUCED), "--out", str(out)]
    a = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    b = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    ea, eb = a.communicate(timeout=300)[1], b.communicate(timeout=300)[1]
    assert a.returncode == 0, ea
    assert b.returncode == 0, eb
    assert "Traceback" not in ea + eb
    # one waited for the other (the stages take 0.4 s each: they overlap), none ran a stage twice
    assert "waiting: another run" in ea + eb, ea + eb
    for name in pipeline.STAGES:
        ran = (ea + eb).count(f"[{name}] running")
        assert ran == 1, f"stage {name} ran {ran} times\n{ea}\n{eb}"
    tabs = _tables(out)
    assert sorted(tabs) == sorted(f"{n}.csv" for n in pipeline.STAGES)
    # and what they wrote is what one run alone writes
    alone = tmp_path / "alone"
    p = subprocess.run([sys.executable, "-c", CHILD, "all", "--config", str(REDUCED), "--out", str(alone)],
                       cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert _tables(alone) == tabs
    assert not list(out.rglob(".*.tmp"))


def test_two_real_stage_runs_at_once_exit_0_with_identical_outputs(tmp_path):
    out = tmp_path / "rep"
    cmd = [sys.executable, "-m", "verify", "run", "model", "--config", str(REDUCED), "--out", str(out)]
    a = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    b = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    ea, eb = a.communicate(timeout=300)[1], b.communicate(timeout=300)[1]
    assert (a.returncode, b.returncode) == (0, 0), ea + eb
    assert (ea + eb).count("[model] running") == 1 and (ea + eb).count("[model] up to date") == 1, ea + eb
    st = pipeline.read_stamp(out, "model")
    assert st and all(hashlib.sha256((out / rel).read_bytes()).hexdigest() == sha
                      for rel, sha in st["outputs"].items())


# --------------------------------------------------------------------------- stamps
def _fake_model(monkeypatch) -> None:
    import verify.pipeline.stages.model as sm

    monkeypatch.setattr(sm, "run", lambda ctx: {"tables/a.csv": "a\n1\n"})


def test_a_stamp_that_does_not_describe_its_outputs_never_passes(tmp_path, monkeypatch):
    from verify.pipeline.stampcheck import stale_stamps

    study = load_config(REDUCED)
    _fake_model(monkeypatch)
    assert pipeline.run_stage("model", study, tmp_path)
    assert pipeline.run_stage("model", study, tmp_path) is False            # sealed: up to date
    path = tmp_path / ".stamps" / "model.json"
    good = json.loads(path.read_text())

    def forged(**change) -> bool:
        path.write_text(json.dumps({**good, **change}, sort_keys=True))
        ran = pipeline.run_stage("model", study, tmp_path)
        pipeline.run_stage("model", study, tmp_path)  # back to a good stamp
        return ran

    assert forged(outputs={})                                                # lists no outputs
    assert forged(outputs={"tables/a.csv": "0" * 64})                        # another hash
    (tmp_path / "tables" / "b.csv").write_text("b\n")                        # a hash that is right ...
    b_sha = hashlib.sha256(b"b\n").hexdigest()
    assert forged(outputs={"tables/b.csv": b_sha})                           # ... but not sealed for it
    assert forged(seal="0" * 64)                                             # the seal of other inputs
    no_seal = {k: v for k, v in good.items() if k != "seal"}
    path.write_text(json.dumps(no_seal))
    assert pipeline.run_stage("model", study, tmp_path)                      # a stamp of the old format
    # make's side: stampcheck drops the empty one alone, and the unsealed one given the config
    path.write_text(json.dumps({**good, "outputs": {}}))
    assert stale_stamps(tmp_path) == [path]
    (tmp_path / "tables" / "b.csv").write_text("b\n")  # (the runner removed it: no stage's output)
    path.write_text(json.dumps({**good, "outputs": {"tables/b.csv": b_sha}}))
    assert stale_stamps(tmp_path) == []                                      # hashes alone look right
    assert stale_stamps(tmp_path, REDUCED) == [path]                         # the seal does not


def test_stampcheck_leaves_a_stage_another_run_holds(tmp_path, monkeypatch):
    from verify.pipeline.stampcheck import stale_stamps

    study = load_config(REDUCED)
    _fake_model(monkeypatch)
    pipeline.run_stage("model", study, tmp_path)
    (tmp_path / "tables" / "a.csv").write_text("changed\n")
    with pipeline.stage_locks(tmp_path, exclusive="model"):
        assert stale_stamps(tmp_path) == []          # being written by its holder: not ours to drop
    assert [p.stem for p in stale_stamps(tmp_path)] == ["model"]
