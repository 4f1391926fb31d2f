"""Stage ``truncation``: what happens to the modes the model leaves out (issue 9).

Outputs
-------
tables/truncation.csv
    :data:`verify.certify.truncation.TRUNCATION_COLUMNS`: for every registered controller on
    its reading's plant (and the corrected controllers also on the undamped link), the
    worst continuous-time spectral abscissa over alpha and the unstable alpha range,
    and the same for the sampled loop, as the kept modes grow from ``discretisation.n_modes``
    to ``certificates.truncation_max_modes`` (mesh refined so that the highest kept mode
    is converged to 1e-6); for the recommended design at the study's N under its damping,
    the smallest damping ratio at which ``truncation_robust_stability`` holds beside the
    smallest at which its 16-mode loop is stable (:func:`verify.certify.truncation.damping_margins`).
tables/mode_growth.csv
    Proposition 1: the growth rate of every flexible mode of the recommended
    design's loop at alpha = alpha_min with ``certificates.proposition_modes`` kept modes, computed (eigenvalues) and
    predicted (first-order perturbation), undamped and under the damping assumption.
tables/residual.csv
    The residual bound of :func:`verify.certify.truncation.residual_bound` for N = 4..12: every FE mode
    enclosed (the tail's participation sum and passivity index, proven), beside the sum rule's
    weaker bounds (``1/I_h - 1/J`` and the index it implies).
figures/truncation.png, figures/mode_growth.png
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from design import registry  # noqa: E402
from design.params import Study  # noqa: E402
from design.readings import damping_label, reading_plant  # noqa: E402
from verify.certify.truncation import growth_by_mode, residual_bound, truncation_table  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402

__all__ = ["modes", "run"]


def modes(study: Study) -> tuple[int, ...]:
    """Kept mode counts of the truncation study: the study's N up to the configured maximum."""
    lo = max(study.discretisation.n_modes, 1)
    return tuple(range(lo, max(lo, study.certificates.truncation_max_modes) + 1))


def truncation_rows(study: Study, designs: dict | None = None, *, progress: bool = False
                    ) -> pd.DataFrame:
    """tables/truncation.csv (module docstring)."""
    tuned = set((designs or {}).get("designs", {}))
    # a tracking design's loop is its LTI feedback (its feedforward is an exogenous torque)
    ctrls = {lab: registry.build_loop(study, lab, designs) for lab in registry.REGISTRY
             if registry.spec(lab).reading not in registry.TUNED_READINGS or lab in tuned}
    plants = {r: reading_plant(study, r) for r in ("paper", "corrected")}
    for r in registry.TUNED_READINGS:
        plants[r] = plants["corrected"]
    # the recommended design's certified damping margin beside its true one (issue 19)
    margins = {(registry.recommended(designs), max(study.discretisation.n_modes, 1))}
    df = truncation_table(study, ctrls, plants, modes(study), progress=progress, margins=margins)
    if study.plant.zeta > 0:
        corr = {lab: c for lab, c in ctrls.items() if not lab.startswith("paper/")}
        undamped = truncation_table(study, corr, {r: study.plant.undamped()
                                                  for r in ("corrected", *registry.TUNED_READINGS)},
                                    modes(study), progress=progress)
        df = pd.concat([df, undamped], ignore_index=True)
    return df.sort_values(["reading", "controller", "damping", "n_modes"], kind="stable"
                          ).reset_index(drop=True)


def growth_rows(study: Study, designs: dict | None = None) -> pd.DataFrame:
    """tables/mode_growth.csv (module docstring)."""
    label = registry.recommended(designs)
    ctrl = registry.build_loop(study, label, designs)
    a = study.disturbance.alpha_min
    parts = []
    plants = [study.plant.undamped()] + ([study.plant] if study.plant.zeta > 0 else [])
    for plant in plants:
        df = growth_by_mode(study, ctrl, plant, a, study.certificates.proposition_modes)
        df.insert(0, "damping", damping_label(plant))
        df.insert(0, "alpha", a)
        df.insert(0, "controller", label)
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def residual_rows(study: Study) -> pd.DataFrame:
    """tables/residual.csv: the proven residual index and its estimate for each N."""
    plant = registry.plant_for(study, "corrected/hybrid")
    rows = []
    for N in modes(study):
        rb = residual_bound(plant, N, study.discretisation.n_elements)
        rows.append({"n_modes": N, "damping": rb.damping, "omega_next_lower_rad_s": rb.omega_next,
                     "zeta_next": rb.zeta_next, "participation_sum_bound": rb.participation_sum,
                     "sum_rule_bound": rb.tail_estimate, "delta_proven": rb.delta,
                     "delta_sum_rule": rb.delta_estimate})
    return pd.DataFrame(rows)


@legible
def _figure_truncation(df: pd.DataFrame):
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 4.6), sharex=True, sharey=True)
    for (reading, ctrl, damp), g in df.groupby(["reading", "controller", "damping"], sort=True):
        if ctrl.endswith("_K2"):
            continue
        style = "-" if reading != "paper" else "--"
        lab = f"{reading} {ctrl} ({damp})"
        axes[0].plot(g["n_modes"], g["max_re_1_s"], style, marker="o", ms=4, label=lab)
        axes[1].plot(g["n_modes"], g["sampled_max_growth_1_s"], style, marker="o", ms=4, label=lab)
    for ax, title in zip(axes, ("continuous time", "sampled at the study's rate"), strict=True):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_yscale("symlog", linthresh=1e-6)
        ax.set_xlabel("kept flexible modes N [-]")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(title)
    axes[0].set_ylabel("worst growth rate over α [1/s]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    fig.suptitle("Above 0: unstable for some α (symmetric log axis, linear within ±1e-6 1/s)")
    fig.tight_layout(rect=(0, 0.015 + 0.045 * ((len(labels) + 2) // 3), 1, 1))
    return fig


@legible
def _figure_growth(df: pd.DataFrame):
    fig, ax = plt.subplots(figsize=(FIGURE_WIDTH_IN * 0.8, 4.4))
    for damp, g in df.groupby("damping", sort=True):
        ax.plot(g["mode"], g["growth_computed_1_s"], "o", ms=5, label=f"computed ({damp})")
        ax.plot(g["mode"], g["growth_predicted_1_s"], "-", label=f"first-order prediction ({damp})")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-8)
    ax.set_xlabel("flexible mode i [-]")
    ax.set_ylabel("growth rate of mode i [1/s]\n(symmetric log, linear within ±1e-8)")
    ax.set_title(f"Recommended design at α = {df['alpha'].iloc[0]:g}: every high mode grows "
                 "without damping")
    ax.legend()
    fig.tight_layout()
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    designs = ctx.json("tables/design.json")
    trunc = truncation_rows(study, designs, progress=ctx.progress)
    growth = growth_rows(study, designs)
    resid = residual_rows(study)
    return {
        "tables/truncation.csv": trunc,
        "tables/mode_growth.csv": growth,
        "tables/residual.csv": resid,
        "figures/truncation.png": _figure_truncation(trunc),
        "figures/mode_growth.png": _figure_growth(growth),
    }
