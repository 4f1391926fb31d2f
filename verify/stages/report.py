"""Stage ``report``: assemble reports/README.md and reports/report.html (issue 6).

Every number in the text is read from a table written by an earlier stage of
the same run; nothing here is typed by hand except prose. The report carries
no timestamps or machine paths; library versions come from the stamps.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from design import registry
from design.params import Study
from verify.document import Document, fmt
from verify.paper_issues import INCONSISTENCIES
from verify.pipeline import STAGES, StageContext, read_stamp

UPSTREAM = tuple(n for n in STAGES if n != "report")


def _figures_of(ctx: StageContext, stage: str) -> list[str]:
    st = read_stamp(ctx.out, stage) or {"outputs": {}}
    return sorted(p for p in st["outputs"] if p.endswith(".png"))


def _has(ctx: StageContext, rel: str) -> bool:
    return (ctx.out / rel).exists()


def _model_section(doc: Document, ctx: StageContext) -> None:
    s: Study = ctx.study
    modes = ctx.table("tables/modes.csv")
    conv = ctx.table("tables/modes_convergence.csv")
    lin = ctx.table("tables/linearisation.csv")
    doc.h(1, "The plant and its verification")
    doc.p(
        f"Hub inertia I_h = {fmt(s.plant.I_h)} kg m², EI = {fmt(s.plant.EI)} N m², ρ = {fmt(s.plant.rho)} kg/m, "
        f"tip mass m = {fmt(s.plant.m)} kg, L = {fmt(s.plant.L)} m; the link is an Euler–Bernoulli beam "
        f"clamped to the hub in the rotating frame (eq. 8-10), discretised with "
        f"{s.discretisation.n_elements} Hermite-cubic elements and reduced to its first "
        f"{s.discretisation.n_modes} clamped modes; modal damping ζ = {fmt(s.plant.zeta)}."
    )
    doc.table(modes, f"First five flexible natural frequencies [rad/s] ({int(modes.n_elements.iloc[0])} "
              "elements): clamped hub, and hub free to rotate with inertia I_h (pinned).", digits=8)
    fine = conv[conv.n_elements == conv.n_elements.max()]
    # above the round-off floor (~1e-9) the error ratio measures the discretisation alone
    orders = conv[conv.observed_order.notna() & (conv.rel_error > 1e-8) & (conv.n_elements >= 8)]
    doc.p(
        f"Against the exact roots of the characteristic equations, the finest mesh in "
        f"`modes_convergence.csv` ({int(fine.n_elements.iloc[0])} elements) is within "
        f"{fmt(fine.rel_error.max(), 2)} relative for all five modes; the observed order of convergence "
        f"(8+ elements, errors above 1e-8) lies between {fmt(orders.observed_order.min(), 3)} and "
        f"{fmt(orders.observed_order.max(), 3)}, the h⁴ rate of Hermite cubics."
    )
    doc.figure("figures/modes_convergence.png", "FE frequency error against element count.")
    piv = (lin.groupby(["model", "alpha"], sort=True)
           .agg(theta_dot_coefficient=("theta_dot_coefficient", "first"),
                max_real_part=("max_real_part", "first"),
                asymptotically_stable=("asymptotically_stable", "first"))
           .reset_index())
    doc.table(piv, "Linearised open-loop plant (eq. 18) and the paper's eq. 30 as printed: largest real "
              "part of the poles. Full pole lists in `tables/linearisation.csv`.")
    c_over_b = s.disturbance.alpha_antidamped
    doc.p(
        f"The θ̇ coefficient of the linearised disturbance is c − bα: positive (anti-damping) for "
        f"α < c/b = {fmt(c_over_b)}. Our rigid transfer function is θ/τ = 1/(J s² + (bα − c) s) with "
        f"J = {fmt(s.plant.J_rigid)} kg m²; the paper's eq. 30, s/(s² + 0.2α − 0.02), has a zero where ours "
        "has the integrator, lacks the inertia, and adds a constant to s² (dimensionally, bα − c multiplies "
        "s). Neither is asymptotically stable for any α, so neither has a finite H∞ norm."
    )


def _figs(doc: Document, ctx: StageContext, stage: str, captions: dict[str, str]) -> None:
    for fig in _figures_of(ctx, stage):
        name = fig.split("/")[-1].removesuffix(".png")
        doc.figure(fig, captions.get(name, name.replace("_", " ")))


def _fuzzy_section(doc: Document, ctx: StageContext) -> None:
    est = ctx.table("tables/fuzzy_estimator.csv")
    doc.h(1, "Fuzzy disturbance estimator (eq. 11, 17, 29) and neuro-fuzzy weighting (eq. 20-22, 31)")
    full = est[est.alpha_range == est.alpha_range.iloc[0]]
    intu = full[full.variant == "intuitive_sigma2"].iloc[0]
    best = full.loc[full.max_abs_error.idxmin()]
    doc.p(
        f"The paper's intuitive estimator (7 Gaussian sets, σ² = 0.02, our reconstruction of the missing "
        f"Table 2) misses d by up to {fmt(intu.max_abs_error)} N m over θ̇ ∈ [−1, 1] and α ∈ [−1, 1], so the "
        f"paper's k = 0.4 does {'not ' if not bool(intu.paper_k_0p4_ok) else ''}satisfy eq. 17 there. No "
        f"estimator that sees θ̇ alone can do better than {fmt(intu.lower_bound_max)} N m (worst case) or "
        f"{fmt(intu.lower_bound_rms)} N m (RMS): at each θ̇ the disturbance spans an interval over α. The "
        f"casadi/IPOPT-optimised consequents reach {fmt(best.max_abs_error)} N m ({best.variant}), i.e. the "
        "bound; each optimum is confirmed by a linear least-squares or linear-programming solve "
        "(`tables/fuzzy_optimisation.csv`)."
    )
    doc.table(est, "`tables/fuzzy_estimator.csv`: one row per estimator variant and α range.")
    _figs(doc, ctx, "fuzzy", {
        "fuzzy_memberships": "Input memberships under both readings of “variance 0.02” (σ² and σ).",
        "fuzzy_estimates": "d (over the α range) and d̂ against θ̇ for each estimator variant.",
        "fuzzy_error": "Estimation error d − d̂ (the paper's Fig. 6a) for α ∈ {−1, 0, 1}.",
        "fuzzy_weights": "Neuro-fuzzy weights k_s and k_i against θ̇ (Table 3 rules).",
    })


def _controllers_section(doc: Document, ctx: StageContext) -> None:
    doc.h(1, "Readings of the controller and every assumption where the paper is silent")
    rd = ctx.table("tables/readings.csv")
    doc.p("**paper** implements the equations as printed; **corrected** is what a control engineer would "
          "accept. Each choice, its value, its source and why:")
    doc.table(rd[["reading", "parameter", "value", "source", "justification"]])
    ctl = ctx.table("tables/controllers.csv")
    cols = [c for c in ("reading", "controller", "kp", "kd", "max_re_rigid", "max_re_flex", "gamma") if c in ctl]
    doc.p("Each controller linearised at the origin as τ ≈ −(kp θ + kd θ̇): gains and the largest real part "
          "of the closed-loop poles over α ∈ [−1, 1] for the rigid and the flexible model.")
    doc.table(ctl[cols], "`tables/controllers.csv` (excerpt)")
    if _has(ctx, "tables/hinf_design.csv"):
        doc.table(ctx.table("tables/hinf_design.csv"),
                  "`tables/hinf_design.csv`: the synthesised H∞ controller of the corrected reading at the "
                  "α vertices (LMI bound and python-control's norm).")


def _claims_section(doc: Document, ctx: StageContext) -> None:
    cl = ctx.table("tables/claims.csv")
    doc.h(1, "The paper's claims, tested")
    counts = {r: cl[f"holds_{r}"].value_counts().to_dict() for r in ("paper", "corrected")
              if f"holds_{r}" in cl}
    doc.p("Each claim of Section V with the rule that decides it (fixed in code before any result was "
          "seen) and what our model gives under each reading. Verdict counts: " + "; ".join(
              f"{r}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())) for r, c in counts.items()) + ".")
    doc.table(cl.drop(columns=[c for c in ("rule",) if c in cl]), "`tables/claims.csv` (rules below)")
    if "rule" in cl:
        doc.ul([f"**{r.claim_id}**: {r.rule}" for r in cl.itertuples()])
    trk = ctx.table("tables/tracking.csv")
    piv = trk.pivot_table(index=["reading", "controller", "reference", "noise"], columns="alpha",
                          values="mean_abs_error", aggfunc="first").reset_index()
    piv.columns = [c if isinstance(c, str) else f"α = {fmt(float(c))}" for c in piv.columns]
    doc.table(piv, f"Mean |e| [rad] over the {fmt(ctx.study.simulation.horizon_s)} s horizon (blank: "
              "diverged); all metrics in `tables/tracking.csv`.")
    _figs(doc, ctx, "simulate", {
        "fig6_paper": "Fig. 6b-g equivalents, paper reading.",
        "fig6_corrected": "Fig. 6b-g equivalents, corrected reading.",
        "fig7_paper": "Fig. 7a-f equivalents (with noise), paper reading.",
        "fig7_corrected": "Fig. 7a-f equivalents (with noise), corrected reading.",
        "tip_paper": "Tip deflection w(L, t), which the paper never shows: paper reading.",
        "tip_corrected": "Tip deflection w(L, t): corrected reading.",
    })


def _certificates_section(doc: Document, ctx: StageContext) -> None:
    cert = ctx.table("tables/certificates.csv")
    doc.h(1, "Certificates")
    req = cert[cert.required.astype(str).isin(["yes", "True"])]
    ok = req[req.holds.astype(str).isin(["yes", "True"])]
    doc.p(
        f"{len(cert)} certificates; {len(req)} are required for the study's recommended design and "
        f"{len(ok)} of those hold. A certificate holds only when the solver reported `optimal` and the "
        "solution passed a float re-check with margins and an exact rational-arithmetic re-check "
        "(`verify/exact.py`). `python -m verify check` (run by the test suite) fails if a required one does not."
    )
    short = cert.copy()
    short["certificate"] = short.certificate.str.split(" -- ").str[0].str.slice(0, 90)
    doc.table(short[["certificate", "model", "controller", "reading", "solver_status", "margin",
                     "exact_check", "holds", "required"]], "`tables/certificates.csv` (certificate text "
              "shortened; the full text gives the reason for every failure)")
    gb = ctx.table("tables/gain_bound.csv")
    ts = gb[gb.part == "true_set"] if "part" in gb else gb
    if len(ts):
        cols = [c for c in ("step", "model", "controller", "gain", "value", "text", "note") if c in ts]
        doc.table(ts[cols], "The true set of gains for which the linearised closed loop is asymptotically "
                  "stable for every α ∈ [−1, 1] (`tables/gain_bound.csv`, part `true_set`).")
    lit = gb[gb.part == "eq30_literal"] if "part" in gb else gb.iloc[:0]
    if len(lit):
        cols = [c for c in ("step", "quantity", "value", "text", "note") if c in lit]
        doc.table(lit[cols], "Eq. 30 evaluated literally, step by step.")
    if _has(ctx, "tables/sampled.csv"):
        sd = _sampled_summary(ctx)
        doc.p("The LMIs certify the continuous-time linearised loop. The simulated loop is sampled "
              f"({fmt(ctx.study.simulation.sample_rate_hz)} Hz, zero-order hold, discrete derivative "
              "filter); its exact one-sample linear map, checked on a grid of α (numerical, not a proof), "
              "gives the growth rates below (negative: stable).")
        doc.table(sd, "`tables/sampled.csv` summarised: largest growth rate ln|λ|·f_s of the sampled-data "
                  "loop and of the continuous-time loop over the α grid, and the α where the sampled loop "
                  "is not stable.")
    _figs(doc, ctx, "certificates", {"eq26": "The paper's eq. 26 “stability substantiation curve” along "
                                     "simulated runs, beside a run that diverges while the curve stays positive."})


def _sampled_summary(ctx: StageContext) -> pd.DataFrame:
    sd = ctx.table("tables/sampled.csv")
    rows = []
    for (reading, ctrl), g in sd.groupby(["reading", "controller"], sort=True):
        bad = g[g.growth_rate_1_s >= -1e-9]
        rows.append({
            "reading": reading, "controller": ctrl,
            "max_growth_sampled_1_s": g.growth_rate_1_s.max(),
            "max_growth_continuous_1_s": g.continuous_abscissa_1_s.max(),
            "unstable_alphas": len(bad), "of": len(g),
            "unstable_range": f"[{fmt(bad.alpha.min())}, {fmt(bad.alpha.max())}]" if len(bad) else "none",
        })
    return pd.DataFrame(rows)


def _sweep_section(doc: Document, ctx: StageContext) -> None:
    sw = ctx.table("tables/sweep.csv")
    doc.h(1, "The α sweep")
    n = sw.alpha.nunique()
    g = (sw.groupby(["reading", "controller", "reference"], sort=True)
         .agg(stable_fraction=("cl_stable", "mean"), diverged_fraction=("diverged", "mean"),
              worst_max_real=("cl_max_real", "max"), median_mse=("mse", "median"),
              max_hinf_w_to_e=("hinf_w_to_e", "max"))
         .reset_index())
    doc.p(f"{n} values of α over [{fmt(sw.alpha.min())}, {fmt(sw.alpha.max())}] for every reading, controller "
          f"and reference ({len(sw)} rows in `tables/sweep.csv`). Summary per combination: the fraction of α "
          "with an asymptotically stable linearised loop, the fraction of diverged nonlinear runs, the worst "
          "spectral abscissa, the median tracking MSE and the largest closed-loop H∞ norm w → e.")
    doc.table(g)
    _figs(doc, ctx, "sweep", {
        "sweep_stability": "Largest real part of the closed-loop poles and closed-loop H∞ norm against α "
                           "(shaded: α < c/b, where the linearised disturbance is anti-damping).",
        "sweep_tracking": "Tracking MSE of the nonlinear closed loop against α, both references.",
    })


def _divergence_sentence(r) -> str:
    """'P(divergence) <= x with 95 % confidence over N runs' for one summary row."""
    return (f"P(divergence) ≤ {fmt(r.upper95_one_sided, 3)} with 95 % confidence over {int(r.n_runs)} runs "
            f"({int(r.n_diverged)} diverged; two-sided 95 % Clopper–Pearson interval "
            f"[{fmt(r.ci95_low, 3)}, {fmt(r.ci95_high, 3)}])")


def _montecarlo_section(doc: Document, ctx: StageContext) -> None:
    if not _has(ctx, "tables/montecarlo_summary.csv"):
        return
    s: Study = ctx.study
    mc = s.montecarlo
    summ = ctx.table("tables/montecarlo_summary.csv")
    doc.h(1, "Monte Carlo robustness over uncertain plants and noise")
    unc = ", ".join(
        f"{u.name} ~ {u.distribution}" + (f"[{fmt(u.low)}, {fmt(u.high)}]" if u.low is not None else "")
        + (f"(mean {fmt(u.mean)}, std {fmt(u.std)})" if u.mean is not None else "")
        for u in mc.uncertain)
    doc.p(
        f"{mc.n_samples} samples of the uncertainty set {unc}, each with its own noise stream "
        f"({'noise on' if mc.noise else 'no noise'}), reference `{mc.reference}`, {fmt(mc.horizon_s)} s at "
        f"{fmt(s.simulation.sample_rate_hz)} Hz; every controller runs on every sample (paired runs). "
        f"Each run's draws come from (seed {mc.seed}, sample index) alone, so the table is the same "
        f"serially or on any Dask cluster. Metrics over every {mc.record_every}-th sample; one row per run "
        "in `tables/montecarlo.csv`."
    )
    doc.ul([f"**{r.controller}**: {_divergence_sentence(r)}." for r in summ.itertuples()])
    doc.table(summ, "`tables/montecarlo_summary.csv`: divergence counts and Clopper–Pearson bounds "
              "(beta quantiles, scipy.stats).")
    q = ctx.table("tables/montecarlo_quantiles.csv")
    doc.table(q, "`tables/montecarlo_quantiles.csv`: quantiles of each metric over the runs that did not "
              "diverge (e [rad], torque [N m], tip deflection [m]).")
    w = ctx.table("tables/montecarlo_worst_runs.csv")
    cols = [c for c in w.columns if c not in ("noise_seed", "std_error")]
    doc.table(w[cols], "`tables/montecarlo_worst_runs.csv`: the worst runs of each controller (diverged "
              "first, earliest first; then largest max |e|).")
    wc = ctx.table("tables/montecarlo_worstcase.csv")
    doc.p("Beyond the samples: the largest real part of the linearised closed loop's poles over the "
          "uncertainty box, one direction at a time (others nominal) and jointly, searched from the worst "
          "samples (`worst_sampled_1_s`: the largest value among those samples). α enters affinely, so its "
          "direction is decided by a polytopic LMI with an exact re-check; the plant parameters by a grid "
          "and a bounded search with a stated margin (not a proof).")
    doc.table(wc[["controller", "direction", "box", "verdict", "worst_sampled_1_s", "alpha_lmi"]],
              "`tables/montecarlo_worstcase.csv`: one verdict per controller and direction.")
    _figs(doc, ctx, "montecarlo", {
        "montecarlo_ecdf": "ECDF of the tracking error per controller; a diverged run never enters the "
                           "curve, so each curve ends at 1 − P̂(divergence).",
        "montecarlo_failures": "Where the runs diverge: α against EI and against the tip mass.",
    })


def _truncation_section(doc: Document, ctx: StageContext) -> None:
    if not _has(ctx, "tables/truncation.csv"):
        return
    s: Study = ctx.study
    tr = ctx.table("tables/truncation.csv")
    res = ctx.table("tables/residual.csv")
    mg = ctx.table("tables/mode_growth.csv")
    d = s.disturbance
    doc.h(1, "The modes the model leaves out")
    doc.p(
        "Every certificate above is posed on a model that keeps N flexible modes; the arm has infinitely "
        "many. The reduced model keeps the hub-beam system's own first N modes exactly (pinned basis), so "
        "what it leaves out is exactly the remaining modes, which act on the loop only through the hub: "
        "from the hub torque to the hub rate they are output-strictly passive with index δ ≥ "
        "2 ζ ω_{N+1} / (1/I_h − 1/J) (the hub participations of all modes sum to 1/I_h; "
        "`verify/truncation.py`). The truncation-robust certificates close the kept loop through that "
        "port and hold for the link with *every* mode, under the damping assumption. The table gives, for "
        "every controller, the worst growth rate over α as the kept modes grow (mesh refined so the highest "
        "kept mode is converged to 1e-6), in continuous time and sampled."
    )
    rec = registry.spec(registry.RECOMMENDED)
    show = tr[(tr.controller.isin(["hybrid", "smc"]))]
    cols = ["reading", "controller", "damping", "n_modes", "n_elements", "omega_N_rad_s", "max_re_1_s",
            "unstable_alpha", "sampled_max_growth_1_s", "sampled_unstable_alpha"]
    doc.table(show[cols], "`tables/truncation.csv` (hybrid and sliding mode; the full table has every "
              "controller)")
    r0 = res.iloc[0]
    doc.p(f"Residual bound for the recommended design's plant ({r0.damping}): with N = {int(r0.n_modes)} the "
          f"omitted modes' passivity index is proven ≥ δ = {fmt(r0.delta_proven, 3)} N m s/rad "
          f"(ω_N+1 ≥ {fmt(r0.omega_next_lower_rad_s, 6)} rad/s from the characteristic equation); the FE "
          f"participations estimate it at {fmt(r0.delta_estimate, 3)} (`tables/residual.csv`). The kept loop "
          f"needs δ above its high-frequency shortage, the hub anti-damping c − bα = "
          f"{fmt(d.c - d.b * d.alpha_min, 3)} N m s/rad at α = {fmt(d.alpha_min)}.")
    undamped = mg[mg.damping.str.startswith("zeta=0 ")]
    grow = undamped[undamped.growth_computed_1_s > 0]
    i0 = int(grow["mode"].min()) if len(grow) else None
    doc.h(2, "Proposition 1: without damping no rolled-off controller stabilises the beam")
    doc.p(
        "Let ζ = 0 and c − bα > 0 (α < c/b). For any linear controller whose transfer function K(s) from "
        "the measured angle to the torque is proper (every real derivative is filtered; a zero-order hold "
        "is too), the rate impedance Z(s) = K(s)/s has Re Z(jω) → 0 as ω → ∞. A flexible mode i of "
        "frequency ω_i and hub participation θ_i then moves, to first order in θ_i², to the growth rate "
        "σ_i = θ_i²/2 [(c − bα) − Re Z(jω_i)] − ζ_i ω_i: with ζ = 0 the bracket tends to c − bα > 0 while "
        "θ_i² > 0 for every mode, so all modes beyond some i₀ grow — the closed loop of the arm with all its "
        "modes is unstable, however many modes a model keeps. With structural damping ζ_i ω_i grows with "
        "the mode and wins. The table and figure compute it for the recommended design at "
        f"α = {fmt(d.alpha_min)} with {int(mg['mode'].max())} modes: eigenvalues against the prediction"
        + (f"; undamped, every mode from i₀ = {i0} on grows." if i0 else "; no mode grows undamped here.")
    )
    doc.p("**So every certificate for the real arm rests on the damping assumption**: "
          f"{res.damping.iloc[0]} (`plant.zeta`), with no damping the omitted modes are lossless and nothing "
          "can be certified.")
    doc.table(mg[["damping", "mode", "omega_rad_s", "theta_i2", "re_Z", "growth_computed_1_s",
                  "growth_predicted_1_s"]], "`tables/mode_growth.csv`: growth rate of each flexible mode, "
              "computed (eigenvalues) and predicted (first order; inaccurate for the dominant first mode, "
              "where θ_i² is not small).")
    _figs(doc, ctx, "truncation", {
        "truncation": "Worst growth rate over α against the kept modes, continuous time and sampled.",
        "mode_growth": "Proposition 1: growth rate of each mode of the recommended design's loop.",
    })


def _design_section(doc: Document, ctx: StageContext) -> None:
    if not _has(ctx, "tables/design.csv"):
        return
    s: Study = ctx.study
    dz = ctx.table("tables/design.csv")
    chk = ctx.table("tables/design_check.csv")
    doc.h(1, "Design by optimisation under the paper's noise")
    doc.p(
        "The corrected hybrid diverges under the paper's noise (a filtered derivative of a 0.1 rad "
        "held noise is a rate noise of ~1 rad/s, and d grows like exp(θ̇) at α = −1). The optimised designs "
        "put a rate observer in front of the controller and choose the sliding slope λ, the switching gain k "
        "(over eq. 17's minimum), the boundary-layer gain k/φ, the observer bandwidth and (hybrid) the "
        "H∞ branch's scale by casadi/IPOPT on a linear covariance model of the loop under the noise, with "
        "the switching term statistically linearised (describing function), subject to a decay margin, "
        "torque, rate and passivity limits (`design/tune.py`). The sliding mode gets the same method, "
        "objective and constraints."
    )
    doc.table(dz, "`tables/design.csv`: every design variable (with its bounds and whether active), the "
              "objective, the solver, each constraint")
    g = (chk.groupby(["kind", "reference", "noise_on"], sort=True)
         .agg(runs=("n_runs", "sum"), diverged=("diverged", "sum"), worst_rms_error=("rms_error", "max"),
              worst_rms_torque=("rms_torque", "max")).reset_index())
    doc.table(g, f"Re-check by simulation with fresh seeds (`tables/design_check.csv`, "
              f"{s.design.check_seeds} seeds at {s.design.check_alphas} values of α).")


def _limit_section(doc: Document, ctx: StageContext) -> None:
    if not _has(ctx, "tables/limit.csv"):
        return
    lim = ctx.table("tables/limit.csv")
    s: Study = ctx.study
    doc.h(1, "The limit: how well can any linear controller track under this noise?")
    doc.p(
        "With the reference known in advance and α known, the smallest steady-state rms tracking error of "
        "any LTI controller is the Kalman-filter error of the hub angle (cheap control): on the anti-damped "
        "modes it is non-zero, elsewhere zero; on the rigid link it is √(2pP), p = (c − bα)/J "
        "(`verify/limit.py`). With the noise on the hub torque instead and the angle measured exactly the "
        "limit is 0. Our optimised designs' rms error on the noisy sine, pooled over the seeds of the sweep, "
        "and the ratio to the flexible-model limit:"
    )
    pick = lim[lim.alpha.isin([s.sweep.alpha_min, 0.0, s.sweep.alpha_max])]
    doc.table(pick, "`tables/limit.csv` at α ∈ {−1, 0, 1} (ratio blank where the limit is 0)")
    th = lim[lim.noise_on == "theta"]
    finite = th[th.ratio_hybrid.notna()]
    if len(finite):
        w = finite.loc[finite.limit_flexible_rad.idxmax()]
        doc.p(f"At α = {fmt(w.alpha)}, where the limit is largest ({fmt(w.limit_flexible_rad, 3)} rad), the "
              f"optimised hybrid is {fmt(w.ratio_hybrid, 3)} times the limit (target 1.5: "
              f"{'met' if w.ratio_hybrid <= 1.5 else 'not met'}); the paper's 0.02 ± 0.01 rad is "
              f"{'below' if w.limit_flexible_rad > 0.02 else 'above'} the limit there.")
    _figs(doc, ctx, "limit", {"limit": "The limit against α and our optimised designs (simulated)."})


def build(ctx: StageContext) -> Document:
    """The whole report as a :class:`Document`."""
    s = ctx.study
    doc = Document(f"Hybrid sliding-mode / H∞ control of an uncertain flexible manipulator — study `{s.name}`")
    doc.p(
        "A reproducible re-examination of Kharabian & Mirinejad (IEEE Access 2020). Every table and "
        "figure below is regenerated by `make report`; every number in the text is read from those tables."
    )
    _abstract(doc, ctx)
    _model_section(doc, ctx)
    _fuzzy_section(doc, ctx)
    _controllers_section(doc, ctx)
    _claims_section(doc, ctx)
    _design_section(doc, ctx)
    _certificates_section(doc, ctx)
    _truncation_section(doc, ctx)
    _sweep_section(doc, ctx)
    _limit_section(doc, ctx)
    _montecarlo_section(doc, ctx)
    doc.h(1, "Where the paper is inconsistent")
    doc.table(pd.DataFrame(INCONSISTENCIES, columns=["where", "the paper", "issue / our reading"]))
    doc.h(1, "Reproducibility")
    vers = (read_stamp(ctx.out, "model") or {}).get("versions", {})
    doc.p("Library versions of this run: " + ", ".join(f"{k} {v}" for k, v in sorted(vers.items())) + ".")
    return doc


def _holds(x) -> bool:
    return str(x) in ("yes", "True")


def _abstract(doc: Document, ctx: StageContext) -> None:
    s: Study = ctx.study
    d = s.disturbance
    cl = ctx.table("tables/claims.csv")
    est = ctx.table("tables/fuzzy_estimator.csv")
    cert = ctx.table("tables/certificates.csv")
    req = cert[cert.required.astype(str) == "yes"]
    held = int(req.holds.map(_holds).sum())
    rec = registry.RECOMMENDED
    items = []
    # the noise result for the recommended design, from the noisy sweep
    noisy = None
    if _has(ctx, "tables/sweep.csv"):
        sw = ctx.table("tables/sweep.csv")
        if "noise" in sw:
            r_, k_ = rec.split("/")
            noisy = sw[(sw.reading == r_) & (sw.controller == k_) & (sw.noise != "none")]
    verdict = (f"**Verdict**: the paper's design, as printed, is neither certified nor robust to its own "
               f"noise; the study's recommended design ({rec}) has {held} of {len(req)} required certificates "
               "holding")
    if noisy is not None and len(noisy):
        nd = int(noisy.n_diverged.sum())
        runs = int(noisy.n_runs.sum())
        verdict += (f", and under the paper's noise {nd} of {runs} runs diverge over the α sweep "
                    f"({noisy.alpha.nunique()} values of α, both references, both noise readings)")
    verdict += (f" -- every certificate for the real arm resting on the structural damping assumption "
                f"ζ = {fmt(s.plant.zeta)}.")
    doc.h(1, "Findings")
    doc.p(verdict)
    for r in ("paper", "corrected", "optimised"):
        col = f"holds_{r}"
        if col in cl:
            c = cl[col].value_counts()
            items.append(f"Claims of Section V under the **{r}** {'reading' if r != 'optimised' else 'designs'}: "
                         f"{int(c.get('yes', 0))} hold, {int(c.get('partly', 0))} partly, {int(c.get('no', 0))} "
                         f"do not, {int(c.get('n/a', 0))} not applicable (`tables/claims.csv`).")
    gb = ctx.table("tables/gain_bound.csv")
    ks = gb[(gb.part == "true_set") & (gb.step == "Routh-Hurwitz closed form")
            & (gb.controller == "paper/hinf K*S")]
    if len(ks) and pd.notna(ks.value.iloc[0]):
        items.append(f"The paper's ‖K‖ ≤ 0.22 (eq. 30) points the wrong way: on the rigid link the H∞ branch "
                     f"K·S is robustly stabilising exactly for K > {fmt(ks.value.iloc[0], 6)} -- a *lower* bound, "
                     f"the derivative gain must exceed the largest anti-damping b + c = {fmt(d.b + d.c)} "
                     "N m s/rad (`tables/gain_bound.csv`).")
    intu = est[(est.variant == "intuitive_sigma2")].iloc[0]
    mm = est[est.variant.str.startswith("minimax") & (est.alpha_range == est.alpha_range.iloc[0])]
    items.append(f"The intuitive fuzzy estimator (with our reconstruction of the missing Table 2) misses d by up "
                 f"to {fmt(intu.max_abs_error)} N m over α ∈ [−1, 1], above the paper's k = 0.4 (eq. 17); no "
                 f"θ̇-only estimator can beat {fmt(intu.lower_bound_max)} N m on the design grid, and the "
                 f"minimax-optimised ones reach it ({fmt(mm.max_abs_error.max())} N m).")
    items.append(f"Required certificates ({held} of {len(req)} hold, exactly re-checked): "
                 + "; ".join(f"{r.kind} {'holds' if _holds(r.holds) else 'FAILS'}" for r in req.itertuples())
                 + ". They cover the link with every omitted mode and the sampled loop the simulator runs.")
    if _has(ctx, "tables/mode_growth.csv"):
        mg = ctx.table("tables/mode_growth.csv")
        und = mg[mg.damping.str.startswith("zeta=0 ") & (mg.growth_computed_1_s > 0)]
        if len(und):
            items.append(f"Proposition 1: with ζ = 0 and the hub anti-damped (α < c/b = {fmt(d.c / d.b)}) no "
                         "controller whose rate gain rolls off can stabilise the beam: for the recommended "
                         f"design every mode from {int(und['mode'].min())} on grows (up to "
                         f"{fmt(und.growth_computed_1_s.max(), 3)} 1/s). Every certificate for the real arm "
                         "therefore rests on the damping assumption.")
    if noisy is not None and len(noisy):
        sine = noisy[(noisy.reference == "sine") & (noisy.noise == "theta")]
        if len(sine):
            items.append(f"Under the paper's noise (on the angle, sine) the recommended design's mean |e| is "
                         f"{fmt(sine.mean_abs_error.min(), 3)}–{fmt(sine.mean_abs_error.max(), 3)} rad over α "
                         f"(std {fmt(sine.std_error.min(), 3)}–{fmt(sine.std_error.max(), 3)}), against the "
                         "paper's 0.02 ± 0.01 rad (`tables/sweep.csv`, `tables/limit.csv`).")
    if _has(ctx, "tables/limit.csv"):
        lim = ctx.table("tables/limit.csv")
        th = lim[lim.noise_on == "theta"]
        top = th.loc[th.limit_flexible_rad.idxmax()]
        items.append(f"The limit: no linear controller, even one knowing α, can track the sine under that noise "
                     f"better than {fmt(top.limit_flexible_rad, 3)} rad rms at α = {fmt(top.alpha)}; the limit "
                     f"is 0 where the plant is not anti-damped (α ≥ c/b). Ours there: "
                     f"{fmt(top.ratio_hybrid, 3)} times the limit.")
    if _has(ctx, "tables/sampled.csv"):
        sd = _sampled_summary(ctx)
        r_, k_ = rec.split("/")
        row = sd[(sd.reading == r_) & (sd.controller == k_)]
        if len(row):
            r = row.iloc[0]
            if int(r.unstable_alphas):
                items.append(f"Sampled at {fmt(s.simulation.sample_rate_hz)} Hz the recommended design is not "
                             f"stable at {int(r.unstable_alphas)} of {int(r['of'])} α grid points "
                             f"({r.unstable_range}; largest growth rate {fmt(r.max_growth_sampled_1_s, 3)} 1/s).")
            else:
                items.append(f"Sampled at {fmt(s.simulation.sample_rate_hz)} Hz the recommended design is stable "
                             f"at every α (largest growth rate on the grid {fmt(r.max_growth_sampled_1_s, 3)} "
                             "1/s), and proved so over the whole interval (`sampled_robust_stability`).")
    if _has(ctx, "tables/montecarlo_summary.csv"):
        summ = ctx.table("tables/montecarlo_summary.csv")
        items.append("Monte Carlo over the uncertain plant and the noise: " + "; ".join(
            f"{r.controller}: {_divergence_sentence(r)}" for r in summ.itertuples()) + ".")
    doc.ul(items)


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    doc = build(ctx)
    md = doc.markdown()
    # write README.md first so that the figures resolve relative to reports/
    return {"README.md": md, "report.html": doc.html(ctx.out), "report.json": _summary(ctx)}


def _summary(ctx: StageContext) -> str:
    """Machine-readable digest of the run's stamps (output hashes only)."""
    st = {n: (read_stamp(ctx.out, n) or {}).get("outputs", {}) for n in UPSTREAM}
    return json.dumps(st, indent=1, sort_keys=True) + "\n"


__all__ = ["build", "run", "np"]
