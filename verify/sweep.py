"""Stage ``sweep``: every reading and controller over the alpha interval (issue 6).

For ``sweep.n_alpha`` evenly spaced values of alpha: the open- and closed-loop
poles of the linearisation (spectral abscissa = largest real part), the
closed-loop H-infinity norm from an external hub torque w to the tracking error
e (infinite when the loop is not asymptotically stable), and the tracking
metrics of the batched nonlinear simulation for both references.

Outputs
-------
tables/sweep.csv
    Long format: one row per alpha x reading x controller x reference.
figures/sweep_stability.png, figures/sweep_tracking.png
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

from design.controllers import closed_loop_linear, make_controller  # noqa: E402
from design.plant import build_model  # noqa: E402
from design.readings import reading_plant  # noqa: E402
from design.simulate import simulate, simulate_blocks  # noqa: E402
from verify.norms import hinf_norm, is_asymptotically_stable  # noqa: E402
from verify.pipeline import StageContext  # noqa: E402

READINGS = ("paper", "corrected")
CONTROLLERS = ("smc", "hinf", "hybrid")
REFERENCES = ("sine", "square")
COLUMNS = [
    "reading", "controller", "reference", "alpha", "ol_max_real", "cl_max_real", "cl_stable",
    "hinf_w_to_e", "mse", "mean_abs_error", "max_abs_error", "rms_torque", "diverged", "t_diverged", "status",
]


def alphas(study) -> np.ndarray:
    """The sweep grid (n_alpha evenly spaced values, endpoints included)."""
    s = study.sweep
    if s.n_alpha == 1:
        return np.array([s.alpha_min])
    return np.linspace(s.alpha_min, s.alpha_max, s.n_alpha)


def _linear_rows(model, ctrl, grid) -> dict[str, np.ndarray]:
    ol, cl, stable, hinf = [], [], [], []
    for a in grid:
        ol.append(np.max(np.linalg.eigvals(model.A(a)).real))
        sys = closed_loop_linear(model, ctrl, float(a))
        cl.append(np.max(np.linalg.eigvals(sys.A).real))
        # one stability test for both columns: the H-inf norm's own (verify.norms)
        T = sys[sys.output_labels.index("e"), sys.input_labels.index("w")]
        stable.append(is_asymptotically_stable(sys))
        hinf.append(hinf_norm(T, on_unstable="inf") if stable[-1] else np.inf)
    return {"ol_max_real": np.array(ol), "cl_max_real": np.array(cl), "cl_stable": np.array(stable),
            "hinf_w_to_e": np.array(hinf)}


def _tracking(res) -> dict[str, np.ndarray]:
    e = res.theta_ref[None, :] - res.theta
    ok = ~res.diverged
    nan = np.full(len(ok), np.nan)
    out = {k: nan.copy() for k in ("mse", "mean_abs_error", "max_abs_error", "rms_torque")}
    if ok.any():
        out["mse"][ok] = np.mean(e[ok] ** 2, axis=1)
        out["mean_abs_error"][ok] = np.mean(np.abs(e[ok]), axis=1)
        out["max_abs_error"][ok] = np.max(np.abs(e[ok]), axis=1)
        out["rms_torque"][ok] = np.sqrt(np.mean(res.tau[ok] ** 2, axis=1))
    return out


def sweep_table(study, progress: bool = False) -> pd.DataFrame:
    """Run the sweep and return the long table (columns :data:`COLUMNS`)."""
    models = {r: build_model(reading_plant(study, r), study.disturbance, study.discretisation)
              for r in READINGS}
    grid = alphas(study)
    # record every 10th sample: the metrics are means over the horizon and a
    # 100 Hz record changes them by far less than the table's precision
    combos = [(r, c) for r in READINGS for c in CONTROLLERS]
    parts: dict[tuple[str, str], list[pd.DataFrame]] = {}
    built, lin = {}, {}
    bar = tqdm(total=len(combos) * (len(REFERENCES) + 1), desc="sweep", disable=not progress, unit="batch")
    for reading, kind in combos:
        try:
            built[(reading, kind)] = make_controller(study, reading, kind)
        except (ValueError, RuntimeError) as exc:  # e.g. an uncertified synthesis: rows, not a crash
            nan = np.full(len(grid), np.nan)
            parts[(reading, kind)] = [pd.DataFrame({
                "reading": reading, "controller": kind, "reference": ref, "alpha": grid,
                **{c: nan for c in COLUMNS[4:-1]}, "cl_stable": False, "diverged": False,
                "status": f"controller not built: {type(exc).__name__}: {exc}".splitlines()[0],
            }) for ref in REFERENCES]
            bar.update(len(REFERENCES) + 1)
            continue
        lin[(reading, kind)] = _linear_rows(models[reading], built[(reading, kind)], grid)
        bar.update()
    for ref in REFERENCES:
        for reading in READINGS:
            keys = [k for k in built if k[0] == reading]
            model = models[reading]
            # every controller of a reading in one simulation: each block is its own simulate()
            # call bit for bit (design.simulate.simulate_blocks; >= 2 runs), overhead paid once
            if len(grid) >= 2 and len(keys) > 1:
                results = simulate_blocks(model, [built[k] for k in keys], [grid] * len(keys), ref,
                                          study.simulation, record_every=10)
            else:
                results = [simulate(model, built[k], grid, ref, study.simulation, record_every=10)
                           for k in keys]
            for (reading_, kind), res in zip(keys, results, strict=True):
                parts.setdefault((reading_, kind), []).append(pd.DataFrame({
                    "reading": reading_, "controller": kind, "reference": ref, "alpha": grid,
                    **lin[(reading_, kind)], **_tracking(res),
                    "diverged": res.diverged, "t_diverged": res.t_diverged, "status": "ok",
                }))
                bar.update()
    bar.close()
    df = pd.concat([f for combo in combos for f in parts[combo]], ignore_index=True)[COLUMNS]
    return df.sort_values(["reading", "controller", "reference", "alpha"], kind="stable").reset_index(drop=True)


def _shade(ax, study, grid):
    lo = grid[0]
    hi = min(study.disturbance.alpha_antidamped, grid[-1])
    if hi > lo:
        ax.axvspan(lo, hi, color="tab:red", alpha=0.08, lw=0)


def _certified(ctx: StageContext) -> dict[tuple[str, str], str]:
    """(reading, controller) -> the alpha interval on which robust stability is certified."""
    try:
        cert = ctx.table("tables/certificates.csv")
    except (FileNotFoundError, OSError):
        return {}
    # the whole-interval certificate for the link with all its modes (verify/stage_certificates.py)
    rs = cert[(cert["kind"] == "truncation_robust_stability") & (cert.holds.astype(str) == "yes")]
    return {(r, c): str(g.alpha_range.iloc[0]) for (r, c), g in rs.groupby(["reading", "controller"])}


def figures(df: pd.DataFrame, study, certified: dict) -> dict:
    """Stability margin / H-inf norm and tracking error against alpha."""
    grid = np.sort(df.alpha.unique())
    out = {}
    fig, axes = plt.subplots(2, len(READINGS), figsize=(10, 6.2), sharex=True, squeeze=False)
    for j, reading in enumerate(READINGS):
        sub = df[(df.reading == reading) & (df.reference == REFERENCES[0])]
        for kind, g in sub.groupby("controller", sort=True):
            cert = certified.get((reading, kind))
            tag = f" (certified with all modes on α ∈ {cert})" if cert else ""
            axes[0, j].plot(g.alpha, g.cl_max_real, label=f"{kind}{tag}")
            h = g.hinf_w_to_e.where(np.isfinite(g.hinf_w_to_e))
            axes[1, j].semilogy(g.alpha, h, label=kind)
        axes[0, j].plot(sub.alpha.unique(), df[df.reading == reading].groupby("alpha").ol_max_real.first(),
                        "k:", lw=1, label="open loop")
        axes[0, j].axhline(0, color="k", lw=0.5)
        axes[0, j].set_title(f"{reading} reading")
        axes[0, j].set_ylabel("largest real part of poles [1/s]")
        axes[1, j].set_ylabel("closed-loop H∞ norm w→e [rad/(N m)]")
        axes[1, j].set_xlabel("α [s/rad]")
        for ax in axes[:, j]:
            _shade(ax, study, grid)
            ax.grid(True, lw=0.3)
        axes[0, j].legend(fontsize=7)
    fig.suptitle("α sweep: linearised closed loop (shaded: anti-damped α < c/b; gaps: not stable)")
    fig.tight_layout()
    out["figures/sweep_stability.png"] = fig

    fig, axes = plt.subplots(len(REFERENCES), len(READINGS), figsize=(10, 6.2), sharex=True, squeeze=False)
    for i, ref in enumerate(REFERENCES):
        for j, reading in enumerate(READINGS):
            ax = axes[i, j]
            sub = df[(df.reading == reading) & (df.reference == ref)]
            for kind, g in sub.groupby("controller", sort=True):
                line, = ax.semilogy(g.alpha, g.mse, label=kind)
                div = g[g.diverged.astype(bool)]
                if len(div):
                    ax.plot(div.alpha, np.full(len(div), ax.get_ylim()[1] if len(g.mse.dropna()) else 1.0),
                            "x", color=line.get_color(), ms=4)
            _shade(ax, study, grid)
            ax.set_title(f"{reading}, {ref} reference")
            ax.set_ylabel("tracking MSE [rad²]")
            ax.grid(True, lw=0.3)
            if i == len(REFERENCES) - 1:
                ax.set_xlabel("α [s/rad]")
            ax.legend(fontsize=7)
    fig.suptitle("α sweep: nonlinear closed-loop tracking (×: diverged)")
    fig.tight_layout()
    out["figures/sweep_tracking.png"] = fig
    return out


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    df = sweep_table(ctx.study, progress=ctx.progress)
    return {"tables/sweep.csv": df, **figures(df, ctx.study, _certified(ctx))}
