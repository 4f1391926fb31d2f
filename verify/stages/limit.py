"""Stage ``limit``: the lower bound on the rms tracking error under noise, and how close we get.

For every alpha of the sweep grid, the smallest steady-state rms tracking error any
linear time-invariant controller can reach with the reference known in advance
(:mod:`verify.limit`), on the rigid link and on the kept-mode model with the
damping assumption, for both readings of "a white noise applied to the manipulator
system": on the measured angle (intensity ``simulation.noise_power``) and as a hub
torque. Beside it: the rms error of the optimised hybrid and sliding mode on the
sine under the same noise (the noisy rows of ``tables/sweep.csv``, pooled seeds),
and their ratio to the flexible-model limit.

Outputs
-------
tables/limit.csv
    ``alpha, noise_on, limit_rigid_rad, limit_flexible_rad, ours_hybrid_rad, ours_smc_rad,
    ratio_hybrid, ratio_smc`` (ratio blank where the limit is 0: no finite ratio).
figures/limit.png
"""

from __future__ import annotations

import math
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import registry  # noqa: E402
from design.plant import build_model  # noqa: E402
from verify.io import finish_alpha_axes  # noqa: E402
from verify.limit import measurement_noise_limit, torque_noise_limit  # noqa: E402
from verify.pipeline import StageContext  # noqa: E402

__all__ = ["COLUMNS", "limit_table", "run"]

COLUMNS = ["alpha", "noise_on", "limit_rigid_rad", "limit_flexible_rad", "ours_hybrid_rad",
           "ours_smc_rad", "ratio_hybrid", "ratio_smc"]


def limit_table(study, sweep: pd.DataFrame) -> pd.DataFrame:
    """tables/limit.csv (module docstring)."""
    grid = study.sweep.grid()
    plant = registry.plant_for(study, registry.RECOMMENDED)
    flex = build_model(plant, study.disturbance, study.discretisation)
    rigid = build_model(plant, study.disturbance, replace(study.discretisation, n_modes=0))
    P = study.simulation.noise_power
    budget = study.design.torque_rms_max
    noisy = sweep[(sweep["reading"] == "optimised") & (sweep["reference"] == "sine")]
    rows = []
    for non in ("theta", "torque"):
        sub = noisy[noisy["noise"] == non]
        for a in grid:
            if non == "theta":
                lr = measurement_noise_limit(rigid, float(a), P)
                lf = measurement_noise_limit(flex, float(a), P)
            else:
                lr = torque_noise_limit(rigid, float(a), P, budget)[0]
                lf = torque_noise_limit(flex, float(a), P, budget)[0]
            row = {"alpha": float(a), "noise_on": non, "limit_rigid_rad": lr, "limit_flexible_rad": lf}
            for kind in ("hybrid", "smc"):
                g = sub[(sub["controller"] == kind) & np.isclose(sub["alpha"], a, rtol=0, atol=1e-12)]
                ours = float(np.sqrt(g["mse"].iloc[0])) if len(g) and np.isfinite(g["mse"].iloc[0]) \
                    else math.nan
                row[f"ours_{kind}_rad"] = ours
                # a limit below 1 micro-radian is 0 for this purpose: no finite ratio
                row[f"ratio_{kind}"] = ours / lf if lf > 1e-6 and math.isfinite(ours) else math.nan
            rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS)


def _figure(df: pd.DataFrame):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, non in zip(axes, ("theta", "torque"), strict=True):
        g = df[df.noise_on == non]
        ax.semilogy(g.alpha, np.maximum(g.limit_flexible_rad, 1e-7), "k-", lw=2,
                    label="limit, any LTI controller (flexible)")
        ax.semilogy(g.alpha, np.maximum(g.limit_rigid_rad, 1e-7), "k:", lw=1, label="limit (rigid)")
        ax.semilogy(g.alpha, g.ours_hybrid_rad, label="optimised hybrid (simulated)")
        ax.semilogy(g.alpha, g.ours_smc_rad, label="optimised sliding mode (simulated)")
        ax.axhline(0.02, color="tab:red", lw=0.8, ls="--", label="paper: 0.02 (hybrid)")
        ax.set_title(f"noise on {non}: rms tracking error, sine", fontsize=10)
    return finish_alpha_axes(fig, axes, "rms error [rad] (limit 0 drawn at 1e-7)", 7)


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    df = limit_table(ctx.study, ctx.table("tables/sweep.csv"))
    return {"tables/limit.csv": df, "figures/limit.png": _figure(df)}
