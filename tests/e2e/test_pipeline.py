"""End-to-end: the whole pipeline on a reduced config, twice (issue 6)."""

from __future__ import annotations

import ast
import hashlib
import re
from pathlib import Path

import pytest

from design.params import load_config
from verify.__main__ import main
from verify.pipeline import runner as pipeline

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"


def _hashes(d: Path) -> dict[str, str]:
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file() and p.suffix in (".csv", ".md", ".html")
    }


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, reduced_build):
    """(a, b): a copy of the session's fresh build of the reduced study, and a second copy whose
    report stage (and every table the golden test does not cover) is made again from its inputs.

    The build itself is checked against an independent run of the whole study by
    tests/e2e/test_golden.py (``make golden`` wrote those tables in another process): two runs
    giving the same tables is that test; here the rendered report is made twice."""
    import shutil

    a, b = tmp_path_factory.mktemp("run_a") / "r", tmp_path_factory.mktemp("run_b") / "r"
    shutil.copytree(reduced_build, a, symlinks=True)
    shutil.copytree(reduced_build, b, symlinks=True)
    for rel in ("README.md", "report.html"):
        (b / rel).unlink()
    (b / ".stamps" / "report.json").unlink()
    assert main(["all", "--config", str(REDUCED), "--out", str(b)]) == 0
    return a, b


def test_every_stage_writes_its_outputs(two_runs):
    a, _ = two_runs
    for name in pipeline.STAGES:
        st = pipeline.read_stamp(a, name)
        assert st is not None, f"stage {name} left no stamp"
        for rel in st["outputs"]:
            assert (a / rel).stat().st_size > 0, rel
    assert (a / "README.md").exists() and (a / "report.html").exists()


def test_two_runs_are_byte_identical(two_runs):
    a, b = two_runs
    ha, hb = _hashes(a), _hashes(b)
    assert ha.keys() == hb.keys() and len(ha) >= 5
    assert ha == hb


def test_second_run_does_nothing_and_a_section_change_reruns_only_its_dependants(two_runs, tmp_path):
    a, _ = two_runs
    study = load_config(REDUCED)
    assert pipeline.run_all(study, a) == []
    # the sweep count is read by the sweep and report stages only
    changed = study.replace(sweep=type(study.sweep)(n_alpha=3))
    ran = pipeline.run_all(changed, a)
    expect = [n for n in pipeline.stage_order() if "sweep" in pipeline.STAGES[n].sections
              or any(u in ("sweep",) for u in pipeline.STAGES[n].upstream)]
    assert "model" not in ran and "fuzzy" not in ran and "simulate" not in ran
    assert "sweep" in ran and "report" in ran
    assert set(ran) <= set(expect) | {"report"}


def test_reports_carry_no_paths_or_timestamps(two_runs):
    a, _ = two_runs
    text = (a / "README.md").read_text()
    assert str(a) not in text and "/tmp" not in text and "/work" not in text
    assert not re.search(r"20\d\d-\d\d-\d\d[ T]\d\d:\d\d", text)


def test_interrupted_stage_leaves_no_stamp_and_no_partial_table(tmp_path, monkeypatch):
    study = load_config(REDUCED)
    pipeline.run_stage("model", study, tmp_path)
    before = _hashes(tmp_path)
    import verify.pipeline.stages.model as sm

    def boom(ctx):
        raise KeyboardInterrupt

    monkeypatch.setattr(sm, "run", boom)
    (tmp_path / ".stamps" / "model.json").unlink()
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_stage("model", study, tmp_path)
    assert not (tmp_path / ".stamps" / "model.json").exists()
    assert _hashes(tmp_path) == before  # earlier outputs untouched, no temp files
    assert not list(tmp_path.rglob(".*.tmp"))


def test_unwritable_output_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["run", "model", "--config", str(REDUCED), "--out", str(f / "sub")]) == 2
    assert "error:" in capsys.readouterr().err


def test_bad_config_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep]\nalpha_min = 1.0\nalpha_max = -1.0\n")
    assert main(["all", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "sweep.alpha_max must be in" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_makefile_lists_every_stage():
    text = (ROOT / "Makefile").read_text()
    block = text.split("# STAGES-BEGIN")[1].split("# STAGES-END")[0]
    names = re.findall(r"stage_rule,(\w+),([\w ]*)\)", block)
    assert [n for n, _ in names] == pipeline.stage_order()
    for n, ups in names:
        assert set(ups.split()) == set(pipeline.STAGES[n].upstream), n


def test_design_never_imports_verify():
    for path in (ROOT / "design").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            for m in mods:
                assert not m.startswith("verify"), f"{path.name} imports {m}"


def test_stampcheck_drops_stamps_of_lost_or_edited_outputs(two_runs, tmp_path):
    import shutil

    from verify.pipeline.stampcheck import stale_stamps

    a, _ = two_runs
    c = tmp_path / "copy"
    shutil.copytree(a, c)
    assert stale_stamps(c) == []
    (c / "tables" / "modes.csv").unlink()
    with (c / "tables" / "claims.csv").open("a") as f:
        f.write("edited\n")
    assert sorted(p.stem for p in stale_stamps(c)) == ["model", "simulate"]


def test_report_has_the_montecarlo_section_from_its_tables(two_runs):
    import pandas as pd

    a, _ = two_runs
    text = (a / "README.md").read_text()
    summ = pd.read_csv(a / "tables" / "montecarlo_summary.csv")
    runs = pd.read_csv(a / "tables" / "montecarlo.csv")
    import json

    from verify.study.montecarlo import designs_key, labels_of

    labels = labels_of(designs_key(json.loads((a / "tables" / "design.json").read_text())))
    assert len(runs) == 12 * len(labels) and list(summ.controller) == list(dict.fromkeys(runs.controller))
    for r in summ.itertuples():
        assert r.n_diverged == runs[runs.controller == r.controller].diverged.sum()
    assert "## Monte Carlo robustness over uncertain plants and noise" in text
    assert text.count(f"with 95 % confidence over {int(summ.n_runs.iloc[0])} runs") >= len(summ)
    assert "figures/montecarlo_ecdf.png" in text and "figures/montecarlo_failures.png" in text


def test_where_the_runs_execute_is_in_no_stage_key(two_runs):
    from design.params import ClusterParams

    a, _ = two_runs
    study = load_config(REDUCED)
    pipeline.run_all(study, a)  # back to this config (another test changed the sweep)
    moved = study.replace(cluster=ClusterParams(scheduler="tcp://10.0.0.1:8786", n_workers=7, connect_timeout_s=1.0))
    assert pipeline.run_all(moved, a) == []  # nothing re-runs (and no scheduler is contacted)
