"""SIGINT and SIGTERM inside the design and fuzzy stages' IPOPT solves and the Monte Carlo's Dask run (issue 22).

The audit's trials: casadi caught the interrupt inside IPOPT and the stage carried
on, wrote another design with a valid stamp and exited 0. Here a real signal is sent
to ``python -m verify run <stage>`` the moment one of its IPOPT solves has started
(the child marks each solve's start on stderr; for the Monte Carlo stage, a second
after its tasks were submitted to a local cluster of worker processes); the stage must exit 130 (SIGINT) or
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

    import distributed
    real_submit = distributed.Client.submit

    def submit(self, *a, **k):  # the Monte Carlo tasks: marked once, a second after they start
        fut = real_submit(self, *a, **k)
        if not getattr(submit, "done", False):
            submit.done = True
            import threading
            threading.Timer(1.0, lambda: print("SOLVE STARTED", flush=True, file=sys.stderr)).start()
        return fut

    distributed.Client.submit = submit

    # the design stage solves in worker processes (which this patch does not reach): each
    # submission is marked a second after it is made, while the workers are inside IPOPT
    import concurrent.futures
    real_pool_submit = concurrent.futures.ProcessPoolExecutor.submit

    def pool_submit(self, *a, **k):
        fut = real_pool_submit(self, *a, **k)
        import threading
        threading.Timer(1.0, lambda: print("SOLVE STARTED", flush=True, file=sys.stderr)).start()
        return fut

    if "design" in sys.argv:
        concurrent.futures.ProcessPoolExecutor.submit = pool_submit
    from verify.__main__ import _exit, main
    _exit(main(sys.argv[1:]))
""")


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1",
            "OMP_NUM_THREADS": "1", "FLEXSTUDY_SCHEDULER": "serial", "CI": "1"}


def _interrupt(stage: str, out: Path, sig: int, nth: int, *extra: str) -> tuple[int, float, str]:
    """Run ``stage``; send ``sig`` when its ``nth`` solve (or Dask submission) has started;
    return (exit code, seconds from the signal to the exit, stderr)."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "run", stage, "--config", str(REDUCED),
                             "--out", str(out), *extra], cwd=ROOT, env=_env(), stderr=subprocess.PIPE,
                            text=True)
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
            "fuzzy": ["fuzzy_centres.csv", "fuzzy_estimator.csv", "fuzzy_optimisation.csv"],
            "montecarlo": ["montecarlo.csv", "montecarlo_quantiles.csv", "montecarlo_summary.csv",
                           "montecarlo_worst_runs.csv", "montecarlo_worstcase.csv"]}[stage]


def _trials(stage: str, out: Path, nths: tuple[int, int], *extra: str) -> list[tuple]:
    """SIGINT at the first mark, SIGTERM at the second (each in a run of its own), then a resumed run."""
    trials = []
    for sig, code, nth in ((signal.SIGINT, 130, nths[0]), (signal.SIGTERM, 143, nths[1])):
        rc, took, err = _interrupt(stage, out, sig, nth, *extra)
        trials.append((signal.Signals(sig).name, rc, round(took, 3)))
        assert rc == code, f"{stage}, {signal.Signals(sig).name}: exit {rc}\n{err[-3000:]}"
        assert took < LIMIT_S, f"{stage}, {signal.Signals(sig).name}: exited after {took:.2f} s"
        assert "Traceback" not in err and "KeyboardInterruptException" not in err, err[-3000:]
        assert not (out / ".stamps" / f"{stage}.json").exists()
        written = [n for n in _outputs_of(stage) if (out / "tables" / n).exists()]
        assert written == [], f"{stage} wrote {written} although interrupted"
        assert not list(out.rglob(".*.tmp"))
    resumed = subprocess.run([sys.executable, "-m", "verify", "run", stage, "--config", str(REDUCED),
                              "--out", str(out), *extra], cwd=ROOT, env=_env(), capture_output=True,
                             text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    stamp = json.loads((out / ".stamps" / f"{stage}.json").read_text())
    differ = [n for n in _outputs_of(stage)
              if (out / "tables" / n).read_bytes() != (GOLDEN / n).read_bytes()]
    assert not differ, f"after {trials} the resumed {stage} differs from a clean run in {differ}"
    assert all(f"tables/{n}" in stamp["outputs"] for n in _outputs_of(stage))
    print(f"{stage}: {trials}; resumed run identical to the clean one")
    return trials


@pytest.fixture(scope="module")
def after_design(tmp_path_factory) -> Path:
    """A report directory whose design stage was interrupted twice inside IPOPT, then resumed."""
    out = tmp_path_factory.mktemp("interrupted") / "rep"
    _trials("design", out, (1, 2))
    return out


def test_a_signal_inside_a_fuzzy_ipopt_solve_stops_the_stage_and_the_resumed_run_is_the_clean_one(tmp_path):
    _trials("fuzzy", tmp_path / "rep", (1, 3))


def test_a_signal_inside_a_design_ipopt_solve_stops_the_stage_and_the_resumed_run_is_the_clean_one(
        after_design):
    assert (after_design / ".stamps" / "design.json").exists()


def test_a_signal_inside_the_dask_computation_stops_the_montecarlo_stage(after_design, tmp_path):
    import shutil

    out = tmp_path / "rep"
    shutil.copytree(after_design, out)
    # a local cluster of worker processes, signalled once the tasks were submitted and run
    _trials("montecarlo", out, (1, 1), "--scheduler", "")
