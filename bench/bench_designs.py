"""The design issue's acceptance runs (issue 18), on seeds the study never uses.

    .venv/bin/python bench/bench_designs.py [--seeds 8] [--first-seed 900001]

Every tuned design of ``reports/tables/design.json`` (the committed study: ``make report``
first) on the issue's 160-run grid per design: alpha in {-1, -0.5, 0, 0.5, 1}, ``--seeds``
noise seeds each (integers from ``--first-seed``; the study's own runs draw from
``simulation.seed``'s SeedSequence), noise on theta or on tau, the sine and the square pulse,
20 s at 1 kHz from rest. Printed per design and (reference, noise) cell: the worst-alpha mean of
the study's metric (mean |e| over t in [2, 20] s) and the diverged runs; then the issue's targets
checked on these runs -- the recommended design below every baseline in each cell, the sine's
worst-alpha error <= 0.04 rad under either noise -- and its ratio to each baseline, a ratio
against a baseline computed in the same run. The last line holds key=value pairs.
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

import numpy as np  # noqa: E402

from design import registry  # noqa: E402
from design.params import load_config  # noqa: E402
from design.simulate import reference, simulate  # noqa: E402

ALPHAS = (-1.0, -0.5, 0.0, 0.5, 1.0)
CELLS = (("sine", "theta"), ("sine", "torque"), ("square", "theta"), ("square", "torque"))
#: The issue's target on the sine's worst-alpha mean |e| under either noise reading [rad].
SINE_TARGET = 0.04


def run(seeds: int, first_seed: int) -> dict:
    study = load_config(ROOT / "configs" / "paper.toml")
    designs = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())
    labels = sorted(designs["designs"])
    a = np.repeat(np.array(ALPHAS), seeds)
    seed = first_seed + np.arange(a.size)
    out: dict = {}
    for lab in labels:
        ctrl = registry.build(study, lab, designs)
        model = registry.model_for(study, lab)
        for ref, non in CELLS:
            sim = dataclasses.replace(study.simulation, noise_on=non)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = simulate(model, ctrl, a, ref, sim, noise=True, seeds=seed)
            t = np.arange(res.theta.shape[1]) / sim.sample_rate_hz
            e = np.asarray(reference(ref, t).r) - res.theta
            m = np.mean(np.abs(e[:, t >= sim.metric_start]), axis=1)
            ok = ~res.diverged
            # an alpha whose every run diverged has no metric: the cell's worst is then infinite
            worst = max(float(np.mean(m[ok & (a == x)])) if np.any(ok & (a == x)) else math.inf for x in ALPHAS)
            out[(lab, ref, non)] = (worst, int(res.diverged.sum()))
    return {"labels": labels, "cells": out, "recommended": designs["recommended"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=900001)
    args = ap.parse_args()
    t0 = time.perf_counter()
    r = run(args.seeds, args.first_seed)
    wall = time.perf_counter() - t0
    n = len(ALPHAS) * args.seeds
    print(f"worst-alpha mean |e| for t >= 2 s [rad] (diverged runs) on {n} runs per cell, seeds "
          f"{args.first_seed}..{args.first_seed + n - 1}, {wall:.1f} s")
    head = "design".ljust(18) + "".join(f"{r_}/{n_}".rjust(20) for r_, n_ in CELLS)
    print(head)
    for lab in r["labels"]:
        row = lab.ljust(18)
        for ref, non in CELLS:
            w, d = r["cells"][(lab, ref, non)]
            row += f"{w:.4f} ({d})".rjust(20)
        print(row)
    rec = r["recommended"]
    base = [lab for lab in r["labels"] if lab.startswith("baseline/") and lab != rec]
    below = bool(base) and all(r["cells"][(rec, *c)][0] < min(r["cells"][(b, *c)][0] for b in base)
                               for c in CELLS)
    sine = max(r["cells"][(rec, "sine", n_)][0] for n_ in ("theta", "torque"))
    div = sum(r["cells"][(rec, *c)][1] for c in CELLS)
    met = "met" if sine <= SINE_TARGET else "NOT met"
    print(f"recommended {rec}: below every baseline in each cell: {'yes' if below else 'NO'}; "
          f"sine worst {sine:.4f} rad against the target {SINE_TARGET} ({met}); {div} diverged")
    for b in base:
        ratios = [r["cells"][(rec, *c)][0] / r["cells"][(b, *c)][0] for c in CELLS]
        print(f"  ratio to {b}: " + ", ".join(f"{c[0]}/{c[1]} {x:.3f}" for c, x in zip(CELLS, ratios, strict=True)))
    print(f"designs_below_baselines={int(below)} designs_sine_worst={sine:.4f} designs_diverged={div} "
          f"designs_wall_s={wall:.1f}")


if __name__ == "__main__":
    main()
