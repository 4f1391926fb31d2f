"""Stage ``design``: every tuned design of the study, re-checked by simulation, and the recommendation.

Designs (issue 18; :mod:`design.registry`):

* ``baseline/pid``, ``baseline/lqg``, ``baseline/mixsyn`` -- linear feedbacks with the midrange
  feedforward, and ``adaptive/<family>`` -- linear feedbacks with the feedforward of the
  estimated alpha; each tuned by :func:`design.optimise.solve` on the design model of the
  sampled loop (:mod:`design.sampled_loop`), the same objective and constraints for all;
* ``optimised/smc`` and ``optimised/hybrid`` -- the paper's structure (:mod:`design.tune`'s
  controllers), tuned by the same solver on its linearisation with the switching term at its
  random-input describing-function gain (a variable tied by a fixed-point equality).

Every design is simulated with fresh noise seeds (10_000 + i, never used by the simulate,
sweep or Monte Carlo stages) under both noise readings on the sine and the square pulse at
``design.check_alphas`` alphas; beside each number the design model predicts, the simulation
measures it (``design_check.csv``). The recommended design is the one with the smallest mean
over the (reference, noise) cells of its worst-alpha measured metric among those with the
fewest diverged runs -- none, unless every design diverged somewhere
(:func:`verify.study.design_check.recommend`). A failed design raises :class:`design.optimise.DesignError`: the
runner then writes nothing, so the previous design and its tables stay.

Outputs
-------
tables/design.json
    ``{"designs": {label: {variable: value}}, "recommended": label}``: what the other stages
    build the designs from.
tables/design.csv
    One row per (design, quantity): variables with bounds and activity, solver status, KKT
    residuals, the worst-alpha metric per cell, each constraint's predicted worst value (for the
    linear families also ``qsr_floor``, the QSR condition of :mod:`design.passivity` on a dense
    frequency grid: imposed on the PID and mixsyn, reported for the LQG, ``design.<family>.qsr``).
tables/design_check.csv
    Per (design, reference, noise reading, alpha): runs, diverged, the measured metric beside
    the model's, the rms noise torque and rate beside the model's, and their relative
    differences.
tables/alpha_hat.csv, figures/alpha_hat.png
    How the adaptive designs' estimate of alpha converges on the same runs (final value and
    spread, error at 5 s and at the end, projected samples, resets).
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import multiprocessing
import os
import signal
import warnings
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import interrupts, registry  # noqa: E402
from design.optimise import (  # noqa: E402
    CELLS,
    Design,
    DesignError,
    noise_key,
    predict,
    problem_for,
    solve,
    worst_noise,
)
from design.params import Study  # noqa: E402
from design.simulate import simulate  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, MIN_FONT_PT, legible  # noqa: E402
from verify.study.design_check import recommend  # noqa: E402
from verify.study.metrics import metric_window  # noqa: E402

__all__ = ["CHECK_SEED0", "DESIGN_COLUMNS", "CHECK_COLUMNS", "design_rows", "check_rows", "recommend", "run",
           "relative_standard_error", "screened"]

#: First noise seed of the re-check (fresh: the simulate and sweep stages use SeedSequence spawns).
CHECK_SEED0 = 10_000
DESIGN_COLUMNS = ["design", "quantity", "value", "lower_bound", "upper_bound", "active", "note"]
CHECK_COLUMNS = ["design", "reference", "noise_on", "alpha", "n_runs", "diverged", "metric_sim",
                 "metric_model", "metric_rel_diff", "rms_noise_torque_sim", "rms_noise_torque_model",
                 "torque_rel_diff", "rms_noise_rate_sim", "rms_noise_rate_model", "rate_rel_diff",
                 "metric_rel_se", "torque_rel_se", "rate_rel_se", "certificate_screen"]


def _worker_init() -> None:
    # the parent takes Ctrl-C and SIGTERM and kills its workers: they never handle them
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _solve_one(study: Study, label: str, start: dict | None = None) -> Design | str:
    """The tuned design, or the reason none meets the constraints (a finding, not a failure of
    the stage: the other designs still go on)."""
    model = registry.model_for(study, label)
    try:
        return solve(problem_for(study, label, start), model, study.simulation, study.plant.J_rigid)
    except DesignError as exc:
        return str(exc)


def _warm_start(label: str, done: dict) -> dict | None:
    """An adaptive design starts from its family's baseline optimum (the same feedback family; only
    the feedforward differs), when that is known."""
    reading, fam = label.split("/", 1)
    base = done.get(f"baseline/{fam}") if reading == "adaptive" else None
    return dict(base.values) if isinstance(base, Design) else None


def _report(label: str, d: Design | str) -> None:
    # wall time is not reproducible: a message, never a table cell
    if isinstance(d, str):
        print(f"  design {label}: no design: {d}", flush=True)
    else:
        print(f"  design {label}: {d.seconds:.1f} s, {d.status}, {d.iterations} iterations", flush=True)


def _designs(study: Study, progress: bool) -> tuple[dict[str, Design | str], dict[str, tuple]]:
    """Every tuned design, solved on two processes (independent problems; each result is
    deterministic, so the order of completion changes nothing), and each design's re-check
    (:func:`_check_one`), started in the same pool the moment its design is known: it runs
    beside the solves still going on instead of after all of them."""
    labels = list(registry.tuned_labels(study))
    later = [k for k in labels if registry.spec(k).reading == "adaptive"]
    # the baselines an adaptive design waits for go first: theirs is the longest chain of solves
    chained = {f"baseline/{k.split('/', 1)[1]}" for k in later}
    first = sorted((k for k in labels if registry.spec(k).reading != "adaptive"), key=lambda k: k not in chained)
    out: dict = {}
    checks: dict = {}
    if len(labels) > 1 and os.environ.get("FLEXSTUDY_DESIGN_WORKERS", "2") != "1":
        ctx = multiprocessing.get_context("spawn")
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=ctx,
                                                      initializer=_worker_init)
        try:
            _pooled(study, pool, first, later, out, checks, progress)
        except BaseException:
            # interrupted (or a worker failed): the workers' solves are abandoned, not awaited
            for p in list(getattr(pool, "_processes", {}).values()):
                p.kill()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    else:
        for lab in first + later:
            out[lab] = _solve_one(study, lab, _warm_start(lab, out))
            if progress:
                _report(lab, out[lab])
    out = {k: out[k] for k in labels}  # registry order, whatever the order of completion
    if not any(isinstance(d, Design) for d in out.values()):
        raise DesignError("no tuned design meets the constraints: " + "; ".join(out.values()))
    return out, checks


def _pooled(study: Study, pool, first: list[str], later: list[str], out: dict, checks: dict,
            progress: bool, workers: int = 2) -> None:
    """:func:`_designs` on ``pool``: the solves of ``first``, each adaptive design of ``later`` once its
    family's baseline is solved (warm-started from it), and every design's re-check. At most
    ``workers`` tasks are in the pool at once, the rest wait here, so that what is ready goes
    next in this order: an adaptive design's solve (the end of the longest chain), another
    solve, a re-check."""
    waiting = [(1, i, "solve", lab, None) for i, lab in enumerate(first)]
    running: dict = {}
    pending = list(later)
    seq = len(waiting)
    while waiting or running:
        waiting.sort(key=lambda w: w[:2])
        while waiting and len(running) < workers:
            _, _, what, lab, arg = waiting.pop(0)
            fn = _solve_one if what == "solve" else _check_one
            running[(what, lab)] = pool.submit(fn, study, lab, arg)
        # short waits: the main thread must take Ctrl-C / SIGTERM at once
        done, _ = concurrent.futures.wait(running.values(), timeout=interrupts.POLL_S,
                                          return_when=concurrent.futures.FIRST_COMPLETED)
        for key in [k for k, f in running.items() if f in done]:
            what, lab = key
            res = running.pop(key).result()
            if what == "check":
                checks[lab] = res
                continue
            out[lab] = res
            if progress:
                _report(lab, res)
            if isinstance(res, Design):
                seq += 1
                waiting.append((2, seq, "check", lab, _round(res.values)))
        for lab in [k for k in pending if f"baseline/{k.split('/', 1)[1]}" in out]:
            pending.remove(lab)
            seq += 1
            waiting.append((0, seq, "solve", lab, _warm_start(lab, out)))
    for lab in pending:  # a family whose baseline is not tuned
        out[lab] = _solve_one(study, lab)


def _round(values: dict) -> dict:
    # six significant digits: what is written is the design (every later stage builds it from
    # these numbers), and solver noise in the last digits does not reach the report
    return {n: float(f"{v:.6g}") for n, v in values.items()}


def design_rows(study: Study, designs: dict[str, Design | str]) -> pd.DataFrame:
    """tables/design.csv (module docstring)."""
    rows = []
    for label, d in designs.items():
        if isinstance(d, str):
            rows.append({"design": label, "quantity": "solver_status", "value": math.nan,
                         "note": f"no design: {d}"})
            continue
        p = d.problem
        for name in p.family.variables:
            lo, hi = p.bounds[name]
            act = any(a.startswith(f"{name} ") for a in d.active)
            rows.append({"design": label, "quantity": name, "value": d.values[name], "lower_bound": lo,
                         "upper_bound": hi, "active": "yes" if act else "no", "note": "design variable"})
        rows.append({"design": label, "quantity": "solver_status", "value": float(d.iterations),
                     "note": f"{d.status} after {d.iterations} iterations (value) "
                             + ("derivative-free; " if d.status.startswith("Nelder-Mead") else
                                "with exact derivatives; ")
                             + f"alpha grid {', '.join(f'{a:g}' for a in d.alphas)} after {d.exchanges} "
                             "exchange(s)" + (f"; {'; '.join(d.notes)}" if d.notes else "")})
        for k in ("dual_infeasibility", "constraint_violation"):
            rows.append({"design": label, "quantity": f"kkt_{k}", "value": d.kkt.get(k, math.nan),
                         "note": "IPOPT's final scaled KKT residual"})
        for (ref, rd) in CELLS:
            rows.append({"design": label, "quantity": f"metric_{ref}_{rd}", "value": d.cells[(ref, rd)],
                         "note": f"predicted worst-alpha metric [rad], {ref}, noise on {rd}"})
        lim = p.limits
        worst = {q: max(v[q] for v in d.predictions.values()) for q in ("peak_tau", "peak_rate", "radius")}
        worst.update({f"{q}_{n}": max(worst_noise(v, q, n) for v in d.predictions.values())
                      for q in ("rms_tau", "rms_rate") for n in ("theta", "torque")})
        h = 1.0 / float(study.simulation.sample_rate_hz)
        cons = [("decay_rate", -math.log(worst["radius"]) / h, lim.decay_margin, math.inf, "1/s",
                 "slowest decay of the sampled loop (the worse of the loop at rest and along the sine), "
                 "-ln(spectral radius)/h", "decay_margin"),
                ("torque_rms_theta", worst["rms_tau_theta"], 0.0, lim.torque_rms_max, "N m",
                 "rms torque the angle noise causes", "torque_rms_theta"),
                ("torque_rms_torque", worst["rms_tau_torque"], 0.0, lim.torque_rms_max, "N m",
                 "rms torque under the torque noise (applied torque)", "torque_rms_torque"),
                ("rate_rms_theta", worst["rms_rate_theta"], 0.0, lim.rate_rms_max, "rad/s",
                 "rms hub rate the angle noise causes", "rate_rms_theta"),
                ("rate_rms_torque", worst["rms_rate_torque"], 0.0, lim.rate_rms_max, "rad/s",
                 "rms hub rate the torque noise causes", "rate_rms_torque"),
                ("step_peak_torque", worst["peak_tau"], 0.0, lim.torque_peak_max, "N m",
                 "peak feedback torque along a unit step", "torque_peak"),
                ("step_peak_rate", worst["peak_rate"], 0.0, lim.rate_peak_max, "rad/s",
                 "peak hub rate along a unit step", "rate_peak")]
        floors = [v["qsr_floor"] for v in d.predictions.values() if "qsr_floor" in v]
        if floors:  # the linear families (design.passivity); imposed or only reported
            rho, nu = p.qsr
            cons.append(("qsr_floor", min(floors), 0.0, math.inf, "rad/(N m s)",
                         f"min over frequency of Re T - rho |T|^2 + nu, T = w -> theta_dot (rho = "
                         f"design.qsr_rho_min = {rho:g}, nu = {nu:g}; "
                         + ("imposed" if p.qsr_imposed else "not imposed: design.<family>.qsr = false")
                         + ")", "qsr_passivity"))
        for q, v, lo, hi, unit, what, tag in cons:
            rows.append({"design": label, "quantity": q, "value": v, "lower_bound": lo, "upper_bound": hi,
                         "active": "yes" if tag in d.active else "no",
                         "note": f"constraint [{unit}]: {what}, worst over the alpha grid"
                                 + (" and the loop at rest and along the sine" if q.startswith(("torque_rms",
                                                                                               "rate_rms"))
                                    else "")})
    return pd.DataFrame(rows, columns=DESIGN_COLUMNS)


def _simulated(study: Study, model, ctrl, alphas: np.ndarray) -> tuple[dict, dict]:
    """Per (reference, reading): metric, noise torque and rate per run, diverged, run alphas;
    and the noisy runs themselves (the estimator's replay reads them, :func:`_alpha_hat_one`)."""
    spec = study.design
    run_alpha = np.repeat(alphas, spec.check_seeds)
    seeds = CHECK_SEED0 + np.arange(run_alpha.size)
    w = metric_window(study.simulation)
    out, runs = {}, {}
    for ref in ("sine", "square"):
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            clean = simulate(model, ctrl, run_alpha, ref, study.simulation, noise=False)
        for non in ("theta", "torque"):
            sim = replace(study.simulation, noise_on=non)
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                r = simulate(model, ctrl, run_alpha, ref, sim, noise=True, seeds=seeds)
            runs[(ref, non)] = r
            e = (r.theta_ref[None, :] - r.theta)[:, w]
            out[(ref, non)] = {
                "metric": np.mean(np.abs(e), axis=1),
                "torque": np.sqrt(np.mean((r.tau - clean.tau)[:, w] ** 2, axis=1)),
                "rate": np.sqrt(np.mean((r.theta_dot - clean.theta_dot)[:, w] ** 2, axis=1)),
                "diverged": r.diverged | clean.diverged, "alpha": run_alpha,
            }
    return out, runs


def _model_predictions(study: Study, label: str, values: dict, alphas: np.ndarray) -> dict | None:
    model = registry.model_for(study, label)
    return predict(problem_for(study, label), values, model, study.simulation, alphas, study.plant.J_rigid)


def _check_alphas(study: Study) -> np.ndarray:
    d = study.disturbance
    return np.linspace(d.alpha_min, d.alpha_max, study.design.check_alphas)


def _check_one(study: Study, label: str, values: dict) -> tuple:
    """One design's re-check: the simulation and the model's predictions at the check alphas,
    and for an adaptive design its estimate's history (:func:`_alpha_hat_one`) on the same runs."""
    ctrl = registry.build(study, label, {"designs": {label: values}})
    alphas = _check_alphas(study)
    sims, runs = _simulated(study, registry.model_for(study, label), ctrl, alphas)
    ahat = _alpha_hat_one(study, label, ctrl, runs) if registry.spec(label).reading == "adaptive" else None
    return sims, _model_predictions(study, label, values, alphas), ahat


def _checks(study: Study, designs: dict, done: dict | None) -> dict:
    """:func:`_check_one` of every design, those in ``done`` (made already) taken from it."""
    done = dict(done or {})
    for label, values in designs["designs"].items():
        if label not in done:
            done[label] = _check_one(study, label, values)
    return done


def relative_standard_error(per_run: np.ndarray, rms: bool) -> float:
    """Standard error of the re-check's estimate relative to it, from the spread over its runs
    (independent seeds): for the mean of the per-run values ``m = mean(x)``, ``sd(x) / (sqrt(n) m)``;
    for the rms over the runs ``sqrt(mean(x^2))`` (``rms``, x the per-run rms), by the delta method
    ``sd(x^2) / (2 sqrt(n) mean(x^2))``. NaN with fewer than 2 runs. It says how far the simulation's
    own sampling lets a model-against-simulation difference be resolved: the rel_diff columns are
    differences from an estimate with this error."""
    x = np.asarray(per_run, dtype=float)
    n = x.size
    if n < 2:
        return math.nan
    y = x**2 if rms else x
    mean = float(np.mean(y))
    if mean == 0.0:
        return math.nan
    return float(np.std(y, ddof=1) / (math.sqrt(n) * mean) / (2.0 if rms else 1.0))


def check_rows(study: Study, designs: dict, done: dict | None = None) -> tuple[pd.DataFrame, dict]:
    """tables/design_check.csv and the simulated numbers per design (for :func:`recommend`);
    ``done`` holds re-checks already made (:func:`_check_one`, label -> its result). The
    ``certificate_screen`` column reads "not screened" (:func:`screened` fills it in)."""
    alphas = _check_alphas(study)
    done = _checks(study, designs, done)
    rows, sims = [], {}
    for label in designs["designs"]:
        s, pred = done[label][0], done[label][1]
        sims[label] = s
        for (ref, non), v in s.items():
            for a in alphas:
                sel = v["alpha"] == a
                ok = sel & ~v["diverged"]
                sim_m = float(np.mean(v["metric"][ok])) if ok.any() else math.nan
                sim_t = float(np.sqrt(np.mean(v["torque"][ok] ** 2))) if ok.any() else math.nan
                sim_r = float(np.sqrt(np.mean(v["rate"][ok] ** 2))) if ok.any() else math.nan
                se_m, se_t, se_r = (relative_standard_error(v[k][ok], rms=k != "metric")
                                    for k in ("metric", "torque", "rate"))
                p = pred[float(a)] if pred is not None else None
                mod_m = p[f"metric_{ref}_{non}"] if p else math.nan
                mod_t = p[noise_key("rms_tau", ref, non)] if p else math.nan
                mod_r = p[noise_key("rms_rate", ref, non)] if p else math.nan
                rows.append({
                    "design": label, "reference": ref, "noise_on": non, "alpha": float(a),
                    "n_runs": int(sel.sum()), "diverged": int((sel & v["diverged"]).sum()),
                    "metric_sim": sim_m, "metric_model": mod_m, "metric_rel_diff": mod_m / sim_m - 1.0,
                    "rms_noise_torque_sim": sim_t, "rms_noise_torque_model": mod_t,
                    "torque_rel_diff": mod_t / sim_t - 1.0,
                    "rms_noise_rate_sim": sim_r, "rms_noise_rate_model": mod_r,
                    "rate_rel_diff": mod_r / sim_r - 1.0,
                    "metric_rel_se": se_m, "torque_rel_se": se_t, "rate_rel_se": se_r,
                    "certificate_screen": "not screened",
                })
    return pd.DataFrame(rows, columns=CHECK_COLUMNS), sims


def screened(study: Study, designs: dict, check: pd.DataFrame) -> pd.DataFrame:
    """``check`` with its ``certificate_screen`` column filled in: the designs in the order
    :func:`verify.study.design_check.recommend` ranks them, each screened
    (:func:`verify.study.screen.certificate_screen`: "holds" or "fails: <kind>") up to the first
    that holds; the rest stay "not screened"."""
    from verify.study.design_check import ranked
    from verify.study.screen import certificate_screen

    out = check.copy()
    for label in ranked(check):
        fails = certificate_screen(study, label, registry.build(study, label, designs))
        out.loc[out.design == label, "certificate_screen"] = f"fails: {fails}" if fails else "holds"
        if not fails:
            break
    return out


ALPHA_HAT_COLUMNS = ["design", "reference", "noise_on", "alpha", "n_runs", "alpha_hat_final_mean",
                     "alpha_hat_final_std", "alpha_hat_sigma_final", "abs_error_at_5s", "abs_error_at_final",
                     "projected_samples", "resets"]


def alpha_hat_rows(study: Study, designs: dict, done: dict | None = None) -> tuple[pd.DataFrame, dict]:
    """How the adaptive designs' estimate alpha_hat converges (fresh seeds, the check grid):
    table rows and the mean alpha_hat(t) per (design, reference, reading, alpha) for the figure;
    ``done`` as for :func:`check_rows`."""
    done = _checks(study, designs, done)
    rows, curves = [], {}
    for label in designs["designs"]:
        if registry.spec(label).reading != "adaptive":
            continue
        r, c = done[label][2]
        rows += r
        curves.update(c)
    return pd.DataFrame(rows, columns=ALPHA_HAT_COLUMNS), curves


def _alpha_hat_one(study: Study, label: str, ctrl, runs: dict) -> tuple[list[dict], dict]:
    """:func:`alpha_hat_rows` of one adaptive design, its estimator replayed on the re-check's noisy
    ``runs`` ((reference, reading) -> result, :func:`_simulated`): its rows and curves."""
    from design.adaptive import ekf_history

    alphas = _check_alphas(study)
    run_alpha = np.repeat(alphas, study.design.check_seeds)
    tau_cmd = [r.tau - (r.noise if non == "torque" else 0.0) for (_, non), r in runs.items()]
    # one replay of the estimator for every cell's runs at once: its loop over the samples
    # is the cost, the runs are a vector
    refs = [ref for (ref, _), r in runs.items() for _ in range(r.theta_m.shape[0])]
    hist = ekf_history(ctrl, np.vstack([r.theta_m for r in runs.values()]), np.vstack(tau_cmd),
                       reference=refs, fs=float(study.simulation.sample_rate_hz))
    nb, k5 = run_alpha.size, int(round(5.0 * study.simulation.sample_rate_hz))
    rows, curves = [], {}
    for c, ((ref, non), r) in enumerate(runs.items()):
        h = {k: v[c * nb:(c + 1) * nb] for k, v in hist.items()}
        for a in alphas:
            sel = run_alpha == a
            curves[(label, ref, non, float(a))] = (r.t, np.mean(h["alpha_hat"][sel], axis=0))
            rows.append({"design": label, "reference": ref, "noise_on": non, "alpha": float(a),
                         **_alpha_hat_summary(h, sel, float(a), k5)})
    return rows, curves


def _alpha_hat_summary(h: dict, sel: np.ndarray, a: float, k5: int) -> dict:
    """One row of tables/alpha_hat.csv from the estimator's history ``h`` of the runs ``sel``."""
    ah = h["alpha_hat"][sel]
    return {"n_runs": int(sel.sum()), "alpha_hat_final_mean": float(np.mean(ah[:, -1])),
            "alpha_hat_final_std": float(np.std(ah[:, -1])),
            "alpha_hat_sigma_final": float(np.mean(h["sigma"][sel, -1])),
            "abs_error_at_5s": float(np.mean(np.abs(ah[:, min(k5, ah.shape[1] - 1)] - a))),
            "abs_error_at_final": float(np.mean(np.abs(ah[:, -1] - a))),
            "projected_samples": int(h["projected"][sel].sum()), "resets": int(h["reset"][sel].sum())}


@legible
def alpha_hat_figure(curves: dict, study: Study):
    """alpha_hat(t) (mean over the seeds) against the true alpha, sine and square, both readings."""
    refs, readings = ("sine", "square"), ("theta", "torque")
    fig, axes = plt.subplots(len(refs), len(readings), figsize=(FIGURE_WIDTH_IN, 6.8), sharex=True,
                             sharey=True, squeeze=False, layout="constrained")
    d = study.disturbance
    labels = sorted({k[0] for k in curves})
    styles = {lab: ls for lab, ls in zip(labels, ("-", "--", ":", "-."), strict=False)}
    alphas = sorted({k[3] for k in curves})
    colours = {a: f"C{i}" for i, a in enumerate(alphas)}
    for i, ref in enumerate(refs):
        for j, non in enumerate(readings):
            ax = axes[i, j]
            for (lab, r_, n_, a), (t, ah) in curves.items():
                if r_ != ref or n_ != non:
                    continue
                ax.plot(t, ah, styles[lab], color=colours[a], lw=1.2,
                        label=f"{registry.spec(lab).title}, α = {a:g}" if (i, j) == (0, 0) else None)
                ax.axhline(a, color=colours[a], lw=0.6, alpha=0.6)
            ax.set_ylim(d.alpha_min - 0.05, d.alpha_max + 0.05)
            ax.set_title(f"{ref}, noise on {'θ' if non == 'theta' else 'τ'}")
            if i == len(refs) - 1:
                ax.set_xlabel("t [s]")
            if j == 0:
                ax.set_ylabel("estimate α̂ [s/rad]")
    fig.legend(loc="outside lower center", ncol=2, frameon=False, fontsize=MIN_FONT_PT)
    fig.suptitle("The estimate of α over a run (mean over the check seeds; thin lines: the true α).\n"
                 "On the square pulse the hub rests between edges: nothing excites α, α̂ holds its prior")
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    solved, done = _designs(study, ctx.progress)
    values = {k: _round(d.values) for k, d in solved.items() if isinstance(d, Design)}
    designs = {"designs": values}
    solved = {k: (replace(d, values=values[k]) if isinstance(d, Design) else d) for k, d in solved.items()}
    done = _checks(study, designs, done)  # the re-checks the pool did not make (a serial run)
    check = screened(study, designs, check_rows(study, designs, done)[0])
    best, _scores = recommend(check)
    designs["recommended"] = best
    ahat, curves = alpha_hat_rows(study, designs, done)
    out = {
        "tables/design.json": json.dumps(designs, indent=1, sort_keys=True) + "\n",
        "tables/design.csv": design_rows(study, solved),
        "tables/design_check.csv": check,
        "tables/alpha_hat.csv": ahat,
    }
    if curves:
        out["figures/alpha_hat.png"] = alpha_hat_figure(curves, study)
    return out
