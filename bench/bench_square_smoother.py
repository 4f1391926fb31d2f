"""What a jump smoother in the reference path would buy on the square pulse (issue 18).

    .venv/bin/python bench/bench_square_smoother.py [--seeds 8] [--first-seed 900001]

The square pulse's jumps are not differentiated (design.simulate.reference: r_dot = r_ddot = 0),
so the feedforward gives them nothing and each jump is the feedback's step response, which the
noise budgets keep slow. A 2-DOF controller can shape the jump inside its reference path: track
r_f = r - eps with eps'' + 2 w_f eps' + w_f^2 eps = 0 for a smooth r (transparent to the sine,
whose r, r_dot, r_ddot the controller is given) and eps jumping with r. After the pulse's jump
at t = 10 s (1 -> 0 rad), r_f = (1 + w_f s) exp(-w_f s), s = t - 10, with r_f' and r_f'' fed to the
feedforward (the link's inverse and d(r_f'; alpha_hat)). The feedback loop is untouched, so every
certificate of the committed designs holds as it is.

This bench does not change a design: it runs each committed linear design
(``reports/tables/design.json``; ``make report`` first) on the shaped reference (given to the
simulator as a custom reference) and measures the study's metric against the *raw* square
(mean |r - theta| for t >= 2 s), on the acceptance grid of bench/bench_designs.py (alpha in
{-1, -0.5, 0, 0.5, 1}, ``--seeds`` seeds each, noise on theta or on tau), for several w_f, beside the
unshaped run of the same seeds (the ratio). It prints the clean run's peak total torque and hub
rate after the jump (feedforward and feedback: the actuator's), against the study's step
budgets (design.torque_peak_max, design.rate_peak_max). The designs were not tuned with a smoother;
tuning w_f with them (and giving it to every family) is the design change this measures the room for.
The last line holds key=value pairs.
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
from design.simulate import RefSample, reference, simulate  # noqa: E402
from verify.study.metrics import metric_window  # noqa: E402

#: Bandwidths of the smoother tried [rad/s]; None is the square as the study runs it.
OMEGAS = (None, 2.0, 3.0, 4.0, 6.0)
#: The pulse's jump inside the metric's window [s] (1 on [0, 10), 0 on [10, 20)).
EDGE_S = 10.0


def shaped(t: np.ndarray, w: float | None) -> RefSample:
    """The square with its jump at :data:`EDGE_S` smoothed at bandwidth ``w`` [rad/s] (module docstring)."""
    raw = reference("square", t)
    if w is None:
        return RefSample(raw.r, raw.r_dot, raw.r_ddot)
    s = np.clip(t - EDGE_S, 0.0, None)
    on, e = t >= EDGE_S, np.exp(-w * s)
    return RefSample(np.where(on, (1.0 + w * s) * e, raw.r), np.where(on, -w**2 * s * e, 0.0),
                     np.where(on, -w**2 * (1.0 - w * s) * e, 0.0))


def evaluate(study, label: str, designs: dict, w: float | None, seeds: int, first_seed: int) -> dict:
    """Worst-alpha metric against the raw square per reading, diverged runs, the clean peaks."""
    sim0 = study.simulation
    t = np.arange(int(round(sim0.horizon_s * sim0.sample_rate_hz)) + 1) / sim0.sample_rate_hz
    raw, ref = reference("square", t).r, shaped(t, w)
    ctrl, model = registry.build(study, label, designs), registry.model_for(study, label)
    win = metric_window(sim0)
    out = {}
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        clean = simulate(model, ctrl, np.asarray(ALPHAS), ref, sim0, noise=False)
        after = (t >= EDGE_S) & (t < EDGE_S + 4.0)
        out["peak_tau"] = float(np.max(np.abs(clean.tau[:, after])))
        out["peak_rate"] = float(np.max(np.abs(clean.theta_dot[:, after])))
        for reading in ("theta", "torque"):
            sim = dataclasses.replace(sim0, noise_on=reading)
            worst, div = -math.inf, 0
            for i, a in enumerate(ALPHAS):
                s = first_seed + i * seeds + np.arange(seeds)
                res = simulate(model, ctrl, np.full(seeds, a), ref, sim, noise=True, seeds=s)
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
    print(f"square pulse, worst-alpha mean |r - theta| for t >= 2 s [rad] against the raw square (diverged "
          f"runs) on {n} runs per cell, seeds {args.first_seed}..{args.first_seed + n - 1}; ratio = shaped / "
          f"unshaped on the same seeds; peaks of the clean run after the jump (budgets {spec.torque_peak_max:g} "
          f"N m, {spec.rate_peak_max:g} rad/s)")
    print(f"{'design':16s} {'w_f':>5s} {'square/theta':>17s} {'ratio':>6s} {'square/torque':>17s} {'ratio':>6s} "
          f"{'peak tau':>9s} {'peak rate':>9s}")
    kv = {}
    for lab in labels:
        base = None
        for w in OMEGAS:
            r = evaluate(study, lab, designs, w, args.seeds, args.first_seed)
            base = base or r
            rt, rq = r["theta"][0] / base["theta"][0], r["torque"][0] / base["torque"][0]
            print(f"{lab:16s} {'off' if w is None else f'{w:g}':>5s} {r['theta'][0]:11.4f} ({r['theta'][1]:2d}) "
                  f"{rt:6.3f} {r['torque'][0]:11.4f} ({r['torque'][1]:2d}) {rq:6.3f} {r['peak_tau']:9.2f} "
                  f"{r['peak_rate']:9.2f}", flush=True)
            key = f"smoother_{lab.replace('/', '_')}_{'off' if w is None else f'w{w:g}'}"
            kv[f"{key}_theta"] = f"{r['theta'][0]:.4f}"
            kv[f"{key}_torque"] = f"{r['torque'][0]:.4f}"
            kv[f"{key}_peak_tau"] = f"{r['peak_tau']:.2f}"
    print(f"({time.perf_counter() - t0:.1f} s)")
    print(" ".join(f"{k}={v}" for k, v in kv.items()))


if __name__ == "__main__":
    main()
