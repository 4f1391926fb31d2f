"""What the jump blend of the linear designs buys on the square pulse, and what it costs (issue 18).

    .venv/bin/python bench/bench_square_smoother.py [--seeds 8] [--first-seed 900001]

The square pulse's jump at t = 10 s (1 -> 0 rad) reaches a controller without one as a step of
its reference: the feedforward gives it nothing (r_dot = r_ddot = 0 there) and the jump is the
feedback's step response, which the noise budgets keep slow. The linear designs blend it instead
(``design.jump_blend_s``, design/startup.py "Jumps"): they track, and feed forward, a quintic
blend from where their reference was onto theta_d over jump_T. The feedback loop is untouched, so
every certificate holds whatever jump_T is.

This bench runs each committed linear design (``reports/tables/design.json``, tuned with the
config's jump_T; ``make report`` first) with its feedback as designed and the blend's duration
varied -- off (the jump as a step, the study before the blend), 0.5, 1, 1.5, 2 s -- and measures
the study's metric (mean |theta_d - theta| for t >= 2 s) on the acceptance grid of
bench/bench_designs.py (alpha in {-1, -0.5, 0, 0.5, 1}, ``--seeds`` seeds each, noise on theta or
on tau), each beside the blend off on the same seeds (the ratio). It prints the clean run's peak
total torque (feedforward and feedback: the actuator's) and hub rate after the jump, against the
study's step budgets (design.torque_peak_max, design.rate_peak_max): a shorter blend keeps less
error and asks more torque. Only the config's jump_T is the one the designs were tuned with. The
last line holds key=value pairs.
"""

from __future__ import annotations

import argparse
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
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402
from bench_designs import ALPHAS  # noqa: E402  (the acceptance grid, the same runs)

from design import registry  # noqa: E402
from design.params import load_config  # noqa: E402
from design.simulate import reference, simulate  # noqa: E402
from verify.study.metrics import metric_window  # noqa: E402

#: Durations of the blend tried [s]; 0 is the jump as a step.
DURATIONS = (0.0, 0.5, 1.0, 1.5, 2.0)
#: The pulse's jump inside the metric's window [s] (1 on [0, 10), 0 on [10, 20)).
EDGE_S = 10.0


def evaluate(study, label: str, designs: dict, jump_T: float, seeds: int, first_seed: int) -> dict:
    """Worst-alpha square metric per reading, diverged runs, the clean run's peaks after the jump."""
    st = dataclasses.replace(study, design=dataclasses.replace(study.design, jump_blend_s=jump_T))
    sim0 = st.simulation
    t = np.arange(int(round(sim0.horizon_s * sim0.sample_rate_hz)) + 1) / sim0.sample_rate_hz
    raw = reference("square", t).r
    ctrl, model = registry.build(st, label, designs), registry.model_for(st, label)
    win = metric_window(sim0)
    out = {}
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        clean = simulate(model, ctrl, np.asarray(ALPHAS), "square", sim0, noise=False)
        after = (t >= EDGE_S) & (t < EDGE_S + 4.0)
        out["peak_tau"] = float(np.max(np.abs(clean.tau[:, after])))
        out["peak_rate"] = float(np.max(np.abs(clean.theta_dot[:, after])))
        for reading in ("theta", "torque"):
            sim = dataclasses.replace(sim0, noise_on=reading)
            worst, div = -math.inf, 0
            for i, a in enumerate(ALPHAS):
                s = first_seed + i * seeds + np.arange(seeds)
                res = simulate(model, ctrl, np.full(seeds, a), "square", sim, noise=True, seeds=s)
                m = np.mean(np.abs(raw[None, :] - res.theta)[:, win], axis=1)
                ok = ~res.diverged
                worst = max(worst, float(np.mean(m[ok])) if ok.any() else math.inf)
                div += int(res.diverged.sum())
            out[reading] = (worst, div)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=900001)
    args = ap.parse_args()
    if args.seeds < 1:
        raise SystemExit(f"--seeds must be >= 1, got {args.seeds}")
    t0 = time.perf_counter()
    study = load_config(ROOT / "configs" / "paper.toml")
    designs = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())
    labels = sorted(k for k in designs["designs"] if k.startswith(("baseline/", "adaptive/")))
    n = len(ALPHAS) * args.seeds
    spec = study.design
    print(f"square pulse, worst-alpha mean |theta_d - theta| for t >= 2 s [rad] (diverged runs) on {n} runs "
          f"per cell, seeds {args.first_seed}..{args.first_seed + n - 1}; ratio = with the blend / without, on the "
          f"same seeds; designs tuned with jump_T = {spec.jump_blend_s:g} s; peaks of the clean run after the jump "
          f"(budgets {spec.torque_peak_max:g} N m, {spec.rate_peak_max:g} rad/s)")
    print(f"{'design':16s} {'jump_T':>6s} {'square/theta':>17s} {'ratio':>6s} {'square/torque':>17s} {'ratio':>6s} "
          f"{'peak tau':>9s} {'peak rate':>9s}")
    kv = {}
    for lab in labels:
        base = None
        for w in DURATIONS:
            r = evaluate(study, lab, designs, w, args.seeds, args.first_seed)
            base = base or r
            rt, rq = r["theta"][0] / base["theta"][0], r["torque"][0] / base["torque"][0]
            print(f"{lab:16s} {'off' if w == 0 else f'{w:g}':>6s} {r['theta'][0]:11.4f} ({r['theta'][1]:2d}) "
                  f"{rt:6.3f} {r['torque'][0]:11.4f} ({r['torque'][1]:2d}) {rq:6.3f} {r['peak_tau']:9.2f} "
                  f"{r['peak_rate']:9.2f}", flush=True)
            key = f"blend_{lab.replace('/', '_')}_{'off' if w == 0 else f'T{w:g}'}"
            kv[f"{key}_theta"] = f"{r['theta'][0]:.4f}"
            kv[f"{key}_torque"] = f"{r['torque'][0]:.4f}"
            kv[f"{key}_peak_tau"] = f"{r['peak_tau']:.2f}"
    print(f"({time.perf_counter() - t0:.1f} s)")
    print(" ".join(f"{k}={v}" for k, v in kv.items()))


if __name__ == "__main__":
    main()
