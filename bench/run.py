"""All benchmarks: ``make bench``. Prints tables and ends with one key=value line.

1. ``bench/bench_simulate.py --compile``: the batched simulator against
   ``control.input_output_response`` and ``solve_ivp`` on the same closed loop, and the
   compiled simulator's cold compile.
2. ``bench/bench_montecarlo.py``: Monte Carlo runs per second serially, on 1 and
   on 2 Dask workers, scaling efficiency, task overhead, where a step's time goes.
3. ``bench/bench_designs.py``: the design issue's acceptance runs (every tuned design on seeds
   the study never uses; the recommended design against each baseline, the sine's target).
4. ``bench/bench_sine_floor.py``: whether any tuned linear family reaches the sine's target in
   the design model, the problem relaxed step by step, beside the alpha-known limit.
5. ``bench/bench_estimator_cost.py``: what the estimate of alpha costs the adaptive designs in
   simulation (as run against the estimator frozen at the true alpha), with and without the
   start-up trajectory.
6. ``bench/bench_qsr_cost.py``: what the QSR condition costs a design solve (with and without
   it, alternated in one process).
7. ``bench/bench_square_smoother.py``: what the linear designs' jump blend buys on the square
   pulse, and the torque it asks, for several durations (against the jump as a step, the same seeds).
8. ``bench/bench_predict.py``: the design model's one-off predictions (the design stage's
   exchange grid, the gate's re-derivation), the code before its speed-up against now,
   alternated in one process, with a check that both give the same numbers to the bit.
9. The whole job: wall time of a cold ``make report`` (outputs removed, .venv in
   place) and of a warm one (nothing changed), with the per-stage breakdown
   taken from the stage runner's log, and the time per sweep point.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _kv(line: str) -> dict[str, str]:
    return dict(tok.split("=", 1) for tok in line.split() if "=" in tok)


def _script(name: str, prefix: str) -> dict[str, str]:
    """Run bench/<name>, print what it prints, return the key=value pairs of its last line that
    starts with ``prefix``."""
    out = subprocess.run([sys.executable, str(ROOT / "bench" / name)], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    print()
    print(out.stdout, end="")
    last = [ln for ln in out.stdout.splitlines() if ln.startswith(prefix)]
    return _kv(last[-1]) if last else {}


def bench_simulator() -> dict[str, str]:
    script = ROOT / "bench" / "bench_simulate.py"
    if not script.exists():
        print("bench_simulate.py missing: simulator benchmark skipped")
        return {}
    out = subprocess.run([sys.executable, str(script), "--compile"], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    print(out.stdout, end="")
    last = [ln for ln in out.stdout.splitlines() if "=" in ln]
    return _kv(last[-1]) if last else {}


def bench_montecarlo() -> dict[str, str]:
    kv = _script("bench_montecarlo.py", "mc_")
    if kv:
        print(f"montecarlo: serial {kv['mc_runs_per_s_serial']} runs/s, 1 worker {kv['mc_runs_per_s_1w']}, "
              f"2 workers {kv['mc_runs_per_s_2w']} (efficiency {float(kv['mc_efficiency_2w']):.0%}, "
              f"CPU-time efficiency {float(kv['mc_cpu_efficiency_2w']):.0%}), task overhead "
              f"{kv['mc_task_overhead_ms']} ms ({kv['mc_task_overhead_pct']} %)")
    return kv


def bench_designs() -> dict[str, str]:
    return _script("bench_designs.py", "designs_")


def bench_sine_floor() -> dict[str, str]:
    return _script("bench_sine_floor.py", "sinefloor_")


def bench_estimator_cost() -> dict[str, str]:
    return _script("bench_estimator_cost.py", "estcost_")


def bench_qsr_cost() -> dict[str, str]:
    return _script("bench_qsr_cost.py", "qsrcost_")


def bench_square_smoother() -> dict[str, str]:
    return _script("bench_square_smoother.py", "blend_")


def bench_predict() -> dict[str, str]:
    return _script("bench_predict.py", "predict_")


def bench_report(config: str = "configs/paper.toml") -> dict[str, str]:
    tmp = Path(tempfile.mkdtemp(prefix="bench_report_"))
    try:
        cmd = ["make", "--no-print-directory", "report", f"CONFIG={config}", f"REPORTS={tmp}"]
        t0 = time.perf_counter()
        cold = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
        t_warm = time.perf_counter() - t0
        stages = re.findall(r"\[(\w+)\] wrote \d+ file\(s\) in ([\d.]+) s", cold.stderr)
        print(f"\nmake report, {config}: cold {t_cold:.2f} s, warm {t_warm:.3f} s")
        # make runs two stages at a time, so stage times overlap: show each
        # stage's own time and the sum against the wall time
        print(f"{'stage':<14}{'seconds':>9}")
        for name, sec in stages:
            print(f"{name:<14}{float(sec):>9.2f}")
        total = sum(float(s) for _, s in stages)
        print(f"sum of stage times {total:.2f} s in {t_cold:.2f} s wall (make -j2; the rest is "
              "process start-up and imports, ~1.5 s per stage)")
        kv = {"cold_report_s": f"{t_cold:.2f}", "warm_report_s": f"{t_warm:.3f}"}
        sweep = dict(stages).get("sweep")
        csv = tmp / "tables" / "sweep.csv"
        if sweep and csv.exists():
            n_rows = sum(1 for _ in csv.open()) - 1
            # a row is one alpha x reading x controller x reference point
            kv["ms_per_sweep_point"] = f"{1e3 * float(sweep) / n_rows:.2f}"
        return kv
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    kv: dict[str, str] = {}
    kv.update(bench_simulator())
    kv.update(bench_montecarlo())
    kv.update(bench_designs())
    kv.update(bench_sine_floor())
    kv.update(bench_estimator_cost())
    kv.update(bench_qsr_cost())
    kv.update(bench_square_smoother())
    kv.update(bench_predict())
    kv.update(bench_report())
    print("\n" + " ".join(f"{k}={v}" for k, v in kv.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
