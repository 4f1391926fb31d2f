"""What the estimate of alpha costs the adaptive designs, in simulation (issue 18).

    .venv/bin/python bench/bench_estimator_cost.py [--seeds 8] [--first-seed 900001]

The adaptive designs feed forward d(theta_d'; alpha_hat) with alpha_hat from the EKF of
design/adaptive.py; their design model takes alpha as known (the "known" feedforward) plus, with
the start-up, the torque error of the estimator's learning along the start-up's trajectory
(design.adaptive.learning_torque), not the estimate's noise. This bench simulates each committed
adaptive design (``reports/tables/design.json``; ``make report`` first) on the acceptance grid of
bench/bench_designs.py (alpha in {-1, -0.5, 0, 0.5, 1},
``--seeds`` noise seeds each from ``--first-seed``, noise on theta or on tau, sine and square
pulse, the study's metric: mean |e| for t >= 2 s) twice: as the study runs it, and with the
estimator frozen at the true alpha (its alpha state set to alpha, alpha's covariance and
cross-covariances 0, random walk 0: the update gain of alpha is then exactly 0, so alpha_hat = alpha
at every sample: the "known" feedforward). The difference is the estimator's
cost: its learning transient from the prior (the interval's midpoint) and its noise. Then the same
without the start-up trajectory of design/startup.py and with it (``design.start_blend_s``, 2 s in the
study: it ends where the metric's window starts; ``--start-up`` for another), the designs not re-tuned;
without the start-up there is no jump blend either (``design.jump_blend_s`` rides on its block).

Printed per design and reading: the worst-alpha cells, the sine under angle noise at every alpha,
the noise-free sine's metric at alpha = -1 (the deterministic part alone), and the diverged runs.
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
from bench_designs import ALPHAS, CELLS  # noqa: E402  (the acceptance grid, the same runs)

from design import registry  # noqa: E402
from design.adaptive import AdaptiveController  # noqa: E402
from design.params import load_config  # noqa: E402
from design.simulate import simulate  # noqa: E402
from design.tracking import _n_start  # noqa: E402
from verify.study.metrics import study_metric  # noqa: E402

#: The start-up of the rows with one [s]: the study's default (configs/paper.toml).
START_UP_S = 2.0
#: Offsets in the EKF's states (design.adaptive.EKF_STATES order) of alpha, P13, P23, P33.
_ALPHA, _COV = 2, (5, 7, 8)


class KnownAlpha(AdaptiveController):
    """``base`` with its estimator frozen at ``alpha`` (module docstring)."""

    def __init__(self, base: AdaptiveController, alpha: float) -> None:
        super().__init__(base.feedback, base.J_ff, base.disturbance,
                         dataclasses.replace(base.ekf, alpha_drift=0.0), name=f"{base.label}_known",
                         kind=base.kind, gains=base.gains, inverse=base.inverse, startup=base.startup)
        self.alpha = float(alpha)

    def initial_state(self, nb: int) -> np.ndarray:
        z = super().initial_state(nb)
        i = _n_start(self.startup) + self.feedback.n_states
        z[:, i + _ALPHA] = self.alpha
        for j in _COV:
            z[:, i + j] = 0.0
        return z


def _metric(model, ctrl, alpha, ref, sim, noise, seeds):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(model, ctrl, np.full(seeds.size, alpha), ref, sim, noise=noise, seeds=seeds)
    m = study_metric(res.error, sim)
    ok = ~res.diverged
    return (float(np.mean(m[ok])) if ok.any() else math.inf), int(res.diverged.sum())


def evaluate(study, label: str, designs: dict, known: bool, seeds: int, first_seed: int) -> dict:
    """Cells (worst alpha, diverged), the sine/theta metric per alpha and the clean sine at -1."""
    base = registry.build(study, label, designs)
    model = registry.model_for(study, label)
    out: dict = {"cells": {}, "per_alpha": {}}
    for ref, reading in CELLS:
        sim = dataclasses.replace(study.simulation, noise_on=reading)
        worst, div = -math.inf, 0
        for i, a in enumerate(ALPHAS):
            ctrl = KnownAlpha(base, a) if known else base
            s = first_seed + i * seeds + np.arange(seeds)
            m, d = _metric(model, ctrl, a, ref, sim, True, s)
            worst, div = max(worst, m), div + d
            if (ref, reading) == ("sine", "theta"):
                out["per_alpha"][a] = m
        out["cells"][(ref, reading)] = (worst, div)
    ctrl = KnownAlpha(base, ALPHAS[0]) if known else base
    out["clean"] = _metric(model, ctrl, ALPHAS[0], "sine", study.simulation, False, np.array([first_seed]))[0]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=900001)
    ap.add_argument("--start-up", type=float, default=START_UP_S, help="start-up duration [s] (default 2)")
    args = ap.parse_args()
    if args.seeds < 1:
        raise SystemExit(f"--seeds must be >= 1, got {args.seeds}")
    t0 = time.perf_counter()
    study = load_config(ROOT / "configs" / "paper.toml")
    designs = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())
    labels = sorted(k for k in designs["designs"] if k.startswith("adaptive/"))
    def with_start(T: float):
        # without the start-up there is no jump blend either (it rides on the start-up's block)
        jump = study.design.jump_blend_s if T > 0 else 0.0
        return dataclasses.replace(study, design=dataclasses.replace(study.design, start_blend_s=T,
                                                                      jump_blend_s=jump))
    n = len(ALPHAS) * args.seeds
    print(f"worst-alpha mean |e| for t >= 2 s [rad] (diverged runs) on {n} runs per cell, seeds "
          f"{args.first_seed}..{args.first_seed + n - 1}; 'sine/theta at alpha' per alpha "
          f"{', '.join(f'{a:g}' for a in ALPHAS)}; 'clean' = the noise-free sine at alpha = {ALPHAS[0]:g}")
    head = f"{'design':14s} {'start-up':8s} {'alpha_hat':9s} " + " ".join(f"{r + '/' + n:>15s}" for r, n in CELLS)
    print(head + f" {'sine/theta at alpha':>36s} {'clean':>7s}")
    kv = {}
    for lab in labels:
        for st, su in ((with_start(0.0), "off"), (with_start(args.start_up), f"{args.start_up:g} s")):
            for known in (False, True):
                r = evaluate(st, lab, designs, known, args.seeds, args.first_seed)
                cells = " ".join(f"{r['cells'][c][0]:9.4f} ({r['cells'][c][1]:2d})" for c in CELLS)
                per = " ".join(f"{r['per_alpha'][a]:.4f}" for a in ALPHAS)
                print(f"{lab:14s} {su:8s} {'alpha' if known else 'EKF':9s} {cells} {per:>36s} {r['clean']:7.4f}",
                      flush=True)
                key = f"{lab.split('/')[1]}_{'startup' if su != 'off' else 'rest'}_{'known' if known else 'ekf'}"
                kv[f"estcost_{key}_sine_theta"] = f"{r['cells'][('sine', 'theta')][0]:.4f}"
                kv[f"estcost_{key}_sine_torque"] = f"{r['cells'][('sine', 'torque')][0]:.4f}"
                kv[f"estcost_{key}_diverged"] = str(sum(d for _, d in r["cells"].values()))
    print(f"({time.perf_counter() - t0:.1f} s)")
    print(" ".join(f"{k}={v}" for k, v in kv.items()))


if __name__ == "__main__":
    main()
