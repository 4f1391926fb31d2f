"""The command line from anywhere, its help, and progress on long work (issue 21 item 5, issue 20 item 4)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import control
import pytest

from verify.common import progress

ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- command line
def test_default_config_is_the_repositorys_wherever_you_run(tmp_path, monkeypatch, capsys):
    from verify.__main__ import DEFAULT_CONFIG, main

    assert Path(DEFAULT_CONFIG) == ROOT / "configs" / "paper.toml"
    monkeypatch.chdir(tmp_path)  # no configs/ here
    out = tmp_path / "r"
    assert main(["run", "simulate", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    # the config loaded (else "config file ... not found"): the error is the missing stage
    assert err.startswith("error: stage 'simulate' needs stage(s) 'design', which have not run in")
    assert f"`python -m verify run design --out {out}`" in err and f"`python -m verify all --out {out}`" in err


def test_missing_upstream_names_the_commands_with_this_calls_config(tmp_path, capsys):
    from verify.__main__ import main

    cfg = str(ROOT / "tests" / "data" / "reduced.toml")
    assert main(["run", "limit", "--config", cfg, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "needs stage(s) 'sweep'" in err
    # the whole chain, in dependency order, with the caller's --config and --out
    assert (f"`python -m verify run design --config {cfg} --out {tmp_path}` then `python -m verify run "
            f"certificates --config {cfg} --out {tmp_path}` then `python -m verify run sweep") in err


@pytest.mark.parametrize("cmd, has", [("run", True), ("all", True), ("check", False)])
def test_scheduler_option_only_where_it_applies(cmd, has, capsys):
    from verify.__main__ import main

    argv = [cmd, "model", "--help"] if cmd == "run" else [cmd, "--help"]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    assert ("--scheduler" in capsys.readouterr().out) == has


def test_make_help_names_every_target_with_its_values():
    p = subprocess.run(["make", "-s", "--no-print-directory", "help", "REPORTS=/tmp/x"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "$(" not in p.stdout and "in /tmp/x from configs/paper.toml" in p.stdout
    targets = {ln.split()[1] for ln in p.stdout.splitlines() if ln.startswith("make ")}
    phony = next(ln for ln in (ROOT / "Makefile").read_text().splitlines() if ln.startswith(".PHONY:"))
    assert set(phony.split()[1:]) - {"all", "venv", "help"} <= targets  # lint and clean-report included


def test_make_runs_each_stage_in_lines_mode(tmp_path):
    # make -j2 runs two stages on one terminal: each must get FLEXSTUDY_PROGRESS=lines (unless set)
    p = subprocess.run(["make", "-n", "--no-print-directory", f"REPORTS={tmp_path}",
                        "CONFIG=tests/data/reduced.toml", f"{tmp_path}/.stamps/model.json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    line = next(ln for ln in p.stdout.splitlines() if "-m verify run model" in ln)
    prefix = line.split(".venv/bin/python")[0]
    for env, want in (({}, "lines"), ({"FLEXSTUDY_PROGRESS": "off"}, "off")):
        got = subprocess.run(["bash", "-c", prefix + " printenv FLEXSTUDY_PROGRESS"], capture_output=True,
                             text=True, env={"PATH": "/usr/bin:/bin", **env})
        assert got.stdout.strip() == want


# --------------------------------------------------------------------------- progress
class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_whole_lines_turn_a_tqdm_bar_into_tagged_lines_at_most_every_interval():
    from tqdm import tqdm

    out, clock = io.StringIO(), _Clock()
    w = progress.WholeLines(out, "[sweep] ", interval=10.0, clock=clock)
    bar = tqdm(total=100, desc="noisy sweep", file=w, mininterval=0, miniters=1, ascii=True, ncols=80)
    for _ in range(100):
        clock.t += 1.0  # 100 s of work, a step a second
        bar.update()
    bar.close()
    w.write("[sweep] wrote 3 file(s)\n")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and all(ln.startswith("[sweep] ") for ln in lines)
    status = [ln for ln in lines if "noisy sweep" in ln]
    assert 9 <= len(status) <= 12  # one every 10 s of 100 s, plus the first and the last
    assert "100/100" in status[-1] and lines[-1] == "[sweep] wrote 3 file(s)"


def test_stage_output_tags_lines_and_beats_with_the_last_runs_time(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(progress.ENV, "lines")
    progress.record_seconds(tmp_path, "demo", 100.0)
    assert json.loads((tmp_path / "logs" / "timing" / "demo.json").read_text())["seconds"] == 100.0
    with progress.stage_output("demo", tmp_path, heartbeat=0.2) as mode:
        assert mode == "lines" and not sys.stderr.isatty()
        print("[demo] running", file=sys.stderr)
        time.sleep(0.8)
        print("a message", file=sys.stderr)
    assert not isinstance(sys.stderr, progress.WholeLines)  # restored
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "[demo] running" and err[-1] == "[demo] a message"
    beats = [ln for ln in err if "elapsed" in ln]
    assert beats and all(ln.startswith("[demo] running: ") for ln in beats)
    assert "left (it took 1 min 40 s last time)" in beats[0]


def test_heartbeat_text():
    assert progress.heartbeat_text("design", 40.0, 65.0) == \
        "[design] running: 40.0 s elapsed, about 25.0 s left (it took 1 min 05 s last time)"
    assert progress.heartbeat_text("design", 70.0, None) == "[design] running: 1 min 10 s elapsed"
    assert "longer than last time" in progress.heartbeat_text("design", 70.0, 65.0)


def test_cli_stage_in_lines_mode(tmp_path, monkeypatch, capsys):
    # the wiring, without the cost of a real stage: a stand-in that logs and shows a bar
    from tqdm import tqdm

    from verify.__main__ import main
    from verify.pipeline import runner as pipeline

    def fake_run_stage(name, study, out, **kw):
        print(f"[{name}] running", file=sys.stderr)
        for _ in tqdm(range(3), desc="work", disable=not kw["progress"]):
            pass
        return True

    monkeypatch.setenv(progress.ENV, "lines")
    monkeypatch.setattr(pipeline, "run_stage", fake_run_stage)
    assert main(["run", "model", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and all(ln.startswith("[model] ") for ln in err.splitlines())
    assert "work: 100%" in err
    assert (tmp_path / "logs" / "timing" / "model.json").is_file()


def test_a_bad_progress_mode_is_a_clear_error(monkeypatch, capsys):
    from verify.__main__ import main

    monkeypatch.setenv(progress.ENV, "fancy")
    with pytest.raises(ValueError, match="FLEXSTUDY_PROGRESS must be one of bar, lines, off, got 'fancy'"):
        progress.mode()
    assert main(["run", "model", "--out", "/nonexistent"]) == 2
    assert "FLEXSTUDY_PROGRESS must be one of" in capsys.readouterr().err


def test_api_calls_show_progress_when_asked(capsys):
    from verify import api

    arm = api.build_plant(n_modes=0)
    K = control.ss([], [], [], [[-1.0, -0.5]])
    api.certify(K, arm, kinds=("robust_stability", "bounded_real"), progress=True)
    err = capsys.readouterr().err
    assert "certify" in err and "2/2" in err
    api.certify(K, arm, kinds=("robust_stability",), progress=False)
    api.certify(K, arm, kinds=("robust_stability",))  # None: off without a terminal
    assert capsys.readouterr().err == ""
    api.robustness_margin(K, arm, parameters=["alpha"], max_scale=1.0, progress=True)
    assert "robustness margin (robust_stability)" in capsys.readouterr().err
    api.simulate(K, arm, horizon=0.2, progress=True)
    assert "simulate nb=1" in capsys.readouterr().err
