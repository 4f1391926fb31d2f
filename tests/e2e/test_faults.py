"""Faults: SIGINT, SIGTERM and SIGKILL sent to a running ``python -m verify`` (issue 12).

Each case runs the command in a child process and sends a real signal. After
it: no stamp for the interrupted stage, no temporary file left by a clean
interrupt (SIGINT, SIGTERM), every file present complete, and the next run
removes what a SIGKILL left and stamps the stage again.

The deterministic cases deliver the signal from inside ``os.fsync``, i.e. in
the middle of writing the second of a stage's outputs, after the first has
landed; the stage itself is replaced by one with three tiny outputs so that
the child costs only its start-up. The other cases signal the real model
stage from outside, at start-up and while it computes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from design.params import load_config
from verify.pipeline import runner as pipeline

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"
FAKE_OUTPUTS = {"tables/a.csv": "a\n1\n", "tables/b.csv": "b\n2\n", "figures/c.txt": "c\n"}

# The child: the model stage replaced by FAKE_OUTPUTS; the signal is sent to
# itself from the second fsync (outputs are written in sorted order: the first,
# figures/c.txt, has landed, the second, tables/a.csv, is half-written).
CHILD = textwrap.dedent("""
    import os, signal, sys
    import verify.pipeline.stages.model as sm
    from verify.__main__ import main

    sig, out, config, outputs = int(sys.argv[1]), sys.argv[2], sys.argv[3], eval(sys.argv[4])
    sm.run = lambda ctx: dict(outputs)
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            os.kill(os.getpid(), sig)
        real_fsync(fd)

    os.fsync = fsync
    sys.exit(main(["run", "model", "--config", config, "--out", out, "--force"]))
""")


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "CI": "1"}


def _temps(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob(".*.tmp"))


def _fake_stage(monkeypatch) -> None:
    import verify.pipeline.stages.model as sm

    monkeypatch.setattr(sm, "run", lambda ctx: dict(FAKE_OUTPUTS))


@pytest.mark.parametrize(("sig", "code", "word"), [
    (signal.SIGINT, 130, "interrupted"),
    (signal.SIGTERM, 143, "terminated"),
    (signal.SIGKILL, -signal.SIGKILL, None),
])
def test_signal_during_a_write_leaves_no_stamp_and_the_next_run_repairs(tmp_path, monkeypatch, sig, code, word):
    study = load_config(REDUCED)
    _fake_stage(monkeypatch)
    assert pipeline.run_stage("model", study, tmp_path)          # a complete earlier run
    stamp = tmp_path / ".stamps" / "model.json"
    assert stamp.exists()

    p = subprocess.run([sys.executable, "-c", CHILD, str(int(sig)), str(tmp_path), str(REDUCED),
                        repr(FAKE_OUTPUTS)], capture_output=True, text=True, env=_env(), timeout=120)
    assert p.returncode == code, p.stderr
    assert "Traceback" not in p.stderr
    if word:
        assert f"{word}: completed stages are kept" in p.stderr
    assert not stamp.exists()                                     # the old stamp went before the first write
    for rel, text in FAKE_OUTPUTS.items():                        # every file there is whole
        assert (tmp_path / rel).read_text() == text
    left = _temps(tmp_path)
    if sig == signal.SIGKILL:
        assert len(left) == 1 and left[0].startswith("tables/.a.csv."), left  # nothing could clean up
    else:
        assert left == []

    logs: list[str] = []
    assert pipeline.run_stage("model", study, tmp_path, log=logs.append)
    assert _temps(tmp_path) == []
    st = json.loads(stamp.read_text())
    assert sorted(st["outputs"]) == sorted(FAKE_OUTPUTS)
    assert pipeline.run_stage("model", study, tmp_path) is False  # repaired: up to date now
    if sig == signal.SIGKILL:
        assert any("removed tables/.a.csv." in m for m in logs), logs


def test_stale_temps_are_removed_even_when_the_stage_is_up_to_date(tmp_path, monkeypatch):
    # a SIGKILL during a --force rewrite of identical bytes: the old outputs still match
    study = load_config(REDUCED)
    _fake_stage(monkeypatch)
    pipeline.run_stage("model", study, tmp_path)
    junk = tmp_path / "tables" / ".a.csv.k3j2h1g0.tmp"
    junk.write_text("a\n")
    other = tmp_path / "tables" / ".claims.csv.k3j2h1g0.tmp"  # another stage's: not ours to remove
    other.write_text("x")
    assert pipeline.run_stage("model", study, tmp_path) is False
    assert not junk.exists() and other.exists()


def _wait_for(pred, proc: subprocess.Popen, what: str, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            pytest.fail(f"child exited ({proc.returncode}) before {what}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.005)


def _maps(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see the child's imports")
def test_sigint_during_start_up_is_an_interrupt_not_a_traceback(tmp_path):
    # the moment numpy's extension is mapped the child is importing the heavy modules
    proc = subprocess.Popen([sys.executable, "-m", "verify", "run", "model", "--config", str(REDUCED),
                             "--out", str(tmp_path)], stderr=subprocess.PIPE, text=True, env=_env(),
                            cwd=ROOT)
    _wait_for(lambda: "_multiarray_umath" in _maps(proc.pid), proc, "numpy was loaded")
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not (tmp_path / ".stamps" / "model.json").exists()
    assert _temps(tmp_path) == []


def test_sigint_during_import_of_a_heavy_module_is_an_interrupt():
    # deterministic: KeyboardInterrupt raised by the first `import pandas`
    child = textwrap.dedent("""
        import builtins, os, signal, sys
        real = builtins.__import__
        def imp(name, *a, **k):
            if name == "pandas":
                os.kill(os.getpid(), signal.SIGINT)
            return real(name, *a, **k)
        builtins.__import__ = imp
        from verify.__main__ import main
        sys.exit(main(["list"]))
    """)
    p = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, env=_env(), timeout=60)
    assert p.returncode == 130, p.stderr
    assert p.stderr.startswith("interrupted") and "Traceback" not in p.stderr


def test_sigterm_while_the_real_stage_computes_leaves_no_stamp(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "verify", "run", "model", "--config", str(REDUCED),
                             "--out", str(tmp_path)], stderr=subprocess.PIPE, text=True, env=_env(),
                            cwd=ROOT)
    line = proc.stderr.readline()  # "[model] running", printed just before the stage starts
    assert line.startswith("[model] running"), line
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 143, err
    # (a library interrupted mid-import may warn first, e.g. matplotlib's "Unable to import Axes3D")
    assert any(ln.startswith("terminated") for ln in err.splitlines()) and "Traceback" not in err, err
    assert not (tmp_path / ".stamps").exists() or not (tmp_path / ".stamps" / "model.json").exists()
    assert _temps(tmp_path) == []
