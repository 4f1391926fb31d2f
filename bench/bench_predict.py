"""The design model's one-off predictions (issues 18 and 20: the design stage and the gate).

    .venv/bin/python bench/bench_predict.py [--labels baseline/pid,adaptive/pid] [--alphas 11] [--rounds 2]

``design.optimise.predict`` of each committed design of ``configs/paper.toml``
(``reports/tables/design.json``) at ``--alphas`` alphas over the interval: what the design stage
does with every optimum (its exchange grid) and what the gate does to re-derive design.csv. Two
ways, alternated in one process (``--rounds`` times each) so that the machine's drift falls on
both alike:

``before``
    as up to this benchmark's commit: every predictor's graph shared by casadi's
    common-subexpression elimination before it is evaluated once, and the link inverse's run
    along the start-up repeated for every alpha and feedforward reading;
``now``
    the code as it is: no elimination for a one-off evaluation, the inverse's runs remembered.

Both must give the same numbers to the bit (checked: a hash of every prediction). The last
line holds key=value pairs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from design import optimise, registry, sampled_loop  # noqa: E402
from design.params import load_config  # noqa: E402


@contextmanager
def _before():
    """The code path before: elimination on every predictor, no memory of the inverse's runs."""
    # (mixsyn's one synthesis per point came with this change too: a mixsyn label would not see it)
    predictor, run = optimise._Context.predictor, sampled_loop._inverse_run

    def eliminated(self, alpha, feedforward, shapes, repeated=False):
        return predictor(self, alpha, feedforward, shapes, True)

    def unremembered(inverse, r_ddot, final_state):
        return inverse.run(np.asarray(r_ddot, dtype=float), final_state=final_state)

    optimise._Context.predictor, sampled_loop._inverse_run = eliminated, unremembered
    try:
        yield
    finally:
        optimise._Context.predictor, sampled_loop._inverse_run = predictor, run


def _digest(pred: dict) -> str:
    return hashlib.sha256(repr(sorted((a, sorted(q.items())) for a, q in pred.items())).encode()).hexdigest()[:16]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--labels", default="baseline/pid,adaptive/pid,optimised/hybrid")
    ap.add_argument("--alphas", type=int, default=11, help="alphas over the interval (>= 1)")
    ap.add_argument("--rounds", type=int, default=2, help="runs per way (>= 1)")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.alphas < 1:
        ap.error("--rounds and --alphas must be >= 1")
    st = load_config(ROOT / "configs" / "paper.toml")
    values = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())["designs"]
    labels = [lab for lab in args.labels.split(",") if lab]
    unknown = [lab for lab in labels if lab not in values]
    if unknown:
        ap.error(f"not a committed design: {unknown}; known: {', '.join(sorted(values))}")
    d = st.disturbance
    alphas = [float(a) for a in np.linspace(d.alpha_min, d.alpha_max, args.alphas)]
    # warm-up: imports, and the estimator's learning runs at every alpha (cached per process
    # either way: a first round that ran them would be charged to the way that went first)
    for lab in labels:
        optimise.predict(optimise.problem_for(st, lab), values[lab], registry.model_for(st, lab), st.simulation,
                         alphas, st.plant.J_rigid)
    times: dict[str, list[float]] = {"before": [], "now": []}
    digests: dict[str, set] = {"before": set(), "now": set()}
    print(f"design.optimise.predict at {len(alphas)} alphas, configs/paper.toml, designs {', '.join(labels)}")
    print(f"{'way':<8}{'seconds':>9}  digest")
    for _ in range(args.rounds):
        for way in ("before", "now"):
            sampled_loop._INVERSE_RUNS.clear()
            t0 = time.perf_counter()
            dig = []
            for lab in labels:
                with _before() if way == "before" else nullcontext():
                    pred = optimise.predict(optimise.problem_for(st, lab), values[lab], registry.model_for(st, lab),
                                            st.simulation, alphas, st.plant.J_rigid)
                dig.append(_digest(pred))
            dt = time.perf_counter() - t0
            times[way].append(dt)
            digests[way].add(tuple(dig))
            print(f"{way:<8}{dt:>9.2f}  {' '.join(dig)}")
    same = digests["before"] == digests["now"] and len(digests["now"]) == 1
    b, n = (sum(times[k]) / len(times[k]) for k in ("before", "now"))
    print(f"mean {b:.2f} s before, {n:.2f} s now: speed-up {b / n:.2f}x; "
          f"the same predictions to the bit: {'yes' if same else 'NO'}")
    print(f"predict_before_s={b:.2f} predict_now_s={n:.2f} predict_speedup={b / n:.3f} "
          f"predict_identical={int(same)}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
