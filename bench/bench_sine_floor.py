"""Can any tuned linear family reach the design issue's sine target? (issue 18)

    .venv/bin/python bench/bench_sine_floor.py

The issue asks for a worst-alpha mean |e| on the sine of at most 0.04 rad under either noise
reading. This bench asks the design model (the loop that runs, linearised: design.sampled_loop)
what the tracking families can reach there at best, with the estimate of alpha converged (the
adaptive designs' "known" feedforward: their most optimistic reading), by relaxing the problem
step by step:

1. the study's problem (``configs/paper.toml``) from rest (its start-up trajectory off): mean of the
   four cells' worst-alpha metric;
2. the objective on the sine alone (``weight_square = 0``: the mean of its two noise readings'
   worst-alpha metrics, so one reading may rise as the other falls), the same limits;
3. the sine alone with every budget 20x the study's (rms torque and rate, step peaks) and the
   decay margin 0.001 1/s: in effect only stability and the noise stay;
4. as 3, on the worst alpha alone (grid and check grid that alpha): what a feedback scheduled on
   a converged estimate could reach there at best -- if it is no better than 3, scheduling the
   feedback on alpha cannot lower the worst alpha's error;
5. as 3, with the study's start-up trajectory from rest onto theta_d (``design.start_blend_s``, 2 s,
   design/startup.py; 2 s where the config has none); with it the design model also carries the
   torque error of the estimator's learning (design.adaptive.learning_torque).
   bench/bench_estimator_cost.py measures what the estimate of alpha costs in simulation.

Beside them, the alpha-known limit at the worst alpha of the sine row (verify.study.limit: the
best LTI controller of any order for that alpha alone, stationary noise, the reference cancelled
exactly, with the study's torque and rate budgets and with the relaxed ones), as a metric
(sqrt(2/pi) rms). The families start from the committed designs (``reports/tables/design.json``;
``make report`` first) and each later problem from the one before's optimum (feasible for it: every
step only relaxes the one before). The last line holds key=value pairs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design import registry  # noqa: E402
from design.optimise import problem_for, solve  # noqa: E402
from design.params import load_config  # noqa: E402
from verify.study.limit import MEAN_ABS_PER_RMS, budget_limit  # noqa: E402

#: The issue's target on the sine's worst-alpha mean |e| [rad].
SINE_TARGET = 0.04
#: Factor on every budget of the relaxed problem, and its decay margin [1/s].
RELAX, RELAXED_DECAY = 20.0, 1e-3
#: The start-up trajectory of the last row where the config has none [s].
START_UP_S = 2.0
FAMILIES = ("pid", "lqg")


def _verdict(x: float) -> str:
    return ("reachable" if x <= SINE_TARGET else "not reachable") + f" ({x:.4f}, ratio {x / SINE_TARGET:.2f})"


def _problems(study):
    d = study.design
    relaxed = dataclasses.replace(
        d, weight_square=0.0, torque_rms_max=RELAX * d.torque_rms_max, rate_rms_max=RELAX * d.rate_rms_max,
        torque_peak_max=RELAX * d.torque_peak_max, rate_peak_max=RELAX * d.rate_peak_max,
        decay_margin=RELAXED_DECAY)
    return (("study's problem, from rest", d), ("sine only", dataclasses.replace(d, weight_square=0.0)),
            (f"sine only, budgets x{RELAX:g}, decay {RELAXED_DECAY:g}", relaxed))


def main() -> dict:
    warnings.simplefilter("ignore")
    study = load_config(ROOT / "configs" / "paper.toml")
    start_s = study.design.start_blend_s or START_UP_S
    study = dataclasses.replace(study, design=dataclasses.replace(study.design, start_blend_s=0.0,
                                                                          jump_blend_s=0.0))
    committed = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())["designs"]
    print("worst-alpha sine metric of the design model (alpha known to the feedforward; with the start-up, "
          "plus the torque error of the estimator's learning) [rad]; "
          f"target {SINE_TARGET:g}; noise rms: the angle noise's part of e alone at that alpha [rad]")
    print(f"{'design':<14} {'problem':<40} {'sine/theta':>10} {'sine/torque':>11} {'worst alpha':>11} "
          f"{'noise rms':>9} {'status':<16} {'s':>6}")
    floor = math.inf
    worst_alpha = -1.0
    out: dict = {}
    for fam in FAMILIES:
        label = f"adaptive/{fam}"
        problems = list(_problems(study))
        relaxed = problems[-1][1]
        problems.append(("as above, the worst alpha alone", relaxed))
        problems.append((f"row 3 with a {start_s:g} s start-up",
                         dataclasses.replace(relaxed, start_blend_s=start_s)))
        a_w, start = -1.0, committed.get(label)
        for name, spec in problems:
            st = dataclasses.replace(study, design=spec)
            t0 = time.perf_counter()
            # each problem from the last one's optimum, which is feasible for it (every step only
            # relaxes): a row above its predecessor would be the local solver's failure, not the model's
            problem = problem_for(st, label, start)
            if name.endswith("alone"):
                problem = dataclasses.replace(problem, alphas=(a_w,), check_alphas=(a_w,))
            d = solve(problem, registry.model_for(st, label), st.simulation, st.plant.J_rigid)
            start = dict(d.values)
            s_theta, s_tau = d.cells[("sine", "theta")], d.cells[("sine", "torque")]
            a_w = max(d.predictions, key=lambda a: d.predictions[a]["metric_sine_theta"])
            rms = d.predictions[a_w]["rms_e_sine_theta"]  # the angle noise's part of e alone, rms
            print(f"{label:<14} {name:<40} {s_theta:>10.4f} {s_tau:>11.4f} {a_w:>11g} {rms:>9.4f} {d.status[:16]:<16} "
                  f"{time.perf_counter() - t0:>6.1f}")
            if name.endswith("alone"):
                out[f"one_alpha_{fam}"] = s_theta
            if name.endswith("start-up"):
                out[f"start_up_{fam}"] = s_theta
            if name.startswith("sine only, budgets"):
                out[f"floor_{fam}"] = s_theta
                if s_theta < floor:
                    floor, worst_alpha = s_theta, a_w
    model = registry.model_for(study, "adaptive/pid")
    P = study.simulation.power_of("theta")
    d = study.design
    lim = budget_limit(model, worst_alpha, P, d.torque_rms_max, d.rate_rms_max, "theta")
    lim_r = budget_limit(model, worst_alpha, P, RELAX * d.torque_rms_max, RELAX * d.rate_rms_max, "theta")
    print(f"alpha-known limit at alpha = {worst_alpha:g} (any LTI order, that alpha alone, stationary): "
          f"{MEAN_ABS_PER_RMS * lim.rms_e:.4f} rad with the study's budgets, "
          f"{MEAN_ABS_PER_RMS * lim_r.rms_e:.4f} with budgets x{RELAX:g} (noise rms {lim.rms_e:.4f})")
    best_start = min(out[f"start_up_{fam}"] for fam in FAMILIES)
    print(f"sine target {SINE_TARGET:g} rad by the tuned families in the design model, relaxed: from rest "
          f"{_verdict(floor)}; with the {start_s:g} s start-up {_verdict(best_start)}")
    out.update(floor=floor, limit=MEAN_ABS_PER_RMS * lim.rms_e, limit_relaxed=MEAN_ABS_PER_RMS * lim_r.rms_e)
    print("sinefloor_" + " sinefloor_".join(f"{k}={v:.5g}" for k, v in out.items()))
    return out


if __name__ == "__main__":
    main()
