"""Benchmark of the batched closed-loop simulator (issue 4). A script, not a test.

    .venv/bin/python bench/bench_simulate.py [--policy auto|paper|standin] [--repeats 3]
                                             [--baseline-horizon 20] [--candidates]

Measured side by side in one run, for the same sampled closed loop (N = 4
flexible modes, nonlinear disturbance, 1 kHz ZOH, filtered derivative
tau_f = 0.01 s, no noise, sine reference, 20 s):

1. ``design.simulate.simulate`` on a batch of 201 alphas in [-1, 1]
   (best of ``--repeats`` wall times, divided by 201), in the compiled loop
   (``engine="kernel"``, design/kernels, what ``simulate`` uses for the study's
   controllers) and in the numpy loop (``engine="numpy"``, the reference); the
   first compiled call of a fresh process (cache load) and, with ``--compile``, the
   cold compile: a child process with an empty kernel cache simulates every registered
   controller; the compiler's CPU time and the child's (imports and set-up included);
2. ``control.input_output_response`` on a ``control.nlsys`` of the plant, one
   run (alpha = 0.1), called once per sample interval with the held torque
   (python-control cannot simulate a sampled controller in one call), at its
   default solver settings (RK45, rtol 1e-3);
3. ``scipy.integrate.solve_ivp`` (RK45, default tolerances), same loop.

The policy is the paper's hybrid controller from
``design.controllers.make_controller(study, "paper", "hybrid")`` when that
import works (``--policy auto``, the default), otherwise the stand-in of
bench/standin_policy.py; the output says which. ``--candidates`` also times the
other engines tried (bench/simulate_candidates.py). The last line holds
key=value pairs, read by bench/run.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings
from pathlib import Path

# The batch's matrix products are tiny ((17, 10) @ (10, 201)); OpenBLAS's threads cost more than
# they give (measured: engine 0.81 s vs 0.92 s per batch with 1 vs 2 threads). Set before numpy
# loads; an explicit OPENBLAS_NUM_THREADS in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import control  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from standin_policy import StandInHybrid  # noqa: E402

from design.params import SimulationParams, Study  # noqa: E402
from design.plant import FlexibleLink, build_model  # noqa: E402
from design.sensor import derivative_filter_coefficients  # noqa: E402
from design.simulate import RefSample, reference, simulate  # noqa: E402

BATCH = 201
ALPHA_SINGLE = 0.1
REF = "sine"


class ZeroPolicy:
    """tau = 0: times the engine alone."""

    n_states = 0

    def initial_state(self, nb):
        return np.zeros((nb, 0))

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        return np.zeros(theta_m.shape), z


def make_policy(study: Study, which: str):
    """(policy, description)."""
    if which in ("auto", "paper"):
        try:
            from design.controllers import make_controller

            return (make_controller(study, "paper", "hybrid"),
                    'paper hybrid: design.controllers.make_controller(study, "paper", "hybrid")')
        except Exception as exc:  # the stand-in keeps the benchmark running
            if which == "paper":
                raise
            print(f"note: make_controller unavailable ({type(exc).__name__}: {exc}); "
                  "using the stand-in")
    return (StandInHybrid(),
            "stand-in: PD/sliding surface + three 7-set Gaussian fuzzy evaluations + tanh "
            "(bench/standin_policy.py)")


def time_policy_call(policy, nb: int, n: int = 2000) -> float:
    """Seconds per policy call on a batch of nb."""
    rng = np.random.default_rng(0)
    th = rng.uniform(-0.5, 0.5, nb)
    td = rng.uniform(-0.5, 0.5, nb)
    th.flags.writeable = td.flags.writeable = False
    z = policy.initial_state(nb)
    ref = RefSample(0.3, 0.9, -0.3)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            policy(0.0, th, td, ref, z)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def time_ours(model: FlexibleLink, policy, alphas, sim: SimulationParams, repeats: int,
              engine: str | None = None):
    """(best wall s, median wall s, best CPU s, result) over ``repeats`` runs."""
    times, cpu, res = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(model, policy, alphas, REF, sim, engine=engine)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(times), float(np.median(times)), min(cpu), res


_COMPILE_CHILD = """
import dataclasses, resource, time, warnings
t0 = time.perf_counter()
from design import registry
from design.params import Study
from design.simulate import simulate
s = Study()
sim = dataclasses.replace(s.simulation, horizon_s=0.01)
warnings.simplefilter("ignore", RuntimeWarning)
from design.optimise import problem_for
# the tuned designs at their configured starts (any values give the same compiled blocks)
designs = {"designs": {lab: dict(problem_for(s, lab).start) for lab in registry.labels()
                       if registry.spec(lab).reading in registry.TUNED_READINGS}}
for lab in registry.labels():
    simulate(registry.model_for(s, lab), registry.build(s, lab, designs), [0.0, 0.1], "sine", sim,
             engine="kernel")
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(time.perf_counter() - t0, ru.ru_utime + ru.ru_stime)
"""


def compile_time() -> tuple[float, float, float]:
    """(compiler CPU s, whole child CPU s, child wall s) of a fresh process that simulates every
    registered controller with an empty kernel cache: the cold compile a fresh clone pays once."""
    import resource
    import subprocess
    import tempfile

    from design.kernels.build import CACHE_ENV

    with tempfile.TemporaryDirectory() as d:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run([sys.executable, "-c", _COMPILE_CHILD], capture_output=True, text=True, check=True,
                             env={**os.environ, CACHE_ENV: d})
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall, cc_cpu = (float(v) for v in out.stdout.strip().splitlines()[-1].split())
    child_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return cc_cpu, child_cpu, wall


def sampled_loop(model: FlexibleLink, policy, alpha: float, sim: SimulationParams, horizon: float,
                 integrate):
    """The closed loop of design.simulate (noise-free sensor), one run, any interval integrator."""
    fs = sim.sample_rate_hz
    h = 1.0 / fs
    n_steps = round(horizon * fs)
    x = np.zeros(model.n_states)
    z = policy.initial_state(1)
    fa, fb = derivative_filter_coefficients(h, sim.derivative_tau)
    y = np.array([x[model.theta_dot_index]])
    th_prev = None
    for k in range(n_steps):
        thm = np.array([x[0]])
        if k > 0:
            y = fa * y + fb * (thm - th_prev)
        th_prev = thm
        tau, z = policy(k / fs, thm, y.copy(), reference(REF, k / fs), z)
        x = integrate(k * h, (k + 1) * h, x, float(np.asarray(tau)[0]))
    return x


def iosys_integrator(model: FlexibleLink, alpha: float):
    plant = control.nlsys(lambda t, x, u, params: model.rhs(x, u[0], alpha), None,
                          inputs=1, states=model.n_states, name="link")

    def integrate(t0, t1, x, tau):
        resp = control.input_output_response(plant, T=[t0, t1], U=tau, X0=x)
        return resp.states[:, -1]

    return integrate


def ivp_integrator(model: FlexibleLink, alpha: float):
    def integrate(t0, t1, x, tau):
        sol = solve_ivp(lambda t, v: model.rhs(v, tau, alpha), (t0, t1), x, method="RK45")
        return sol.y[:, -1]

    return integrate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", choices=("auto", "paper", "standin"), default="auto")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline-horizon", type=float, default=20.0,
                    help="horizon [s] of the single-run baselines, scaled to 20 s")
    ap.add_argument("--candidates", action="store_true", help="also time the other engines tried")
    ap.add_argument("--compile", action="store_true",
                    help="also measure the kernel's compile time into an empty cache (a child process)")
    args = ap.parse_args(argv)

    study = Study()
    sim = study.simulation
    model = build_model(study.plant, study.disturbance, study.discretisation)
    steps = round(sim.horizon_s * sim.sample_rate_hz)
    alphas = np.linspace(-1.0, 1.0, BATCH)
    policy, desc = make_policy(study, args.policy)
    print(f"closed loop: N = {model.n_modes} modes, {sim.sample_rate_hz:g} Hz ZOH, "
          f"{sim.horizon_s:g} s ({steps} steps), derivative filter {sim.derivative_tau:g} s, "
          f"reference {REF}, no noise")
    print(f"policy: {desc}")
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")

    warnings.simplefilter("ignore", RuntimeWarning)  # diverging runs of a policy are not timed
    t0 = time.perf_counter()
    simulate(model, policy, alphas[:2], REF, dataclasses.replace(sim, horizon_s=0.01))
    t_first = time.perf_counter() - t0  # the compiled loop's first call: cache load (or compile)
    cc_cpu, child_cpu, child_wall = compile_time() if args.compile else (float("nan"),) * 3
    t_pol = time_policy_call(policy, BATCH)
    t_ours, t_ours_med, c_ours, res = time_ours(model, policy, alphas, sim, args.repeats)
    t_np, _, c_np, res_np = time_ours(model, policy, alphas, sim, args.repeats, engine="numpy")
    t_engine, _, c_engine, _ = time_ours(model, ZeroPolicy(), alphas, sim, args.repeats)
    ms_sim = 1e3 * t_ours / BATCH
    ms_np = 1e3 * t_np / BATCH
    ok = np.isfinite(res_np.theta)
    agree = float(np.max(np.abs(res.theta - res_np.theta)[ok], initial=0.0))

    hb = args.baseline_horizon
    scale = sim.horizon_s / hb
    rows = []
    for name, make in (("control.input_output_response", iosys_integrator),
                       ("scipy solve_ivp RK45", ivp_integrator)):
        t0, c0 = time.perf_counter(), time.process_time()
        x_b = sampled_loop(model, policy, ALPHA_SINGLE, sim, hb, make(model, ALPHA_SINGLE))
        rows.append((name, time.perf_counter() - t0, time.process_time() - c0, x_b))
    short = dataclasses.replace(sim, horizon_s=hb)
    x_ours = simulate(model, policy, [ALPHA_SINGLE], REF, short).x_final[0]

    print()
    print(f"{'engine':<34}{'runs':>6}{'horizon s':>11}{'wall s':>9}{'ms / 20 s sim':>15}"
          f"{'CPU ms/sim':>12}{'speedup':>9}{'max|dx| vs ours':>17}")
    print(f"{'design.simulate (compiled kernel)':<34}{BATCH:>6}{sim.horizon_s:>11g}{t_ours:>9.3f}"
          f"{ms_sim:>15.3f}{1e3 * c_ours / BATCH:>12.3f}{'1':>9}{'-':>17}")
    print(f"{'design.simulate (numpy loop)':<34}{BATCH:>6}{sim.horizon_s:>11g}{t_np:>9.3f}"
          f"{ms_np:>15.3f}{1e3 * c_np / BATCH:>12.3f}{ms_np / ms_sim:>9.2f}{agree:>17.2e}")
    speed = {}
    for name, wall, cpu, x_b in rows:
        per_sim = 1e3 * wall * scale
        speed[name] = per_sim / ms_sim
        print(f"{name:<34}{1:>6}{hb:>11g}{wall:>9.3f}{per_sim:>15.1f}{1e3 * cpu * scale:>12.1f}"
              f"{speed[name]:>9.0f}{np.abs(x_b - x_ours).max():>17.2e}")
    print()
    print(f"compiled kernel: first call in this process {t_first:.2f} s (cache load or compile); "
          f"cold compile (empty cache, every registered controller simulated in a fresh process): "
          f"compiler {cc_cpu:.1f} s CPU, the whole process {child_cpu:.1f} s CPU, {child_wall:.1f} s wall"
          + ("" if args.compile else " (--compile)"))
    print(f"split of the numpy loop: policy {1e6 * t_pol:.1f} us/call x {steps + 1} calls = "
          f"{1e3 * t_pol * (steps + 1) / BATCH:.2f} ms/sim; engine alone (tau = 0 policy) "
          f"{1e3 * t_engine / BATCH:.2f} ms/sim wall, {1e3 * c_engine / BATCH:.2f} CPU; "
          f"median of {args.repeats} full runs "
          f"{1e3 * t_ours_med / BATCH:.2f} ms/sim; diverged runs in the batch: "
          f"{int(res.diverged.sum())}/{BATCH}")
    if args.candidates:
        from simulate_candidates import run_candidates

        run_candidates(model, policy, alphas, sim, t_ours)
    pol_key = "paper_hybrid" if "paper hybrid" in desc else "standin"
    print(f"ms_per_sim={ms_sim:.3f} numpy_ms_per_sim={ms_np:.3f} kernel_vs_numpy={ms_np / ms_sim:.2f} "
          f"kernel_first_call_s={t_first:.2f} kernel_compile_cpu_s={cc_cpu:.1f} "
          f"cold_process_cpu_s={child_cpu:.1f} "
          f"speedup_vs_input_output_response={speed['control.input_output_response']:.0f} "
          f"speedup_vs_solve_ivp={speed['scipy solve_ivp RK45']:.0f} batch={BATCH} steps={steps} "
          f"policy={pol_key} engine_ms_per_sim={1e3 * t_engine / BATCH:.3f} "
          f"policy_us_per_call={1e6 * t_pol:.1f} cpu_ms_per_sim={1e3 * c_ours / BATCH:.3f} "
          f"blas_threads={os.environ.get('OPENBLAS_NUM_THREADS')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
