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
    ratio_hybrid, ratio_smc, limit_budget_rad, ratio_hybrid_budget, ratio_smc_budget``
    (ratio blank where the limit is 0: no finite ratio). ``limit_*`` without budget: any
    torque; ``limit_budget_rad``: the flexible limit with the designs' own torque budget
    (rms noise torque <= ``design.torque_rms_max``), the fair comparator. ``clean_*``: the
    design's rms error on the noise-free sine (the deterministic part: the estimator's
    residual of d(theta_dot; alpha), which the limit -- knowing alpha -- cancels);
    ``noise_part_*``: sqrt(mse under noise - noise-free mse), the noise's share.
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
from verify.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402
from verify.limit import (  # noqa: E402
    measurement_noise_limit,
    measurement_noise_limit_budget,
    torque_noise_limit,
)
from verify.pipeline import StageContext  # noqa: E402

__all__ = ["COLUMNS", "limit_table", "run"]

COLUMNS = ["alpha", "noise_on", "limit_rigid_rad", "limit_flexible_rad", "ours_hybrid_rad",
           "ours_smc_rad", "ratio_hybrid", "ratio_smc", "limit_budget_rad", "ratio_hybrid_budget",
           "ratio_smc_budget", "clean_hybrid_rad", "noise_part_hybrid_rad", "clean_smc_rad",
           "noise_part_smc_rad"]


def limit_table(study, sweep: pd.DataFrame) -> pd.DataFrame:
    """tables/limit.csv (module docstring)."""
    grid = study.sweep.grid()
    plant = registry.plant_for(study, registry.RECOMMENDED)
    flex = build_model(plant, study.disturbance, study.discretisation)
    rigid = build_model(plant, study.disturbance, replace(study.discretisation, n_modes=0))
    budget = study.design.torque_rms_max
    sine = sweep[(sweep["reading"] == "optimised") & (sweep["reference"] == "sine")]
    noisy, clean = sine[sine["noise"] != "none"], sine[sine["noise"] == "none"]
    rows = []
    for non in ("theta", "torque"):
        sub = noisy[noisy["noise"] == non]
        P = study.simulation.power_of(non)
        for a in grid:
            if non == "theta":
                lr = measurement_noise_limit(rigid, float(a), P)
                lf = measurement_noise_limit(flex, float(a), P)
                lb = measurement_noise_limit_budget(flex, float(a), P, budget, rtol=1e-4)[0] \
                    if lf > 0 else 0.0
            else:
                lr = torque_noise_limit(rigid, float(a), P, budget)[0]
                lf = torque_noise_limit(flex, float(a), P, budget)[0]
                lb = lf  # the torque-noise limit is the budgeted one (free: 0)
            row = {"alpha": float(a), "noise_on": non, "limit_rigid_rad": lr, "limit_flexible_rad": lf,
                   "limit_budget_rad": lb}
            for kind in ("hybrid", "smc"):
                g = sub[(sub["controller"] == kind) & np.isclose(sub["alpha"], a, rtol=0, atol=1e-12)]
                ours = float(np.sqrt(g["mse"].iloc[0])) if len(g) and np.isfinite(g["mse"].iloc[0]) \
                    else math.nan
                row[f"ours_{kind}_rad"] = ours
                # a limit below 1 micro-radian is 0 for this purpose: no finite ratio
                row[f"ratio_{kind}"] = ours / lf if lf > 1e-6 and math.isfinite(ours) else math.nan
                row[f"ratio_{kind}_budget"] = ours / lb if lb > 1e-6 and math.isfinite(ours) else math.nan
                c = clean[(clean["controller"] == kind) & np.isclose(clean["alpha"], a, rtol=0, atol=1e-12)]
                cl = float(np.sqrt(c["mse"].iloc[0])) if len(c) and np.isfinite(c["mse"].iloc[0]) \
                    else math.nan
                row[f"clean_{kind}_rad"] = cl
                # the noise's share: mse under noise minus the noise-free mse (the two add for a
                # loop that is linear in the noise; 0 if the seeds' average falls below it)
                row[f"noise_part_{kind}_rad"] = math.sqrt(max(ours**2 - cl**2, 0.0)) \
                    if math.isfinite(ours) and math.isfinite(cl) else math.nan
            rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS)


@legible
def _figure(df: pd.DataFrame):
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 4.2), sharey=True)
    for ax, non in zip(axes, ("theta", "torque"), strict=True):
        g = df[df.noise_on == non]
        ax.semilogy(g.alpha, np.maximum(g.limit_flexible_rad, 1e-7), "k-", lw=2,
                    label="limit, any LTI controller (flexible)")
        ax.semilogy(g.alpha, np.maximum(g.limit_rigid_rad, 1e-7), "k:", lw=1.2, label="limit (rigid link)")
        if non == "theta":
            ax.semilogy(g.alpha, np.maximum(g.limit_budget_rad, 1e-7), "k--", lw=1.2,
                        label="limit with the designs' torque budget")
        if np.isfinite(g.ours_hybrid_rad).any():
            ax.semilogy(g.alpha, g.ours_hybrid_rad, color="tab:blue", marker="o", ms=3,
                        label="optimised hybrid (simulated)")
        if np.isfinite(g.noise_part_hybrid_rad).any():
            ax.semilogy(g.alpha, g.noise_part_hybrid_rad, color="tab:blue", ls=":",
                        label="  its noise part")
        sm = g[np.isfinite(g.ours_smc_rad)]
        if len(sm):
            ax.semilogy(sm.alpha, sm.ours_smc_rad, "o-", ms=3, color="tab:orange",
                        label="optimised sliding mode (simulated)")
        ax.axhline(0.02, color="tab:red", lw=0.9, ls="--", label="paper: 0.02 rad (hybrid)")
        ax.set_title("noise on the " + ("measured angle θ" if non == "theta" else "hub torque τ")
                     + ": rms error, sine")
        ax.set_xlabel("α [s/rad]")
    axes[0].set_ylabel("rms tracking error [rad]\n(a limit of 0 drawn at 1e-7)")
    axes[0].legend(loc="lower left")
    fig.tight_layout()
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    df = limit_table(ctx.study, ctx.table("tables/sweep.csv"))
    return {"tables/limit.csv": df, "figures/limit.png": _figure(df)}
