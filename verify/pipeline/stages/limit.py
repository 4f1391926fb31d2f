"""Stage ``limit``: how well can a linear controller track under the noise -- on both sides.

For every tuned design of the noisy sweep, on the sine, under both noise readings, per alpha of
the sweep's coarse grid (every ``sweep.noise_step``-th alpha), the design's simulated metric
(``tables/sweep.csv``: mean |e| over the metric window, pooled seeds) beside

* the **alpha-known limit** (:func:`verify.study.limit.budget_limit`): the smallest rms tracking error
  of any LTI controller that knows alpha, with the designs' own two budgets (rms noise torque
  <= ``design.torque_rms_max``, rms noise hub rate <= ``design.rate_rms_max``), the noise read
  as white with its low-frequency intensity P; times sqrt(2/pi) it bounds the expected metric
  of such a controller in the linear model (:data:`verify.study.limit.MEAN_ABS_PER_RMS`). A lower
  bound for every design here: a controller that must work for every alpha can only do worse.
  The free limit (no budget) and the rigid link's are kept beside it;
* the **alpha-unknown estimate**: the best worst-alpha metric any of the study's baseline LTI
  designs (one controller for the whole interval, the same budgets, :mod:`design.families`)
  reaches in the sweep -- an *upper* estimate of what a single LTI controller that does not
  know alpha can do (a better one may exist).

``ratio_known`` is blank where the alpha-known limit is below 1 micro-radian or alpha >= c/b (the
hub not anti-damped: the limit is 0 there up to its computation; no finite ratio, the absolute
numbers stand).

Outputs
-------
tables/limit.csv
    One row per (design, alpha, noise reading).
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
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, MIN_FONT_PT, legible  # noqa: E402
from verify.study.limit import MEAN_ABS_PER_RMS, budget_limit, measurement_noise_limit  # noqa: E402

__all__ = ["COLUMNS", "limit_table", "limits", "run"]

COLUMNS = ["design", "alpha", "noise_on", "metric", "limit_known_metric", "limit_known_rms",
           "limit_known_rms_torque", "limit_known_rms_rate", "limit_free_rms", "limit_rigid_rms",
           "unknown_estimate_metric", "unknown_estimate_design", "ratio_known", "ratio_unknown",
           "clean_metric"]
#: A limit below this is 0 for a ratio [rad].
ZERO_LIMIT = 1e-6


def limits(study, grid: np.ndarray) -> pd.DataFrame:
    """The alpha-known limits per (alpha, noise reading) on ``grid``."""
    plant = registry.plant_for(study, "baseline/pid")
    flex = build_model(plant, study.disturbance, study.discretisation)
    rigid = build_model(plant, study.disturbance, replace(study.discretisation, n_modes=0))
    spec = study.design
    rows = []
    for non in ("theta", "torque"):
        P = study.simulation.power_of(non)
        start = None
        for a in grid:
            nan = math.nan
            try:
                b = budget_limit(flex, float(a), P, spec.torque_rms_max, spec.rate_rms_max, non, start)
                e, t, r, ok = b.rms_e, b.rms_tau, b.rms_rate, b.converged
                if b.converged and all(math.isfinite(w) and w > 0 for w in b.weights):
                    start = b.weights
            except (np.linalg.LinAlgError, ValueError, ArithmeticError):
                # a Riccati equation with no stabilising solution (Hamiltonian eigenvalues on the
                # axis): no limit at this alpha -- blank, not a stage failure
                e = t = r = nan
                ok = False
            free = rig = 0.0
            if non == "theta":
                try:
                    free = measurement_noise_limit(flex, float(a), P)
                    rig = measurement_noise_limit(rigid, float(a), P)
                except (np.linalg.LinAlgError, ValueError, ArithmeticError):
                    free = rig = nan
            rows.append({"alpha": float(a), "noise_on": non, "limit_known_rms": e,
                         "limit_known_metric": MEAN_ABS_PER_RMS * e,
                         "limit_known_rms_torque": t, "limit_known_rms_rate": r,
                         "limit_free_rms": free, "limit_rigid_rms": rig, "converged": ok})
    return pd.DataFrame(rows)


def limit_table(study, sweep: pd.DataFrame) -> pd.DataFrame:
    """tables/limit.csv (module docstring)."""
    grid = study.sweep.coarse_grid()
    lim = limits(study, grid)
    sine = sweep[(sweep["reference"] == "sine") & sweep["reading"].isin(registry.TUNED_READINGS)].copy()
    sine["design"] = sine["reading"] + "/" + sine["controller"]
    noisy, clean = sine[sine["noise"] != "none"], sine[sine["noise"] == "none"]
    # the alpha-unknown estimate: the best baseline's worst-alpha metric, per reading
    unknown = {}
    for non in ("theta", "torque"):
        sub = noisy[(noisy["noise"] == non) & (noisy["reading"] == "baseline")]
        worst = sub.groupby("design")["metric"].max()
        worst = worst[np.isfinite(worst)]
        unknown[non] = (float(worst.min()), str(worst.idxmin())) if len(worst) else (math.nan, "")
    # from alpha = c/b on the hub is not anti-damped and the alpha-known limit is 0 up to the
    # quadrature of its computation: no ratio there, the absolute numbers stand
    dist = study.disturbance
    damped_from = dist.c / dist.b if dist.b > 0 else math.inf
    rows = []
    for lab in [k for k in registry.REGISTRY if k in set(noisy["design"])]:
        for non in ("theta", "torque"):
            for _, L in lim[lim["noise_on"] == non].iterrows():
                a = L["alpha"]
                g = noisy[(noisy["design"] == lab) & (noisy["noise"] == non)
                          & np.isclose(noisy["alpha"], a, rtol=0, atol=1e-12)]
                c = clean[(clean["design"] == lab) & np.isclose(clean["alpha"], a, rtol=0, atol=1e-12)]
                m = float(g["metric"].iloc[0]) if len(g) else math.nan
                lk = float(L["limit_known_metric"])
                um, ud = unknown[non]
                rows.append({
                    "design": lab, "alpha": a, "noise_on": non, "metric": m, "limit_known_metric": lk,
                    "limit_known_rms": L["limit_known_rms"], "limit_known_rms_torque": L["limit_known_rms_torque"],
                    "limit_known_rms_rate": L["limit_known_rms_rate"], "limit_free_rms": L["limit_free_rms"],
                    "limit_rigid_rms": L["limit_rigid_rms"], "unknown_estimate_metric": um,
                    "unknown_estimate_design": ud,
                    "ratio_known": (m / lk if lk > ZERO_LIMIT and math.isfinite(m) and a < damped_from
                                    else math.nan),
                    "ratio_unknown": m / um if math.isfinite(um) and um > 0 and math.isfinite(m) else math.nan,
                    "clean_metric": float(c["metric"].iloc[0]) if len(c) else math.nan,
                })
    return pd.DataFrame(rows, columns=COLUMNS)


@legible
def _figure(df: pd.DataFrame, designs: dict):
    best = registry.recommended(designs)
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 4.6), sharey=True, layout="constrained")
    for ax, non in zip(axes, ("theta", "torque"), strict=True):
        g = df[df.noise_on == non]
        lim = g.drop_duplicates("alpha").sort_values("alpha")
        ax.semilogy(lim.alpha, np.maximum(lim.limit_known_metric, 1e-7), "k-", lw=2,
                    label="α-known limit, same budgets (lower bound)")
        ax.axhline(float(lim.unknown_estimate_metric.iloc[0]), color="k", ls="--", lw=1.2,
                   label="α-unknown estimate: best baseline's worst α (upper)")
        for i, lab in enumerate(k for k in registry.REGISTRY if k in set(g.design)):
            d = g[g.design == lab].sort_values("alpha")
            ax.semilogy(d.alpha, d.metric, marker="o" if lab == best else ".", ms=3,
                        lw=2.0 if lab == best else 0.9, color=f"C{i % 10}",
                        label=(registry.spec(lab).title + (" (recommended)" if lab == best else ""))
                        if non == "theta" else None)
        ax.axhline(0.02, color="tab:red", lw=0.9, ls=":", label="paper's claim: 0.02 rad" if non == "theta" else None)
        ax.set_title("noise on the " + ("measured angle θ" if non == "theta" else "hub torque τ") + ", sine")
        ax.set_xlabel("α [s/rad]")
    axes[0].set_ylabel("mean |e| after the start [rad]\n(a limit of 0 drawn at 1e-7)")
    fig.legend(loc="outside lower center", ncol=2, frameon=False, fontsize=MIN_FONT_PT)
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    df = limit_table(ctx.study, ctx.table("tables/sweep.csv"))
    return {"tables/limit.csv": df, "figures/limit.png": _figure(df, ctx.json("tables/design.json"))}
