"""What the QSR condition costs a design solve (issue 18; design/passivity.py).

    .venv/bin/python bench/bench_qsr_cost.py [--label baseline/pid] [--rounds 2]

Solves ``--label``'s design problem of ``configs/paper.toml`` from the config's start with the
QSR condition imposed and without it, alternated in one process (``--rounds`` times each, so
the machine's drift falls on both alike), and prints each solve's wall time, status, iterations
and objective, then the ratio of the mean times. The last line holds key=value pairs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design import registry  # noqa: E402
from design.optimise import problem_for, solve  # noqa: E402
from design.params import load_config  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--label", default="baseline/pid", help="a linear design (baseline/* or adaptive/*)")
    ap.add_argument("--rounds", type=int, default=2, help="solves per setting (>= 1)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    st = load_config(ROOT / "configs" / "paper.toml")
    base = problem_for(st, args.label)
    if not base.qsr:
        ap.error(f"{args.label} has no QSR condition (the linear designs: baseline/*, adaptive/*)")
    model = registry.model_for(st, args.label)
    times: dict[bool, list[float]] = {True: [], False: []}
    print(f"{args.label}, configs/paper.toml, from the config's start")
    print(f"{'QSR condition':<15}{'seconds':>9}  {'status':<22}{'iterations':>11}{'objective [rad]':>17}")
    for _ in range(args.rounds):
        for imposed in (True, False):
            t0 = time.perf_counter()
            d = solve(replace(base, qsr_imposed=imposed), model, st.simulation, st.plant.J_rigid)
            dt = time.perf_counter() - t0
            times[imposed].append(dt)
            print(f"{'imposed' if imposed else 'not imposed':<15}{dt:>9.1f}  {d.status:<22}{d.iterations:>11}"
                  f"{d.objective:>17.6f}")
    on, off = (sum(times[k]) / len(times[k]) for k in (True, False))
    print(f"mean {on:.1f} s imposed, {off:.1f} s not: ratio {on / off:.2f}")
    print(f"qsrcost_imposed_s={on:.2f} qsrcost_free_s={off:.2f} qsrcost_ratio={on / off:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
