"""Stage ``fuzzy``: estimator variants, optimised consequents, eq. 17, weighting (issue 3).

Outputs
-------
tables/fuzzy_estimator.csv
    One row per estimator variant x alpha range: RMS and worst-case
    |d - d_hat| on the grid, the lower bounds no theta_dot-only estimator can
    beat, sup |d - d_hat| (the least k of eq. 17) and whether the paper's
    k_min = 0.4 satisfies eq. 17, and IPOPT's return status.
tables/fuzzy_centres.csv
    Centres, widths and consequents of every variant, one row per rule.
tables/fuzzy_optimisation.csv
    Each IPOPT optimum against its second method (least squares / LP) and
    against the lower bound.
figures/fuzzy_memberships.png
    Input memberships under both readings of "variance 0.02".
figures/fuzzy_estimates.png, figures/fuzzy_error.png
    d and d_hat, and d - d_hat (the paper's Fig. 6a), against theta_dot for
    alpha in {-1, 0, 1}, per variant.
figures/fuzzy_weights.png
    omega_sf, omega_if and k_s, k_i (unnormalised and normalised) against theta_dot.

A solver failure is a row with its status, never an exception.
"""

from __future__ import annotations

import math
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import interrupts
from design.fuzzy import (  # noqa: E402
    FuzzyEstimator,
    design_grid,
    disturbance_grid,
    error_metrics,
    intuitive_estimator,
    lower_bounds,
    optimal_estimator,
    paper_weights,
    rule_labels,
    sup_abs_error,
)
from design.params import DisturbanceParams, FuzzyParams, WeightingParams  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402

#: Section V: "k is obtained from (17) as k_min = 0.4".
PAPER_K_MIN = 0.4
#: The alpha interval as eq. 4 (Section II) states it; eq. 28 says [-1, 1].
EQ4_ALPHA = (0.0, 1.0)
#: (variant, objective, widths); None = the intuitive design with that reading.
VARIANTS = (
    ("intuitive_sigma2", None, "sigma2"),
    ("intuitive_sigma", None, "sigma"),
    ("mse_optimal", "mse", False),
    ("minimax_optimal", "minimax", False),
    ("mse_widths", "mse", True),
    ("minimax_widths", "minimax", True),
)
ALPHAS_PLOT = (-1.0, 0.0, 1.0)
COLUMNS = ["variant", "alpha_range", "rms_error", "max_abs_error", "lower_bound_rms",
           "lower_bound_max", "k_min_eq17", "paper_k_0p4_ok", "solver_status"]


def _label(lo: float, hi: float) -> str:
    return f"{lo:g}..{hi:g}"


def build_variants(fuzzy: FuzzyParams, disturbance: DisturbanceParams) -> list[dict]:
    """Every variant: name, estimator (None if it could not be built), status, result."""
    out = []
    for name, objective, opt in VARIANTS:
        if objective is None:
            est = intuitive_estimator(replace(fuzzy, variance_reading=opt))
            out.append({"variant": name, "estimator": est, "status": "not_optimised",
                        "result": None})
            continue
        try:
            res = optimal_estimator(fuzzy, disturbance, objective, opt)
        except Exception as exc:  # a failure is a row, never a dead pipeline
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            out.append({"variant": name, "estimator": None, "result": None,
                        "status": f"error: {type(exc).__name__}: {exc}"[:200]})
            continue
        out.append({"variant": name, "estimator": res.estimator, "status": res.status,
                    "result": res})
    return out


def estimator_table(variants: list[dict], fuzzy: FuzzyParams,
                    disturbance: DisturbanceParams) -> pd.DataFrame:
    """tables/fuzzy_estimator.csv."""
    ranges = [(disturbance.alpha_min, disturbance.alpha_max), EQ4_ALPHA]
    grids = {}
    for lo, hi in ranges:
        td, al = design_grid(fuzzy, lo, hi)
        d = disturbance_grid(disturbance, td, al)
        grids[(lo, hi)] = (td, d, lower_bounds(d))
    rows = []
    for v in variants:
        for lo, hi in ranges:
            td, d, (lb_rms, lb_max) = grids[(lo, hi)]
            est: FuzzyEstimator | None = v["estimator"]
            if est is None:
                rms = mx = sup = float("nan")
                ok = ""
            else:
                rms, mx = error_metrics(est, d, td)
                sup = sup_abs_error(est, disturbance, lo, hi)
                ok = bool(PAPER_K_MIN > sup)
            rows.append({
                "variant": v["variant"], "alpha_range": _label(lo, hi), "rms_error": rms,
                "max_abs_error": mx, "lower_bound_rms": lb_rms, "lower_bound_max": lb_max,
                "k_min_eq17": sup, "paper_k_0p4_ok": ok, "solver_status": v["status"],
            })
    return pd.DataFrame(rows, columns=COLUMNS)


def centres_table(variants: list[dict], fuzzy: FuzzyParams) -> pd.DataFrame:
    """tables/fuzzy_centres.csv: one row per variant x rule."""
    out_labels = ("S", "M", "B") if fuzzy.n_out == 3 else tuple(
        f"O{i + 1}" for i in range(fuzzy.n_out))
    rows = []
    for v in variants:
        est = v["estimator"]
        if est is None:
            continue
        for i, lab in enumerate(rule_labels(est.n_rules)):
            rows.append({
                "variant": v["variant"], "rule": lab, "centre_rad_s": est.centres[i],
                "sigma_rad_s": est.sigmas[i], "consequent_Nm": est.consequents[i],
                "table2_output_set": out_labels[fuzzy.rules[i]] if v["result"] is None else "",
            })
    return pd.DataFrame(rows)


def optimisation_table(variants: list[dict], fuzzy: FuzzyParams,
                       disturbance: DisturbanceParams) -> pd.DataFrame:
    """tables/fuzzy_optimisation.csv: IPOPT vs the second method vs the lower bound."""
    td, al = design_grid(fuzzy, disturbance.alpha_min, disturbance.alpha_max)
    lb_rms, lb_max = lower_bounds(disturbance_grid(disturbance, td, al))
    rows = []
    for v in variants:
        r = v["result"]
        if r is None and v["status"] == "not_optimised":
            continue
        if r is None:
            rows.append({"variant": v["variant"], "ipopt_status": v["status"]})
            continue
        lb = lb_rms**2 if r.kind == "mse" else lb_max
        rows.append({
            "variant": v["variant"], "objective": r.kind, "widths": r.widths,
            "ipopt_status": r.status, "success": r.success, "tie_break_status": r.tie_break_status,
            "objective_value": r.objective, "ipopt_objective": r.solver_objective,
            "cross_check_method": "lstsq" if r.kind == "mse" else "linprog_highs",
            "cross_check_value": r.cross_check, "cross_check_status": r.cross_check_status,
            "objective_minus_cross_check": r.objective - r.cross_check,
            # b = 0 makes d a function of theta_dot alone: the bound is 0 and the
            # ratio undefined (an empty cell), not a division by zero
            "lower_bound": lb, "objective_over_lower_bound": r.objective / lb if lb > 0 else math.nan,
        })
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- figures
def _mu(x: float) -> str:
    """A membership value for a title: 3 significant figures, 'below 1e-3' when it is ~0."""
    return f"{x:.3g}" if x >= 1e-3 else f"{x:.0e} (≈ 0: neighbours do not overlap)"


@legible
def memberships_figure(fuzzy: FuzzyParams):
    """Input memberships for both readings of the paper's "variance 0.02"."""
    x = np.linspace(fuzzy.theta_dot_min - 0.3, fuzzy.theta_dot_max + 0.3, 1201)
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 3.8), sharey=True)
    for ax, reading in zip(axes, ("sigma2", "sigma"), strict=True):
        est = intuitive_estimator(replace(fuzzy, variance_reading=reading))
        mu = est.memberships(x)
        for i, lab in enumerate(rule_labels(est.n_rules)):
            ax.plot(x, mu[:, i], label=lab)
        if est.n_rules > 1:
            half = 0.5 * (est.centres[1] - est.centres[0])
            cross = float(np.exp(-half**2 / (2 * est.sigmas[0] ** 2)))
        else:
            cross = float("nan")
        ax.axvspan(x[0], fuzzy.theta_dot_min, color="0.9")
        ax.axvspan(fuzzy.theta_dot_max, x[-1], color="0.9")
        name = "σ² = 0.02" if reading == "sigma2" else "σ = 0.02"
        ax.set_title(f"{name}: σ = {est.sigmas[0]:.3g} rad/s\nneighbours cross at μ = {_mu(cross)}")
        ax.set_xlabel("θ̇ [rad/s] (grey: input clamped)")
    axes[0].set_ylabel("membership μ [-]")
    axes[1].legend(ncol=2, loc="upper right")
    fig.tight_layout()
    return fig


def _panels(n: int):
    cols = 3
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(FIGURE_WIDTH_IN, 3.3 * rows), sharex=True, sharey=True,
                             squeeze=False)
    return fig, axes.ravel()


@legible
def estimates_figure(variants: list[dict], fuzzy: FuzzyParams, disturbance: DisturbanceParams,
                     *, error: bool):
    """d and d_hat (``error=False``) or d - d_hat (``error=True``) against theta_dot."""
    td = np.linspace(fuzzy.theta_dot_min, fuzzy.theta_dot_max, 401)
    d = disturbance_grid(disturbance, td, np.array(ALPHAS_PLOT))
    env = disturbance_grid(disturbance, td, np.linspace(disturbance.alpha_min,
                                                        disturbance.alpha_max, 101))
    fig, axes = _panels(len(variants))
    for ax, v in zip(axes, variants, strict=False):
        est = v["estimator"]
        ax.set_title(v["variant"].replace("_", " "))
        if est is None:
            ax.text(0.5, 0.5, v["status"], ha="center", transform=ax.transAxes)
            continue
        dh = est(td)
        if error:
            ax.fill_between(td, env.min(axis=1) - dh, env.max(axis=1) - dh, color="0.88",
                            label="α over its range")
            for j, a in enumerate(ALPHAS_PLOT):
                ax.plot(td, d[:, j] - dh, label=f"α = {a:g}")
            for s in (1, -1):
                ax.axhline(s * PAPER_K_MIN, color="r", lw=0.9, ls="--",
                           label=f"±k = ±{PAPER_K_MIN:g} (eq. 17)" if s > 0 else None)
        else:
            ax.fill_between(td, env.min(axis=1), env.max(axis=1), color="0.88",
                            label="d, α over its range")
            for j, a in enumerate(ALPHAS_PLOT):
                ax.plot(td, d[:, j], lw=1.0, ls="--", label=f"d, α = {a:g}")
            ax.plot(td, dh, "k", lw=1.8, label="d̂ (estimate)")
    for ax in axes[len(variants):]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False)
    ncols = 3
    for k, ax in enumerate(axes[:len(variants)]):
        if k >= len(variants) - ncols:
            ax.set_xlabel("θ̇ [rad/s]")
        if k % ncols == 0:
            ax.set_ylabel("d − d̂ [N m]" if error else "d, d̂ [N m]")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


@legible
def weights_figure(weighting: WeightingParams, fuzzy: FuzzyParams):
    """omega_sf, omega_if and k_s, k_i against theta_dot, d_hat = intuitive estimate."""
    td = np.linspace(fuzzy.theta_dot_min - 0.2, fuzzy.theta_dot_max + 0.2, 801)
    dh = intuitive_estimator(fuzzy)(td)
    raw = paper_weights(replace(weighting, normalise=False), fuzzy)
    nrm = paper_weights(replace(weighting, normalise=True), fuzzy)
    fig, axes = plt.subplots(1, 3, figsize=(FIGURE_WIDTH_IN, 3.8), sharex=True)
    om_s, om_i = raw.omegas(td)
    axes[0].plot(td, om_s, label="ω_sf")
    axes[0].plot(td, om_i, label="ω_if")
    axes[0].set_title("eq. 22 with Table 3's rules")
    axes[0].set_ylabel("synaptic weight ω [-]")
    for ax, w, title in ((axes[1], raw, "paper: k = f (unnormalised)"),
                         (axes[2], nrm, "normalised: k_s + k_i = 1")):
        ks, ki = w(td, dh)
        ax.plot(td, ks, label="k_s")
        ax.plot(td, ki, label="k_i")
        ax.plot(td, ks + ki, "k:", label="k_s + k_i")
        ax.set_title(title + "\n(d̂: intuitive estimator)")
    axes[1].set_ylabel("weight k [-]")
    for ax in axes:
        ax.set_xlabel("θ̇ [rad/s]")
        ax.legend()
    fig.tight_layout()
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    fz, dist = ctx.study.fuzzy, ctx.study.disturbance
    variants = build_variants(fz, dist)
    return {
        "tables/fuzzy_estimator.csv": estimator_table(variants, fz, dist),
        "tables/fuzzy_centres.csv": centres_table(variants, fz),
        "tables/fuzzy_optimisation.csv": optimisation_table(variants, fz, dist),
        "figures/fuzzy_memberships.png": memberships_figure(fz),
        "figures/fuzzy_estimates.png": estimates_figure(variants, fz, dist, error=False),
        "figures/fuzzy_error.png": estimates_figure(variants, fz, dist, error=True),
        "figures/fuzzy_weights.png": weights_figure(ctx.study.weighting, fz),
    }
