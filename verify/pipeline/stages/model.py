"""Stage ``model``: modal frequencies, FE convergence, linearisation (issue 2).

Outputs
-------
tables/modes.csv
    First five flexible frequencies, clamped and pinned, from the converged mesh.
tables/modes_convergence.csv
    Element count vs frequency and relative error against the exact roots of
    the characteristic equations, with the observed convergence order.
tables/linearisation.csv
    Poles of the rigid and the N-mode linearised plant (eq. 18) and of the
    paper's eq. 30 transfer function, for alpha in {-1, -0.5, 0, 0.1, 0.5, 1}.
figures/modes_convergence.png
"""

from __future__ import annotations

from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design.params import DiscretisationParams  # noqa: E402
from design.plant import build_model, clamped_frequencies, paper_eq30_tf, pinned_frequencies  # noqa: E402
from verify.certify.beam_exact import clamped_exact, pinned_exact  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402

N_MODES_TABLE = 5
#: Mesh of the "converged" frequencies: the shift-inverted FE frequencies
#: agree with the exact roots to < 2e-7 relative for all five modes here.
N_CONVERGED = 160
MESHES = (2, 4, 8, 16, 32, 64, 128)
ALPHAS = (-1.0, -0.5, 0.0, 0.1, 0.5, 1.0)


def _sorted_poles(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((np.round(p.imag, 9), np.round(p.real, 9)))]


def modes_table(study) -> pd.DataFrame:
    """The converged first five clamped and pinned frequencies [rad/s]."""
    wc = clamped_frequencies(study.plant, N_CONVERGED, N_MODES_TABLE)
    wp = pinned_frequencies(study.plant, N_CONVERGED, N_MODES_TABLE)
    return pd.DataFrame(
        {"mode": np.arange(1, N_MODES_TABLE + 1), "omega_clamped_rad_s": wc, "omega_pinned_rad_s": wp,
         "n_elements": N_CONVERGED}
    )


def convergence_table(study) -> pd.DataFrame:
    """FE frequency error vs element count, for both boundary conditions."""
    exact = {"clamped": clamped_exact(study.plant, N_MODES_TABLE),
             "pinned": pinned_exact(study.plant, N_MODES_TABLE)}
    fe = {"clamped": clamped_frequencies, "pinned": pinned_frequencies}
    rows = []
    for bc in ("clamped", "pinned"):
        prev = None
        for n in MESHES:
            w = fe[bc](study.plant, n, N_MODES_TABLE)
            w = np.pad(w, (0, N_MODES_TABLE - len(w)), constant_values=np.nan)
            err = np.abs(w / exact[bc] - 1.0)
            order = np.log2(prev / err) if prev is not None else np.full(N_MODES_TABLE, np.nan)
            for k in range(N_MODES_TABLE):
                rows.append({
                    "boundary": bc, "n_elements": n, "mode": k + 1, "omega_fe_rad_s": w[k],
                    "omega_exact_rad_s": exact[bc][k], "rel_error": err[k],
                    "observed_order": order[k],
                })
            prev = err
    return pd.DataFrame(rows)


def linearisation_table(study) -> pd.DataFrame:
    """Open-loop poles of the linearised plants for the tabulated alphas."""
    models = {
        "rigid": build_model(study.plant, study.disturbance, replace(study.discretisation, n_modes=0)),
        f"flexible_N{study.discretisation.n_modes}": build_model(
            study.plant, study.disturbance, study.discretisation),
    }
    rows = []
    alphas = [a for a in ALPHAS if study.disturbance.alpha_min <= a <= study.disturbance.alpha_max]
    for alpha in alphas:
        for name, m in models.items():
            poles = _sorted_poles(np.linalg.eigvals(m.A(alpha)))
            rows += _pole_rows(name, alpha, m.damping_coefficient(alpha), poles)
        paper = _sorted_poles(paper_eq30_tf(alpha, study.disturbance).poles())
        rows += _pole_rows("paper_eq30", alpha, np.nan, paper)
    return pd.DataFrame(rows)


def _pole_rows(model: str, alpha: float, coeff: float, poles: np.ndarray) -> list[dict]:
    # Asymptotic stability needs every pole strictly left of the axis; the
    # hub's free rotation (pole at 0) already rules it out for every alpha.
    tol = 1e-9
    mx = float(np.max(poles.real))
    return [
        {
            "model": model, "alpha": alpha, "theta_dot_coefficient": coeff,
            "antidamped": bool(coeff > 0) if np.isfinite(coeff) else "",
            "pole_index": i + 1, "pole_real": p.real, "pole_imag": p.imag,
            "max_real_part": mx, "asymptotically_stable": bool(mx < -tol),
            "unstable": bool(mx > tol),
        }
        for i, p in enumerate(poles)
    ]


@legible
def convergence_figure(conv: pd.DataFrame):
    """Log-log plot of FE frequency error vs element count."""
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 4.0), sharey=True)
    for ax, bc in zip(axes, ("clamped", "pinned"), strict=True):
        sub = conv[conv.boundary == bc]
        for k, g in sub.groupby("mode"):
            g = g[g.rel_error > 0]
            ax.loglog(g.n_elements, g.rel_error, "o-", ms=4, label=f"mode {k}")
        n = np.array(MESHES, dtype=float)
        ax.loglog(n, 0.5 * (n / n[0]) ** -4, "k--", lw=1.0, label="slope −4 (h⁴)")
        ax.set_title(f"{bc} hub")
        ax.set_xlabel("Hermite-cubic elements [-]")
        ax.grid(True, which="both", lw=0.3)
    axes[0].set_ylabel("relative frequency error [-]")
    axes[1].legend()
    fig.suptitle("Finite elements against the exact roots of the characteristic equations")
    fig.tight_layout()
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    DiscretisationParams(n_elements=N_CONVERGED, n_modes=N_MODES_TABLE)
    conv = convergence_table(ctx.study)
    return {
        "tables/modes.csv": modes_table(ctx.study),
        "tables/modes_convergence.csv": conv,
        "tables/linearisation.csv": linearisation_table(ctx.study),
        "figures/modes_convergence.png": convergence_figure(conv),
    }
