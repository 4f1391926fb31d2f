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
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

from design import interrupts, registry  # noqa: E402
from design.controllers import closed_loop_linear, make_controller  # noqa: E402
from design.plant import build_model  # noqa: E402
from design.readings import reading_plant  # noqa: E402
from design.simulate import simulate, simulate_blocks  # noqa: E402
from verify.certify.norms import hinf_norm, is_asymptotically_stable  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, MIN_FONT_PT, legible  # noqa: E402
from verify.study.metrics import SMALL_DEFLECTION_FRACTION, study_metric, tracking_metrics  # noqa: E402

READINGS = ("paper", "corrected")
CONTROLLERS = ("smc", "hinf", "hybrid")
REFERENCES = ("sine", "square")
COLUMNS = [
    "reading", "controller", "reference", "noise", "alpha", "ol_max_real", "cl_max_real", "cl_stable",
    "hinf_w_to_e", "n_runs", "n_diverged", "metric", "mse", "mean_abs_error", "std_error", "max_abs_error",
    "rms_torque", "max_abs_tip_m", "leaves_small_deflection", "diverged", "t_diverged", "status",
]
def noisy_designs(study, designs: dict) -> dict[str, tuple[int, tuple[str, ...]]]:
    """The designs swept under noise (design.registry labels) with ``sweep.noise_seeds`` seeds:
    label -> (alpha step, references): the recommended design at every alpha, every other
    tuned design at every ``sweep.noise_step``-th alpha; both references, both noise readings."""
    best = registry.recommended(designs)
    labels = [k for k in registry.REGISTRY if k in designs.get("designs", {})]
    return {k: (1 if k == best else study.sweep.noise_step, REFERENCES) for k in labels}
#: alpha values per simulated batch of the noisy sweep (memory: ~20 alphas x 20 seeds per call).
_NOISE_CHUNK = 20


def alphas(study) -> np.ndarray:
    """The sweep grid (:meth:`design.params.SweepParams.grid`)."""
    return study.sweep.grid()


def _linear_rows(model, ctrl, grid) -> dict[str, np.ndarray]:
    ol, cl, stable, hinf = [], [], [], []
    for a in grid:
        ol.append(np.max(np.linalg.eigvals(model.A(a)).real))
        sys = closed_loop_linear(model, ctrl, float(a))
        cl.append(np.max(np.linalg.eigvals(sys.A).real))
        # one stability test for both columns: the H-inf norm's own (verify.certify.norms)
        T = sys[sys.output_labels.index("e"), sys.input_labels.index("w")]
        stable.append(is_asymptotically_stable(sys))
        hinf.append(hinf_norm(T, on_unstable="inf") if stable[-1] else np.inf)
    return {"ol_max_real": np.array(ol), "cl_max_real": np.array(cl), "cl_stable": np.array(stable),
            "hinf_w_to_e": np.array(hinf)}


def _tracking(res, sim, record_every: int = 10) -> dict[str, np.ndarray]:
    e = res.theta_ref[None, :] - res.theta
    ok = ~res.diverged
    nan = np.full(len(ok), np.nan)
    out = {k: nan.copy() for k in ("metric", "mse", "mean_abs_error", "std_error", "max_abs_error",
                                   "rms_torque")}
    tip = nan.copy()
    if ok.any():
        m = tracking_metrics(e[ok], res.tau[ok])
        for k in out:
            if k != "metric":
                out[k][ok] = m[k]
        out["metric"][ok] = study_metric(e[ok], sim, record_every)
        tip[ok] = np.max(np.abs(res.tip[ok]), axis=1)
    out["max_abs_tip_m"] = tip
    out["n_runs"] = np.ones(len(ok), dtype=int)
    out["n_diverged"] = res.diverged.astype(int)
    return out


def noisy_rows(study, designs: dict, progress: bool = False) -> pd.DataFrame:
    """The optimised designs under noise: every alpha, ``sweep.noise_seeds`` seeds, both readings.

    Seeds are ``SeedSequence(simulation.seed).spawn`` of each batch (per alpha chunk, a fixed
    function of the chunk), so rows are reproducible; metrics pool the seeds of an alpha:
    ``mse`` and ``rms_torque`` are means of the per-run values (rms), ``mean_abs_error`` the
    mean of the per-run means, ``std_error`` the pooled standard deviation; a diverged seed is
    counted in ``n_diverged`` and left out of the metrics.
    """
    full = alphas(study)
    ns = study.sweep.noise_seeds
    rows = []
    noisy = noisy_designs(study, designs)
    total = sum(len(full[::step]) * len(refs) * 2 for step, refs in noisy.values())
    bar = tqdm(total=total, desc="noisy sweep", disable=not progress, unit="alpha")
    for label, (step, refs) in noisy.items():
        reading, kind = label.split("/")
        model = registry.model_for(study, label)
        ctrl = registry.build(study, label, designs)
        grid = full[::step] if full[::step][-1] == full[-1] else np.append(full[::step], full[-1])
        for ref in refs:
            for non in ("theta", "torque"):
                sim = replace(study.simulation, noise_on=non)
                for c0 in range(0, grid.size, _NOISE_CHUNK):
                    chunk = grid[c0:c0 + _NOISE_CHUNK]
                    run_a = np.repeat(chunk, ns)
                    seeds = np.random.SeedSequence([study.simulation.seed, step, c0, ns]).generate_state(
                        run_a.size)
                    with warnings.catch_warnings(), np.errstate(all="ignore"):
                        warnings.simplefilter("ignore", RuntimeWarning)
                        res = simulate(model, ctrl, run_a, ref, sim, noise=True,
                                       seeds=seeds.astype(np.int64), record_every=10)
                    e = res.theta_ref[None, :] - res.theta
                    for j, a in enumerate(chunk):
                        sel = slice(j * ns, (j + 1) * ns)
                        div = res.diverged[sel]
                        ok = ~div
                        row = {"reading": reading, "controller": kind, "reference": ref, "noise": non,
                               "alpha": float(a), "n_runs": ns, "n_diverged": int(div.sum()),
                               "diverged": bool(div.any()), "status": "ok"}
                        if ok.any():
                            m = tracking_metrics(e[sel][ok], res.tau[sel][ok])
                            mse = float(np.mean(m["mse"]))
                            mean_e = float(np.mean(m["mean_error"]))
                            row.update(metric=float(np.mean(study_metric(e[sel][ok], study.simulation, 10))),
                                       mse=mse, mean_abs_error=float(np.mean(m["mean_abs_error"])),
                                       std_error=float(np.sqrt(max(mse - mean_e**2, 0.0))),
                                       max_abs_error=float(np.max(m["max_abs_error"])),
                                       rms_torque=float(np.sqrt(np.mean(m["rms_torque"] ** 2))),
                                       max_abs_tip_m=float(np.max(np.abs(res.tip[sel][ok]))))
                        t_div = res.t_diverged[sel][div]
                        row["t_diverged"] = float(np.min(t_div)) if t_div.size else np.nan
                        rows.append(row)
                    bar.update(len(chunk))
    bar.close()
    return pd.DataFrame(rows).reindex(columns=COLUMNS)


def clean_optimised_rows(study, designs: dict) -> pd.DataFrame:
    """The tuned designs without noise on the grids of :func:`noisy_designs`, both references:
    what of their error under noise is the noise's (the limit stage subtracts these)."""
    full = alphas(study)
    parts = []
    for label, (step, _refs) in noisy_designs(study, designs).items():
        reading, kind = label.split("/")
        model = registry.model_for(study, label)
        ctrl = registry.build(study, label, designs)
        grid = full[::step] if full[::step][-1] == full[-1] else np.append(full[::step], full[-1])
        lin = _linear_rows(model, ctrl, grid)
        for ref in REFERENCES:
            res = simulate(model, ctrl, grid, ref, study.simulation, record_every=10)
            parts.append(pd.DataFrame({
                "reading": reading, "controller": kind, "reference": ref, "noise": "none",
                "alpha": grid, **lin, **_tracking(res, study.simulation), "diverged": res.diverged,
                "t_diverged": res.t_diverged, "status": "ok"}))
    return pd.concat(parts, ignore_index=True).reindex(columns=COLUMNS)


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
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            nan = np.full(len(grid), np.nan)
            parts[(reading, kind)] = [pd.DataFrame({
                "reading": reading, "controller": kind, "reference": ref, "noise": "none", "alpha": grid,
                **{c: nan for c in COLUMNS[5:-1]}, "cl_stable": False, "diverged": False,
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
                    "reading": reading_, "controller": kind, "reference": ref, "noise": "none",
                    "alpha": grid,
                    **lin[(reading_, kind)], **_tracking(res, study.simulation),
                    "diverged": res.diverged, "t_diverged": res.t_diverged, "status": "ok",
                }))
                bar.update()
    bar.close()
    df = pd.concat([f for combo in combos for f in parts[combo]], ignore_index=True).reindex(columns=COLUMNS)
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
    # the whole-interval certificate for the link with all its modes (verify/pipeline/stages/certificates.py)
    rs = cert[(cert["kind"] == "truncation_robust_stability") & (cert.holds.astype(str) == "yes")]
    return {(r, c): str(g.alpha_range.iloc[0]) for (r, c), g in rs.groupby(["reading", "controller"])}


#: Symmetric-log threshold of the spectral-abscissa axis [1/s]: loops within 1e-4 1/s of the axis
#: (a lightly damped mode) would otherwise sit flat on zero.
_LINTHRESH = 1e-6
#: One colour per controller in every panel (the top legend names them for both rows).
_COLOURS = {"hinf": "tab:blue", "hybrid": "tab:orange", "smc": "tab:green"}


@legible
def figures(df: pd.DataFrame, study, certified: dict) -> dict:
    """Stability margin / H-inf norm and tracking error against alpha."""
    grid = np.sort(df.alpha.unique())
    out = {}
    if "noise" in df:
        df = df[df.noise.fillna("none") == "none"]  # the noisy rows have their own figure
    # the optimised designs (the recommended one among them) beside the paper's two readings
    readings = tuple(r for r in (*READINGS, "optimised") if (df.reading == r).any())
    fig, axes = plt.subplots(2, len(readings), figsize=(FIGURE_WIDTH_IN, 8.6), sharex=True, squeeze=False,
                             layout="constrained")
    for j, reading in enumerate(readings):
        sub = df[(df.reading == reading) & (df.reference == REFERENCES[0])]
        for kind, g in sub.groupby("controller", sort=True):
            words = registry.kind_words(kind)
            cert = certified.get((reading, kind))
            tag = f" (certified, all modes,\nα ∈ {cert})" if cert else ""
            line, = axes[0, j].plot(g.alpha, g.cl_max_real, marker=".", label=f"{words}{tag}",
                                    color=_COLOURS.get(kind))
            h = g.hinf_w_to_e.where(np.isfinite(g.hinf_w_to_e))
            if h.notna().any():
                axes[1, j].semilogy(g.alpha, h, marker=".", color=line.get_color(), label=words)
            else:
                axes[1, j].plot([], [], color=line.get_color(), label=f"{words}: not stable at any α")
        axes[0, j].plot(sub.alpha.unique(), df[df.reading == reading].groupby("alpha").ol_max_real.first(),
                        "k:", lw=1.2, label="open loop")
        axes[0, j].axhline(0, color="k", lw=0.6)
        axes[0, j].set_yscale("symlog", linthresh=_LINTHRESH)
        axes[0, j].set_title(f"{reading} reading")
        axes[1, j].set_xlabel("α [s/rad]")
        for ax in axes[:, j]:
            _shade(ax, study, grid)
        # under the panel: inside, the entries cover the curves they name
        axes[0, j].legend(loc="upper center", bbox_to_anchor=(0.5, -0.05), frameon=False, fontsize=MIN_FONT_PT)
        if any(t.endswith("not stable at any α")
               for t in axes[1, j].get_legend_handles_labels()[1]):
            axes[1, j].legend(loc="best", fontsize=MIN_FONT_PT)  # the one entry with no curve
    axes[0, 0].set_ylabel("largest real part of the\nclosed-loop poles [1/s]")
    axes[1, 0].set_ylabel("closed-loop H∞ norm w → e\n[rad/(N m)]")
    fig.suptitle("α sweep, linearised closed loop (shaded: anti-damped α < c/b; gaps: not stable)\n"
                 f"top: symmetric log axis, linear within ±{_LINTHRESH:g} 1/s")
    out["figures/sweep_stability.png"] = fig

    fig, axes = plt.subplots(len(REFERENCES), len(readings), figsize=(FIGURE_WIDTH_IN, 7.6), sharex=True,
                             squeeze=False, layout="constrained")
    for i, ref in enumerate(REFERENCES):
        for j, reading in enumerate(readings):
            ax = axes[i, j]
            sub = df[(df.reading == reading) & (df.reference == ref)]
            top = np.nanmax(sub.mse) if np.isfinite(sub.mse).any() else 1.0
            for kind, g in sub.groupby("controller", sort=True):
                div = g[g.diverged.astype(bool)]
                finite = np.isfinite(g.mse).any()
                line, = ax.semilogy(g.alpha, g.mse, marker=".", label=registry.kind_words(kind) if finite else None,
                                    color=_COLOURS.get(kind))
                if len(div):
                    ax.plot(div.alpha, np.full(len(div), top), "x", color=line.get_color(), ms=6,
                            label=None if finite else f"{registry.kind_words(kind)}: diverged at every α")
            _shade(ax, study, grid)
            ax.set_title(f"{reading}, {ref} reference")
            if j == 0:
                ax.set_ylabel("tracking MSE [rad²]")
            if i == len(REFERENCES) - 1:
                ax.set_xlabel("α [s/rad]")
    for j in range(len(readings)):
        # one legend per column, under it: inside a panel the entries cover the curves they name
        seen: dict = {}
        for ax in axes[:, j]:
            for hnd, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                seen.setdefault(lab, hnd)
        if seen:
            axes[-1, j].legend(seen.values(), seen.keys(), loc="upper center", bbox_to_anchor=(0.5, -0.16),
                               frameon=False, fontsize=MIN_FONT_PT)
    fig.suptitle("α sweep, nonlinear closed loop (×: diverged within the horizon)")
    out["figures/sweep_tracking.png"] = fig
    return out


def _leaves_range(study, df: pd.DataFrame) -> pd.Series:
    """Whether a row's largest tip deflection (sampled every 10 ms, before any divergence)
    exceeds SMALL_DEFLECTION_FRACTION of its link's length: the model no longer describes the arm."""
    labels = df.reading + "/" + df.controller
    length = {lab: registry.plant_for(study, lab).L for lab in labels.unique()}
    limit = labels.map(length) * SMALL_DEFLECTION_FRACTION
    return (df.max_abs_tip_m > limit).where(df.max_abs_tip_m.notna(), other=pd.NA).astype("boolean")


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    clean = sweep_table(ctx.study, progress=ctx.progress)
    designs = ctx.json("tables/design.json")
    noisy = noisy_rows(ctx.study, designs, progress=ctx.progress)
    opt = clean_optimised_rows(ctx.study, designs)
    df = pd.concat([clean, opt, noisy], ignore_index=True)[COLUMNS]
    df = df.sort_values(["reading", "controller", "reference", "noise", "alpha"], kind="stable"
                        ).reset_index(drop=True)
    df["leaves_small_deflection"] = _leaves_range(ctx.study, df)
    return {"tables/sweep.csv": df, **figures(pd.concat([clean, opt], ignore_index=True), ctx.study, _certified(ctx)),
            "figures/sweep_noise.png": noise_figure(noisy, ctx.study, designs)}


@legible
def noise_figure(noisy: pd.DataFrame, study=None, designs: dict | None = None):
    """The study metric under noise against alpha: every tuned design, each (reference, noise) cell."""
    readings = ("theta", "torque")
    fig, axes = plt.subplots(len(REFERENCES), len(readings), figsize=(FIGURE_WIDTH_IN, 7.6), sharex=True,
                             squeeze=False, layout="constrained")
    best = registry.recommended(designs) if designs else None
    order = [k for k in registry.REGISTRY]
    labels = sorted((noisy.reading + "/" + noisy.controller).unique(), key=order.index)
    colours = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    for i, ref in enumerate(REFERENCES):
        for j, non in enumerate(readings):
            ax = axes[i, j]
            sub = noisy[(noisy.reference == ref) & (noisy.noise == non)]
            for lab in labels:
                reading, ctrl = lab.split("/")
                g = sub[(sub.reading == reading) & (sub.controller == ctrl)].sort_values("alpha")
                if g.empty:
                    continue
                title = registry.spec(lab).title if lab in registry.REGISTRY else lab
                name = title + (" (recommended)" if lab == best else "")
                lw = 2.2 if lab == best else 1.1
                line, = ax.semilogy(g.alpha, g.metric, marker="." if lab != best else None, lw=lw,
                                    color=colours[lab], label=name if (i, j) == (0, 0) else None)
                bad = g[g.n_diverged > 0]
                if len(bad):
                    ax.plot(bad.alpha, np.full(len(bad), np.nanmax(sub.metric)), "x", color=line.get_color(), ms=6)
            ax.set_title(f"{ref}, noise on {'θ' if non == 'theta' else 'τ'}")
            if i == len(REFERENCES) - 1:
                ax.set_xlabel("α [s/rad]")
            if j == 0:
                ax.set_ylabel("mean |e|, t ≥ "
                              f"{study.simulation.metric_start:g} s [rad]" if study else "mean |e| [rad]")
    fig.legend(loc="outside lower center", ncol=2, frameon=False, fontsize=MIN_FONT_PT)
    fig.suptitle("Tracking under noise over the α sweep (×: a seed diverged)")
    return fig
