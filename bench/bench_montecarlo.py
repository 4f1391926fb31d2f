"""Benchmark of the Monte Carlo stage (issue 11): runs/s serial, on 1 and on 2 Dask workers.

    .venv/bin/python bench/bench_montecarlo.py [--tasks 4] [--samples-per-task 150] [--horizon 20]

The study is configs/paper.toml's ``[montecarlo]`` set (every run its own plant:
alpha, I_h, EI, rho, tip mass and zeta drawn; noise on; 3 controllers; 20 s at
1 kHz). Measured in one run, on the same tasks:

1. serial: the tasks one after another in this process (controllers built first);
2. a LocalCluster of 1 worker process, then of 2 (one thread each); each cluster
   is started and warmed (one tiny task per worker, so imports and controller
   builds are not timed) before its clock starts.

Printed: runs/s each way, scaling efficiency ``rate(2) / (2 rate(1))`` (and against
serial), the CPU-time efficiency (a task's CPU time on 1 worker over on 2: what
the efficiency would be if nothing else used the cores), task overhead (wall on
1 worker minus the time spent inside the tasks, per task), cluster start-up;
then where a step's time goes (policy, per-plant products, the rest) against
the arithmetic of the loop. The last line holds key=value pairs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_simulate import ZeroPolicy  # noqa: E402

from design.params import load_config  # noqa: E402
from design.plant import build_model  # noqa: E402
from design.simulate import simulate_plants  # noqa: E402
from verify.study import montecarlo as M  # noqa: E402


def _study(args):
    s = load_config(args.config)
    mc = dataclasses.replace(s.montecarlo, n_samples=args.tasks * args.samples_per_task,
                             samples_per_task=args.samples_per_task, horizon_s=args.horizon)
    return s.replace(montecarlo=mc)


def time_serial(study, engine: str = "auto", tasks: int | None = None) -> float:
    """Wall time of the first ``tasks`` tasks (default all) in this process, with the simulator
    engine ``engine`` (design.simulate.ENGINES; ``"numpy"`` is the reference loop)."""
    from design.simulate import ENGINE_ENV

    M.cached_controllers(study)  # built once per process, as on a worker
    old = os.environ.get(ENGINE_ENV)
    os.environ[ENGINE_ENV] = engine
    try:
        M.run_task(study, 0, 1)  # the first compiled call (cache load) is not timed
        t0 = time.perf_counter()
        for a, b in M.task_ranges(study.montecarlo)[:tasks]:
            M.run_task(study, a, b)
        return time.perf_counter() - t0
    finally:
        if old is None:
            os.environ.pop(ENGINE_ENV)
        else:
            os.environ[ENGINE_ENV] = old


def timed_task(study, a: int, b: int) -> tuple[float, float, int]:
    """:func:`verify.study.montecarlo.run_task` with its own wall and CPU time, measured on the worker."""
    t0, c0 = time.perf_counter(), time.process_time()
    df = M.run_task(study, a, b)
    return time.perf_counter() - t0, time.process_time() - c0, len(df)


def time_cluster(study, n_workers: int) -> tuple[float, float, float, float]:
    """(wall of the tasks on a warmed LocalCluster, summed in-task wall, summed in-task CPU,
    start-up and warm-up time)."""
    from distributed import Client, wait

    t0 = time.perf_counter()
    cluster = M.local_cluster(n_workers)  # the stage's own local cluster
    client = Client(cluster)
    try:
        tiny = study.replace(montecarlo=dataclasses.replace(study.montecarlo, horizon_s=0.01))
        workers = list(client.scheduler_info()["workers"])
        wait([client.submit(M.run_task, tiny, 0, 1, workers=[w], pure=False) for w in workers])
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        futs = [client.submit(timed_task, study, a, b, pure=False) for a, b in M.task_ranges(study.montecarlo)]
        wait(futs)
        res = [f.result() for f in futs]
        return time.perf_counter() - t1, sum(r[0] for r in res), sum(r[1] for r in res), t_start
    finally:
        client.close()
        cluster.close()


def split(study, nb: int, steps: int = 2000) -> dict[str, float]:
    """ns per run per step of the numpy loop: full, with tau = 0, policies alone, per-plant products."""
    sim = dataclasses.replace(study.simulation, horizon_s=steps / study.simulation.sample_rate_hz)
    ctrls = [c for _, c in M.cached_controllers(study)]
    s = M.draw_samples(study.montecarlo, range(nb))
    plants = [build_model(dataclasses.replace(study.plant, **{k: float(v[j]) for k, v in s.values.items()
                                                               if k != "alpha"}),
                          study.disturbance, study.discretisation) for j in range(nb)]
    a = s.values["alpha"]
    k = len(ctrls)
    out = {}
    warnings.simplefilter("ignore", RuntimeWarning)
    with np.errstate(all="ignore"):
        for name, pols, ms in (("full", ctrls, [plants] * k), ("zero_policy", [ZeroPolicy()] * k, [plants] * k),
                               ("one_plant", ctrls, [[plants[0]] * nb] * k)):
            best = np.inf
            for _ in range(2):
                t0 = time.perf_counter()
                simulate_plants(ms, pols, [a] * k, "sine", sim, noise=True, seeds=[s.noise_seed] * k,
                                on_record=lambda *x: None, engine="numpy")
                best = min(best, time.perf_counter() - t0)
            out[name] = 1e9 * best / steps / (k * nb)
    return out


def plant_construction(study, n: int) -> float:
    """CPU seconds per sample to build the plants of the first ``n`` samples (what a task does
    before it simulates: :func:`verify.study.montecarlo.sample_models`, no simulation; the
    box's one mesh check per process included)."""
    s = M.draw_samples(study.montecarlo, range(n))
    M._checked_box.cache_clear()
    M._model.cache_clear()
    c0 = time.process_time()
    M.sample_models(study, s)
    return (time.process_time() - c0) / n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--tasks", type=int, default=4)
    ap.add_argument("--samples-per-task", type=int, default=500)
    ap.add_argument("--horizon", type=float, default=20.0)
    args = ap.parse_args(argv)
    study = _study(args)
    n_runs = study.montecarlo.n_samples * len(M.cached_controllers(study))
    fs = study.simulation.sample_rate_hz
    n_ctrl = len(M.cached_controllers(study))
    print(f"montecarlo: {args.tasks} tasks x {args.samples_per_task} samples x {n_ctrl} controllers = {n_runs} runs of "
          f"{args.horizon:g} s at {fs:g} Hz, every run its own plant; load average before: "
          f"{os.getloadavg()[0]:.2f} (other processes share these {os.cpu_count()} cores)")
    t_serial = time_serial(study)
    t_numpy = time_serial(study, "numpy", tasks=1) * args.tasks  # the reference loop, one task, scaled
    t1, w1, c1, s1 = time_cluster(study, 1)
    t2, w2, c2, s2 = time_cluster(study, 2)
    load = os.getloadavg()[0]
    r0, r1, r2 = n_runs / t_serial, n_runs / t1, n_runs / t2
    overhead = (t1 - w1) / args.tasks  # scheduling, transfer, result handling: wall not spent in tasks
    task_s = w1 / args.tasks
    print(f"{'mode':<12}{'wall s':>9}{'runs/s':>9}{'in tasks s':>12}{'task CPU s':>12}{'start-up s':>12}")
    print(f"{'serial numpy':<12}{t_numpy:>9.2f}{n_runs / t_numpy:>9.1f}{'-':>12}{'-':>12}{'-':>12}"
          "   (the reference loop, one task timed, scaled)")
    print(f"{'serial':<12}{t_serial:>9.2f}{r0:>9.1f}{'-':>12}{'-':>12}{'-':>12}"
          f"   (compiled kernel: {t_numpy / t_serial:.2f}x the numpy loop)")
    print(f"{'1 worker':<12}{t1:>9.2f}{r1:>9.1f}{w1:>12.2f}{c1:>12.2f}{s1:>12.2f}")
    print(f"{'2 workers':<12}{t2:>9.2f}{r2:>9.1f}{w2:>12.2f}{c2:>12.2f}{s2:>12.2f}")
    eff = r2 / (2 * r1)
    print(f"scaling efficiency at 2 workers: {100 * eff:.1f} % of 2 x 1 worker ({100 * r2 / (2 * r0):.1f} % of "
          f"2 x serial); a task's own wall time grows {w2 / w1:.2f}x on 2 workers (CPU {c2 / c1:.2f}x: shared "
          f"cores, caches and the other load); task overhead {1e3 * overhead:.0f} ms per task of {task_s:.2f} s "
          f"({100 * overhead / task_s:.1f} %); load average after: {load:.2f}")
    t_plant = plant_construction(study, min(100, study.montecarlo.n_samples))
    print(f"plant construction (FE model, modes, mesh check per box; no simulation): {1e3 * t_plant:.2f} ms CPU per "
          f"sample = {1e3 * t_plant / n_ctrl:.2f} ms per run ({n_ctrl} controllers per sample), "
          f"{100 * t_plant * study.montecarlo.n_samples / t_serial:.0f} % of the serial wall time; alone it caps "
          f"a worker at {n_ctrl / t_plant:.0f} runs/s")
    sp = split(study, args.samples_per_task)
    per_run_ms = sp["full"] * fs * args.horizon / 1e6
    print(f"where a step of the numpy loop goes (ns per run per step, batch of 3 x {args.samples_per_task}): "
          f"full {sp['full']:.0f}; "
          f"engine with tau = 0 {sp['zero_policy']:.0f} (so the 3 policies ~{sp['full'] - sp['zero_policy']:.0f}); "
          f"all runs on one plant (one GEMM instead of per-plant contractions) {sp['one_plant']:.0f}")
    # arithmetic of one run per step (N = 4 modes: n = 10 states), counted from the code:
    # per-plant rows 14 x 10 and shared check rows 3 x 10 multiply-adds, the stage combination
    # 10 x 3 and the add of exp(hL) x (10), four forcing evaluations (3 flops + 1 exp each) and
    # ~10 stage operations, the sensor and filter (~5), the divergence check (~6), and the three
    # policies' mean (~90 flops and ~7 exp/tanh: memberships, centre averages, surface, sat)
    flops = 2 * (14 * 10 + 3 * 10 + 10 * 3) + 10 + 4 * 3 + 10 + 5 + 6 + 90
    trans = 4 + 7
    mflop = flops * fs * args.horizon / 1e6
    print(f"arithmetic: ~{flops} flops + ~{trans} exp/tanh per run per step = {mflop:.1f} Mflop per "
          f"{args.horizon:g} s run; measured {per_run_ms:.2f} ms/run = {flops / sp['full']:.2f} Gflop/s. "
          f"Compiled code at ~10 Gflop/s (a fraction of one AVX-512 core's peak) would need "
          f"{mflop / 10:.2f} ms: the engine is {per_run_ms / (mflop / 10):.1f}x from that limit, lost to "
          f"numpy's per-call overhead (~60 array operations per step and block) and to streaming "
          f"every (n, nb) temporary through memory, and ~40 % of it is the controllers")
    print(f"mc_runs_per_s_serial_numpy={n_runs / t_numpy:.1f} mc_kernel_vs_numpy_serial={t_numpy / t_serial:.2f} "
          f"mc_runs_per_s_serial={r0:.1f} mc_runs_per_s_1w={r1:.1f} mc_runs_per_s_2w={r2:.1f} "
          f"mc_efficiency_2w={eff:.3f} mc_cpu_efficiency_2w={c1 / c2:.3f} mc_task_overhead_ms={1e3 * overhead:.0f} "
          f"mc_task_overhead_pct={100 * overhead / task_s:.1f} mc_ns_per_run_step={sp['full']:.0f} "
          f"mc_plant_ms_per_sample={1e3 * t_plant:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
