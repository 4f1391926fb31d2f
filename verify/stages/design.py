"""Stage ``design``: the optimisation-based design of the hybrid and the pure sliding mode (issue 10).

:func:`design.tune.optimise` for the sliding mode, then for the hybrid (started
also from the optimised sliding mode, its own branch). Both are re-checked by
simulation with fresh noise seeds (seeds 10_000 + i, never used by the simulate
or sweep stages) under every noise reading of ``design.noise_readings``, on the
sine and the square pulse. A failed design raises :class:`design.tune.DesignError`:
the runner then writes nothing, so the previous design and its tables stay.

Outputs
-------
tables/design.json
    ``{kind: {variable: value}}``: what the other stages build the optimised designs from.
tables/design.csv
    One row per (kind, quantity): every design variable with its bounds and whether it
    is active, the objective, the solver status, each constraint with its bound, value and
    whether it is active, and the simulation re-check beside the linear model's prediction.
tables/design_check.csv
    The re-check per (kind, reference, noise reading, alpha): runs, diverged, rms error,
    mean |e|, std(e), rms torque, max |tau|.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pandas as pd

from design import registry
from design.params import Study
from design.simulate import simulate
from design.tune import VARIABLES, TunedDesign, optimise
from verify.metrics import tracking_metrics
from verify.pipeline import StageContext

__all__ = ["CHECK_SEED0", "DESIGN_COLUMNS", "CHECK_COLUMNS", "design_rows", "check_rows", "run"]

#: First noise seed of the re-check (fresh: the simulate and sweep stages use SeedSequence spawns).
CHECK_SEED0 = 10_000
DESIGN_COLUMNS = ["kind", "quantity", "value", "lower_bound", "upper_bound", "active", "note"]
CHECK_COLUMNS = ["kind", "reference", "noise_on", "alpha", "n_runs", "diverged", "rms_error",
                 "mean_abs_error", "std_error", "rms_torque", "max_abs_torque"]


def _designs(study: Study, progress: bool) -> dict[str, TunedDesign]:
    smc = optimise(study, "smc", progress=progress)
    start = study.design.start_map
    hy = optimise(study, "hybrid", also_from={**smc.values, "hinf_scale": start["hinf_scale"]},
                  progress=progress)
    return {"smc": smc, "hybrid": hy}


def design_rows(study: Study, designs: dict[str, TunedDesign]) -> pd.DataFrame:
    """tables/design.csv (module docstring)."""
    spec = study.design
    b = spec.bounds_map
    rows = []
    for kind, d in designs.items():
        for name in VARIABLES[kind]:
            lo, hi = b[name]
            act = [a for a in d.active if a.startswith(f"{name} ")]
            rows.append({"kind": kind, "quantity": name, "value": d.values[name], "lower_bound": lo,
                         "upper_bound": hi, "active": "yes" if act else "no", "note": "design variable"})
        m = d.metrics
        rows.append({"kind": kind, "quantity": "objective", "value": d.objective,
                     "note": "mean over alpha and noise readings of weight_sine MSE_sine + weight_square "
                             "MSE_square [rad^2], linear model"})
        rows.append({"kind": kind, "quantity": "solver_status", "value": math.nan,
                     "note": f"IPOPT: {d.status}; "
                             + (f"{d.iterations} iterations; " if d.iterations >= 0 else "")
                             + f"{len(m.get('starts', []))} "
                             f"start(s): " + "; ".join(f"{s} (objective {o:.4g}, violation {v:.2g})"
                                                        for s, o, v in m.get("starts", []))})
        cons = [("decay_margin", -m["abscissa"], spec.decay_margin, math.inf, "1/s",
                 "every closed-loop pole Re <= -margin (kept modes, constraint grid)", "decay margin"),
                ("torque_rms", m["torque_rms"], 0.0, spec.torque_rms_max, "N m",
                 "rms torque caused by the noise, worst reading and alpha", "rms noise torque"),
                ("step_peak_torque", m["step_peak_torque"], 0.0, spec.torque_peak_max, "N m",
                 "peak torque of the unit-step response (square edge)", "peak step torque"),
                ("step_peak_rate", m["step_peak_rate"], 0.0, spec.rate_peak_max, "rad/s",
                 "peak hub rate of the unit-step response", "peak step rate"),
                ("rate_rms", m["rate_rms"], 0.0, spec.rate_rms_max, "rad/s",
                 "rms hub rate caused by the noise", "rms noise rate"),
                ("qsr_excess", m["qsr_excess"], -math.inf, 0.0, "-",
                 f"max over frequency of (rho_min |T|^2 - nu - Re T) / nu for T: w -> theta_dot "
                 f"(<= 0: QSR index rho_min = {spec.qsr_rho_min:g} at nu = {study.certificates.qsr_nu:g})",
                 "QSR passivity index")]
        for q, v, lo, hi, unit, what, tag in cons:
            act = any(a.startswith(tag) for a in d.active)
            rows.append({"kind": kind, "quantity": q, "value": v, "lower_bound": lo, "upper_bound": hi,
                         "active": "yes" if act else "no", "note": f"constraint [{unit}]: {what}"})
        rows.append({"kind": kind, "quantity": "equivalent_gain", "value": m["gain_equivalent"],
                     "note": "describing-function gain of k sat(S/phi) under the noise [N m s/rad] "
                             f"(nominal k/phi = {d.values['gain']:.4g})"})
    return pd.DataFrame(rows, columns=DESIGN_COLUMNS)


def check_rows(study: Study, designs: dict[str, TunedDesign]) -> pd.DataFrame:
    """tables/design_check.csv: the optimised designs simulated with fresh seeds."""
    spec = study.design
    d = study.disturbance
    model = registry.model_for(study, registry.RECOMMENDED)
    alphas = np.linspace(d.alpha_min, d.alpha_max, spec.check_alphas)
    run_alpha = np.repeat(alphas, spec.check_seeds)
    seeds = CHECK_SEED0 + np.arange(run_alpha.size)
    values = {k: v.values for k, v in designs.items()}
    rows = []
    for kind in designs:
        ctrl = registry.build(study, f"optimised/{kind}", values)
        for ref in ("sine", "square"):
            for non in spec.noise_readings:
                sim = replace(study.simulation, noise_on=non)
                with warnings.catch_warnings(), np.errstate(all="ignore"):
                    warnings.simplefilter("ignore", RuntimeWarning)
                    r = simulate(model, ctrl, run_alpha, ref, sim, noise=True, seeds=seeds)
                e = r.theta_ref[None, :] - r.theta
                met = tracking_metrics(e, r.tau)
                for a in alphas:
                    sel = (run_alpha == a)
                    ok = sel & ~r.diverged
                    rows.append({
                        "kind": kind, "reference": ref, "noise_on": non, "alpha": float(a),
                        "n_runs": int(sel.sum()), "diverged": int((sel & r.diverged).sum()),
                        "rms_error": float(np.sqrt(np.mean(met["mse"][ok]))) if ok.any() else math.nan,
                        "mean_abs_error": float(np.mean(met["mean_abs_error"][ok])) if ok.any() else math.nan,
                        "std_error": float(np.sqrt(np.mean(met["std_error"][ok] ** 2))) if ok.any() else math.nan,
                        "rms_torque": float(np.sqrt(np.mean(met["rms_torque"][ok] ** 2))) if ok.any() else math.nan,
                        "max_abs_torque": float(np.max(np.abs(r.tau[ok][:, :]))) if ok.any() else math.nan,
                    })
    return pd.DataFrame(rows, columns=CHECK_COLUMNS)


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    designs = _designs(study, ctx.progress)
    if ctx.progress:  # wall time is not reproducible: a message, never a table cell
        for k, d in designs.items():
            print(f"  design {k}: {d.seconds:.1f} s, IPOPT {d.status}", flush=True)
    # six significant digits: what is written is the design (every later stage builds it from
    # these numbers), and solver noise in the last digits does not reach the report
    values = {k: {n: float(f"{v:.6g}") for n, v in d.values.items()} for k, d in designs.items()}
    designs = {k: replace(d, values=values[k]) for k, d in designs.items()}
    return {
        "tables/design.json": json.dumps(values, indent=1, sort_keys=True) + "\n",
        "tables/design.csv": design_rows(study, designs),
        "tables/design_check.csv": check_rows(study, designs),
    }
