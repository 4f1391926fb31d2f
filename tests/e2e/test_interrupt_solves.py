"""SIGINT and SIGTERM inside the design and fuzzy stages' IPOPT solves (issue 22).

The audit's trials: casadi caught the interrupt inside IPOPT and the stage carried
on, wrote another design with a valid stamp and exited 0. Here a real signal is sent
to ``python -m verify run <stage>`` the moment one of its IPOPT solves has started
(the child marks each solve's start on stderr); the stage must exit 130 (SIGINT) or
143 (SIGTERM) within 2 s, writing no table and no stamp, and the run resumed
afterwards must give the tables of a clean run byte for byte -- the committed golden
tables of the reduced study (``tests/data/reduced_tables``, made by ``make golden``
from scratch in a fresh process, with the same pinned OpenBLAS kernel).
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"
GOLDEN = ROOT / "tests" / "data" / "reduced_tables"
#: The requirement: a signal stops any stage within this [s].
LIMIT_S = 2.0


def _has_avx2() -> bool:
    try:
        return platform.machine() in ("x86_64", "AMD64") and "avx2" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


pytestmark = pytest.mark.skipif(not _has_avx2(), reason="compared with the golden tables, made with "
                                "OpenBLAS's Haswell kernel (x86-64 with AVX2)")

# The CLI, with every IPOPT solve announced on stderr as it starts (from the thread that
# solves, so the solve is running when the line is read).
CHILD = textwrap.dedent("""
    import sys
    from design import interrupts

    real = interrupts.IpoptSolver.__call__

    def announced(self, **kw):
        def solve(**kw2):
            print("SOLVE STARTED", flush=True, file=sys.stderr)
            return self._solver(**kw2)
        return interrupts.call(solve, **kw)

    interrupts.IpoptSolver.__call__ = announced
    from verify.__main__ import _exit, main
    _exit(main(sys.argv[1:]))
""")


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1",
            "OMP_NUM_THREADS": "1", "FLEXSTUDY_SCHEDULER": "serial", "CI": "1"}


def _interrupt(stage: str, out: Path, sig: int, nth: int) -> tuple[int, float, str]:
    """Run ``stage``; send ``sig`` when its ``nth`` IPOPT solve has started; (code, seconds, stderr)."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "run", stage, "--config", str(REDUCED),
                             "--out", str(out)], cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    err, seen = [], 0
    try:
        while seen < nth:
            line = proc.stderr.readline()
            if not line:
                pytest.fail(f"{stage} ended (code {proc.wait()}) before solve {nth}:\n{''.join(err)}")
            err.append(line)
            seen += line.startswith("SOLVE STARTED")
        time.sleep(0.05)
        t0 = time.monotonic()
        proc.send_signal(sig)
        rest = proc.communicate(timeout=120)[1]
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, took, "".join(err) + rest


def _outputs_of(stage: str) -> list[str]:
    return {"design": ["design.json", "design.csv", "design_check.csv"],
            "fuzzy": ["fuzzy_centres.csv", "fuzzy_estimator.csv", "fuzzy_optimisation.csv"]}[stage]


@pytest.mark.parametrize(("stage", "nths"), [("fuzzy", (1, 3)), ("design", (1, 2))])
def test_a_signal_inside_an_ipopt_solve_stops_the_stage_and_the_resumed_run_is_the_clean_one(
        tmp_path, stage, nths):
    out = tmp_path / "rep"
    trials = []
    for sig, code, nth in ((signal.SIGINT, 130, nths[0]), (signal.SIGTERM, 143, nths[1])):
        rc, took, err = _interrupt(stage, out, sig, nth)
        trials.append((sig, rc, took))
        assert rc == code, f"{stage}, {signal.Signals(sig).name}: exit {rc}\n{err[-3000:]}"
        assert took < LIMIT_S, f"{stage}, {signal.Signals(sig).name}: exited after {took:.2f} s"
        assert "Traceback" not in err and "KeyboardInterruptException" not in err, err[-3000:]
        assert not (out / ".stamps" / f"{stage}.json").exists()
        written = [n for n in _outputs_of(stage) if (out / "tables" / n).exists()]
        assert written == [], f"{stage} wrote {written} although interrupted"
        assert not list(out.rglob(".*.tmp"))
    resumed = subprocess.run([sys.executable, "-m", "verify", "run", stage, "--config", str(REDUCED),
                              "--out", str(out)], cwd=ROOT, env=_env(), capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    stamp = json.loads((out / ".stamps" / f"{stage}.json").read_text())
    differ = [n for n in _outputs_of(stage)
              if (out / "tables" / n).read_bytes() != (GOLDEN / n).read_bytes()]
    assert not differ, f"after {trials} the resumed {stage} differs from a clean run in {differ}"
    assert all(f"tables/{n}" in stamp["outputs"] for n in _outputs_of(stage))
