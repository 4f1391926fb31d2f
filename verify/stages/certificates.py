"""Stage ``certificates``: stability, gain and dissipativity certificates that are proofs.

What each row proves, by ``kind`` (:data:`verify.required.KINDS`):

* ``robust_stability`` / ``bounded_real`` / ``qsr_passivity`` / ``circle_sector``:
  LMIs on the continuous-time linearised loop (:func:`design.controllers.closed_loop_linear`:
  plant eq. 18 with the kept modes, the derivative filter, the controller's
  linearisation) over the whole interval alpha in [alpha_min, alpha_max] through its
  two vertices; ``rigid_robust_stability`` the same on the rigid link.
* ``truncation_*``: the same four for the link *with every omitted mode*
  (:mod:`verify.truncation`): the kept loop closed through the residual's passivity
  port with the proven residual index.
* ``sampled_robust_stability``: the one-sample map of the loop the simulator runs
  (ZOH at ``simulation.sample_rate_hz``, the discrete derivative filter, the
  controller's discrete states), covered in alpha cells with a proven Lipschitz
  bound (:mod:`verify.sampled_certificate`).
* ``paper_eq26`` / ``paper_eq30``: the paper's own arguments, refuted.

Every LMI is solved by Clarabel (SCS as second opinion) and re-checked in floats
and in exact rational arithmetic (:mod:`verify.exact`); a row *holds* only if the
exact check passes. Each reading's controllers are certified on that reading's
plant: the paper reading's undamped link (as printed), the corrected reading's
link with the damping assumption ``plant.zeta`` -- the ``model`` column names it.
``required`` marks :func:`verify.required.required_set`; ``margin`` is positive
when a row holds (smallest eigenvalue of the matrices that must be positive
definite; for sampled rows the smallest exact-check margin over the cells).

Outputs
-------
tables/certificates.csv
    :data:`verify.required.COLUMNS`.
tables/sampled.csv
    ``controller, reading, alpha, growth_rate_1_s, continuous_abscissa_1_s``: the
    sampled loop's growth rate max ln|lambda(T)| f_s and the continuous-time
    spectral abscissa on a 201-point alpha grid (a diagnostic beside the proof).
tables/sampled_cells.csv
    The cells of every sampled-data certificate (centre, radius, delta, margin, exact).
tables/gain_bound.csv
    :mod:`verify.gain_bound`.
tables/eq26.csv, figures/eq26.png
    The paper's eq. 26 curve along simulated runs, with its counter-example.
"""

from __future__ import annotations

import math
import time
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import registry  # noqa: E402
from design.controllers import Controller, closed_loop_linear  # noqa: E402
from design.params import Study  # noqa: E402
from design.plant import FlexibleLink  # noqa: E402
from design.readings import damping_label  # noqa: E402
from design.simulate import simulate  # noqa: E402
from verify import lmi  # noqa: E402
from verify.exact import CheckedCertificate, check_certificate  # noqa: E402
from verify.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402
from verify.gain_bound import gain_bound_table  # noqa: E402
from verify.metrics import substantiation_curve  # noqa: E402
from verify.norms import sup_hinf_norm  # noqa: E402
from verify.pipeline import StageContext  # noqa: E402
from verify.required import COLUMNS, required_set  # noqa: E402
from verify.sampled import sampled_growth  # noqa: E402
from verify.sampled_certificate import certify_sampled_loop  # noqa: E402
from verify.truncation import certify as certify_truncation  # noqa: E402

__all__ = ["COLUMNS", "CONTROLLERS", "FULL_SET", "SAMPLED_COLUMNS", "certificate_rows",
           "sampled_rows", "eq26_runs", "run"]

#: Controllers whose kept-mode and truncation certificates are posed (robust stability for all).
CONTROLLERS = ("paper/hybrid", "paper/hybrid_K2", "paper/smc", "paper/hinf",
               "corrected/hybrid", "corrected/smc", "corrected/hinf",
               "optimised/hybrid", "optimised/smc")
#: The full set (bounded-real, QSR, circle) is posed for these.
FULL_SET = ("paper/hybrid", "corrected/hybrid", registry.RECOMMENDED)
EQ26_ALPHAS = (-1.0, 0.0, 1.0)
NORM_GRID = 201
#: Grid of the sampled-data diagnostic table.
SAMPLED_N_ALPHA = 201
#: Columns of tables/sampled.csv.
SAMPLED_COLUMNS = ["controller", "reading", "alpha", "growth_rate_1_s", "continuous_abscissa_1_s"]
CELL_COLUMNS = ["controller", "reading", "cell", "alpha_lo", "alpha_hi", "alpha", "radius",
                "spectral_radius", "delta", "margin", "exact_check"]


def _g(x: float | None, d: int = 6) -> str:
    if x is None:
        return "none"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return f"{x:.{d}g}"


def _rng(study: Study) -> str:
    d = study.disturbance
    return f"[{d.alpha_min:g}, {d.alpha_max:g}]"


def _is_required(kind: str, label: str) -> str:
    return "yes" if (kind, label) in required_set() else "no"


def _row(kind: str, cert_text: str, model_label: str, label: str, chk: CheckedCertificate, *,
         extra_fail: str = "", alpha_range: str = "") -> dict:
    c = chk.cert
    holds = chk.holds and not extra_fail
    solver = c.solver
    if c.opinions:
        others = [f"{s}: {st}" for s, st, _ in c.opinions if s != c.solver]
        if others:
            solver += " (second opinion " + "; ".join(others) + ")"
    fc = "pass" if chk.float_passed else f"fail: {chk.float_reason}"
    ex = f"pass ({chk.exact.n_matrices} matrices)" if chk.exact.passed else f"fail: {chk.exact.reason}"
    text = cert_text
    if not holds:
        why = extra_fail or c.reason or (f"solver status {c.status!r}" if not c.solver_ok else "") \
            or (f"float check: {chk.float_reason}" if not chk.float_passed else "") \
            or f"exact check: {chk.exact.reason}"
        text += f" -- does not hold: {why}"
    reading, name = label.split("/", 1)
    return {"kind": kind, "certificate": text, "model": model_label, "controller": name,
            "reading": reading, "alpha_range": alpha_range or c.alpha_range, "solver": solver,
            "solver_status": c.status, "margin": chk.margin, "float_check": fc, "exact_check": ex,
            "holds": "yes" if holds else "no", "required": _is_required(kind, label)}


def _error_row(kind: str, title: str, model_label: str, label: str, exc: BaseException | str,
               alpha_range: str) -> dict:
    """A row for a certificate that could not even be posed (never an exception)."""
    msg = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    reading, name = label.split("/", 1)
    return {"kind": kind, "certificate": f"{title} -- does not hold: {msg}", "model": model_label,
            "controller": name, "reading": reading, "alpha_range": alpha_range, "solver": "n/a",
            "solver_status": f"not solved ({msg})", "margin": math.nan, "float_check": "not run",
            "exact_check": "not run", "holds": "no", "required": _is_required(kind, label)}


def _sup_norm(poly: lmi.Polytope, n: int = NORM_GRID) -> float:
    return sup_hinf_norm(poly.ss, np.linspace(poly.alpha_lo, poly.alpha_hi, n)).value


def _solvers() -> tuple[tuple[str, ...], str]:
    """Installed solvers of :data:`verify.lmi.SOLVERS` in order, and a note on missing ones."""
    import cvxpy as cp

    have = set(cp.installed_solvers())
    if lmi.SOLVERS[0] not in have:
        return lmi.SOLVERS, ""
    missing = [s for s in lmi.SOLVERS[1:] if s not in have]
    return (tuple(s for s in lmi.SOLVERS if s in have),
            "; ".join(f"second opinion {s}: not installed" for s in missing))


def model_label(model: FlexibleLink, tau_f: float, *, omitted: bool = False, sampled: str = "") -> str:
    """The ``model`` column: kept modes, basis, damping assumption, filter (and what else)."""
    if model.n_modes == 0:
        return f"rigid, tau_f={tau_f:g}"
    txt = f"flexible N={model.n_modes} ({model.basis}), {damping_label(model.plant)}, tau_f={tau_f:g}"
    if omitted:
        txt += ", + every omitted mode"
    if sampled:
        txt += f", {sampled}"
    return txt


def _kept_mode_rows(study: Study, model: FlexibleLink, mlabel: str, ctrl_label: str,
                    ctrl: Controller, full: bool, rigid: bool = False) -> list[dict]:
    d, cfg = study.disturbance, study.certificates
    eps = cfg.eps
    rng = f"[{d.alpha_min:g}, {d.alpha_max:g}]"
    solvers, note = _solvers()

    def f(a: float):
        return closed_loop_linear(model, ctrl, a)

    def polys():
        pe = lmi.polytope_from_function(f, d.alpha_min, d.alpha_max, inputs="w", outputs="e",
                                        name=f"{ctrl_label} w->e")
        pv = lmi.polytope_from_function(f, d.alpha_min, d.alpha_max, inputs="w",
                                        outputs="theta_dot", name=f"{ctrl_label} w->theta_dot")
        return pe, pv

    def stability():
        pe, _ = polys()
        rs = lmi.robust_stability(pe, eps=eps, solvers=solvers)
        which = ("common quadratic Lyapunov function" if rs.kind == "quadratic_stability"
                 else "parameter-dependent Lyapunov function P0 + alpha P1")
        return (f"robust stability for every alpha in the interval: {which}, margin t = "
                f"{_g(rs.bound)}", check_certificate(rs), "")

    def bounded():
        pe, _ = polys()
        norm = _sup_norm(pe)
        br = lmi.bounded_real(pe, eps=eps, solvers=solvers,
                              start=norm * 1.001 if math.isfinite(norm) else None)
        return (f"bounded-real lemma w -> e: ||T_we||_inf < gamma = {_g(br.bound, 8)} for every "
                f"alpha (sup over {NORM_GRID} alphas of hinf_norm: {_g(norm, 8)})",
                check_certificate(br), "")

    def passivity():
        _, pv = polys()
        qs = lmi.passivity_indices(pv, nu=cfg.qsr_nu, eps=eps, solvers=solvers)
        rho = qs.bound
        gain = ((1 + math.sqrt(1 + 4 * rho * cfg.qsr_nu)) / (2 * rho)) if rho and rho > 0 \
            else math.inf
        text = (f"QSR dissipativity w -> theta_dot, supply theta_dot w - rho theta_dot^2 + nu w^2 "
                f"(output-feedback passivity index rho = {_g(rho)}, nu = {_g(cfg.qsr_nu)}): implies "
                f"finite L2 gain w -> theta_dot <= {_g(gain)} and stability under any extra hub "
                f"anti-damping k with k + nu k^2 <= rho")
        fail = "" if (rho is not None and rho > 0) else \
            f"rho > 0 not certified (best certified rho = {_g(rho)})"
        return text, check_certificate(qs), fail

    def sector():
        _, pv = polys()
        r = cfg.theta_dot_region
        k1, k2 = lmi.exp_term_sector(d.b, r, d.alpha_min, d.alpha_max)
        sc = lmi.sector_certificate(pv, k1, k2, eps=eps, solvers=solvers)
        chk = check_certificate(sc)
        level = ""
        if chk.holds:
            P = np.asarray(sc.variables["P"])
            level = (f", invariant ellipsoid z'Pz <= {_g(lmi.invariant_level(P, pv.C @ pv.T, r))}"
                     " (z = T^-1 x)")
        ms = lmi.max_symmetric_sector(pv, eps=eps, solvers=solvers)
        kmax = math.sqrt(ms.bound) if ms.bound is not None and ms.bound > 0 else math.nan
        return (f"circle criterion, REGIONAL (|theta_dot| <= {_g(r)} rad/s, linearised "
                f"controller): phi = b (exp(-alpha theta_dot) - 1 + alpha theta_dot) in sector "
                f"[{_g(k1)}, {_g(k2)}] for every alpha{level}; largest certified symmetric sector "
                f"kappa = {_g(kmax)}", chk, "")

    jobs = [("rigid_robust_stability" if rigid else "robust_stability", "robust stability", stability)]
    if full:
        jobs += [("bounded_real", "bounded-real lemma w -> e", bounded),
                 ("qsr_passivity", "QSR dissipativity w -> theta_dot", passivity),
                 ("circle_sector", "circle criterion (regional)", sector)]
    rows = []
    for kind, title, job in jobs:
        try:
            text, chk, fail = job()
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            rows.append(_error_row(kind, title, mlabel, ctrl_label, exc, rng))
            continue
        row = _row(kind, text, mlabel, ctrl_label, chk, extra_fail=fail)
        if note:
            row["solver"] += f" ({note})"
        rows.append(row)
    return rows


def _truncation_rows(study: Study, model: FlexibleLink, label: str, ctrl: Controller,
                     full: bool) -> list[dict]:
    cfg = study.certificates
    kinds = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector") if full \
        else ("robust_stability",)
    solvers, note = _solvers()
    mlabel = model_label(model, ctrl.derivative_tau, omitted=True)
    rows = []
    for tc in certify_truncation(model, ctrl, kinds, eps=cfg.eps, qsr_nu=cfg.qsr_nu,
                                 theta_dot_region=cfg.theta_dot_region, solvers=solvers):
        kind = f"truncation_{tc.kind}"
        if tc.checked is None:
            rows.append(_error_row(kind, tc.text.split(" -- does not hold: ")[0], mlabel, label,
                                   tc.text.split(" -- does not hold: ")[-1], _rng(study)))
            continue
        row = _row(kind, tc.text.split(" -- does not hold: ")[0], mlabel, label, tc.checked,
                   alpha_range=_rng(study))
        if note:
            row["solver"] += f" ({note})"
        rows.append(row)
    return rows


def certificate_rows(study: Study, designs: dict | None = None, *, progress: bool = False
                     ) -> list[dict]:
    """Every LMI row: kept modes, rigid link, and kept + omitted modes.

    ``designs``: the optimised designs' values (``tables/design.json``).
    """
    rows = []
    tau_f = study.simulation.derivative_tau
    for label in CONTROLLERS:
        full = label in FULL_SET
        flex = registry.model_for(study, label)
        rigid = registry.model_for(study, label, n_modes=0)
        t0 = time.perf_counter()
        try:
            ctrl = registry.build(study, label, designs)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            kinds = (["robust_stability", "bounded_real", "qsr_passivity", "circle_sector"] if full
                     else ["robust_stability"])
            for k in kinds:
                rows.append(_error_row(k, f"{k}: the controller could not be built",
                                       model_label(flex, tau_f), label, exc, _rng(study)))
                rows.append(_error_row(f"truncation_{k}", f"truncation_{k}: the controller could not "
                                       "be built", model_label(flex, tau_f, omitted=True), label, exc,
                                       _rng(study)))
            continue
        rows += _kept_mode_rows(study, flex, model_label(flex, tau_f), label, ctrl, full)
        if full:
            rows += _kept_mode_rows(study, rigid, model_label(rigid, tau_f), label, ctrl, False,
                                    rigid=True)
        rows += _truncation_rows(study, flex, label, ctrl, full)
        if progress:
            print(f"  certificates {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    return rows


def sampled_rows(study: Study, designs: dict | None = None, *, progress: bool = False
                 ) -> tuple[list[dict], pd.DataFrame, pd.DataFrame]:
    """Sampled-data certificate rows, the diagnostic grid table and the cells table."""
    d, sim = study.disturbance, study.simulation
    grid = np.linspace(d.alpha_min, d.alpha_max, SAMPLED_N_ALPHA)
    rows, tables, cells = [], [], []
    for label in CONTROLLERS:
        reading, name = label.split("/", 1)
        model = registry.model_for(study, label)
        mlabel = model_label(model, sim.derivative_tau, sampled=f"ZOH {sim.sample_rate_hz:g} Hz")
        title = (f"sampled-data robust stability at {sim.sample_rate_hz:g} Hz (ZOH, discrete "
                 "derivative filter, controller's discrete states) for every alpha in the interval")
        growth = ct = np.full(grid.size, np.nan)
        t0 = time.perf_counter()
        try:
            ctrl = registry.build(study, label, designs)
            growth = np.round(sampled_growth(model, ctrl, grid, sim), 10)
            ct = np.round([float(np.max(np.linalg.eigvals(closed_loop_linear(model, ctrl, a).A).real))
                           for a in grid], 10)
            sc = certify_sampled_loop(model, ctrl, sim)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            rows.append(_error_row("sampled_robust_stability", title, mlabel, label, exc, _rng(study)))
        else:
            n_ok = sum(c.exact == "pass" for c in sc.cells)
            if sc.holds:
                margin = min(c.margin for c in sc.cells)
                text = (f"{title}: {sc.n_cells} alpha cells, each with its own Lyapunov matrix "
                        f"and a proven Lipschitz bound on the one-sample map, exactly re-checked "
                        f"(largest spectral radius at a cell centre {sc.max_spectral_radius:.10g}, "
                        f"growth rate {math.log(sc.max_spectral_radius) * sim.sample_rate_hz:.4g} 1/s)")
                ex = f"pass ({sc.n_cells} cells)"
            else:
                margin = math.nan
                text = f"{title} -- does not hold: {sc.reason}"
                ex = f"fail ({n_ok} of {sc.n_cells} cells passed before: {sc.reason})" if sc.cells \
                    else f"fail: {sc.reason}"
            rows.append({"kind": "sampled_robust_stability", "certificate": text, "model": mlabel,
                         "controller": name, "reading": reading, "alpha_range": _rng(study),
                         "solver": "discrete Lyapunov (scipy) per cell", "solver_status": "n/a",
                         "margin": margin, "float_check": "pass" if sc.holds else "fail",
                         "exact_check": ex, "holds": "yes" if sc.holds else "no",
                         "required": _is_required("sampled_robust_stability", label)})
            for k, c in enumerate(sc.cells):
                cells.append({"controller": name, "reading": reading, "cell": k, "alpha_lo": c.lo,
                              "alpha_hi": c.hi, "alpha": c.alpha,
                              "radius": c.radius, "spectral_radius": c.spectral_radius,
                              "delta": c.delta, "margin": c.margin, "exact_check": c.exact})
        tables.append(pd.DataFrame({"controller": name, "reading": reading, "alpha": grid,
                                    "growth_rate_1_s": growth, "continuous_abscissa_1_s": ct}))
        if progress:
            print(f"  sampled-data {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    return (rows, pd.concat(tables, ignore_index=True)[SAMPLED_COLUMNS],
            pd.DataFrame(cells, columns=CELL_COLUMNS))


def eq26_runs(study: Study) -> tuple[pd.DataFrame, dict]:
    """The paper's eq. 26 (M = 1) along simulated runs of the paper hybrid controller."""
    flex = registry.model_for(study, "paper/hybrid")
    ctrl = registry.build(study, "paper/hybrid")
    rows, curves = [], {}
    for ref in ("sine", "square"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate(flex, ctrl, np.asarray(EQ26_ALPHAS), ref, study.simulation)
        for i, a in enumerate(EQ26_ALPHAS):
            ok = np.isfinite(res.theta[i]) & np.isfinite(res.tau[i])
            t, th, tau = res.t[ok], res.theta[i][ok], res.tau[i][ok]
            td = res.theta_dot[i][ok] if res.theta_dot is not None else np.full(t.shape, np.nan)
            cur = substantiation_curve(t, th, tau, M=1.0)
            div = bool(res.diverged[i])
            positive = bool(np.all(cur[1:] > 0))
            rows.append({
                "reading": "paper", "controller": "hybrid", "K": ctrl.params.K_hinf,
                "reference": ref, "alpha": a, "diverged": div,
                "t_diverged": float(res.t_diverged[i]) if div else math.nan,
                "t_end": float(t[-1]), "eq26_min": float(np.min(cur[1:])),
                "eq26_end": float(cur[-1]), "max_abs_theta": float(np.max(np.abs(th))),
                "max_abs_theta_dot": float(np.max(np.abs(td))),
                "eq26_positive": positive, "counter_example": div and positive,
            })
            curves[(ref, a)] = (t, cur, th, td)
    return pd.DataFrame(rows), curves


@legible
def _eq26_figure(df: pd.DataFrame, curves: dict):
    """Left: eq. 26 along every run; right: the counter-example, each quantity on its own axis."""
    fig = plt.figure(figsize=(FIGURE_WIDTH_IN, 6.4))
    grid = fig.add_gridspec(2, 2)
    left = fig.add_subplot(grid[:, 0])
    for (ref, a), (t, cur, _, _) in curves.items():
        left.plot(t, cur, label=f"{ref}, α = {a:g}")
    left.set_xlabel("t [s]")
    left.set_ylabel("eq. 26 value [mixed units: rad² s + N² m² s − rad²]")
    left.set_yscale("symlog", linthresh=1e-3)
    left.set_title("paper hybrid: eq. 26 along the runs\n(symmetric log, linear within ±1e-3)")
    left.legend()
    ce = df[df["counter_example"]]
    top, bottom = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    if len(ce):
        r = ce.iloc[0]
        t, cur, th, td = curves[(r["reference"], r["alpha"])]
        top.semilogy(t, np.abs(th), color="tab:blue", label="|θ| [rad]")
        rate = top.twinx()
        rate.semilogy(t, np.abs(td), color="tab:orange", label="|θ̇| [rad/s]")
        top.set_ylabel("|θ| [rad]", color="tab:blue")
        rate.set_ylabel("|θ̇| [rad/s]", color="tab:orange")
        rate.grid(False)
        bottom.plot(t, cur, color="k", label="eq. 26 value")
        bottom.set_yscale("symlog", linthresh=1e-3)
        bottom.set_ylabel("eq. 26 value [mixed units]")
        bottom.set_xlabel("t [s]")
        for ax in (top, bottom):
            ax.axvline(r["t_diverged"], color="tab:red", ls="--", lw=1.0)
        bottom.text(r["t_diverged"], 0.5, " diverges", color="tab:red", transform=bottom.get_xaxis_transform())
        top.set_title(f"counter-example: paper hybrid, {r['reference']}, α = {r['alpha']:g}:\n"
                      f"the run diverges at {r['t_diverged']:.3g} s, the curve stays ≥ {r['eq26_min']:.3g}")
    else:
        top.text(0.5, 0.5, "no diverging run with a positive curve", ha="center", transform=top.transAxes)
        bottom.set_visible(False)
    fig.tight_layout()
    return fig


def _paper_rows(study: Study, eq26: pd.DataFrame) -> list[dict]:
    d = study.disturbance
    rng = f"[{d.alpha_min:g}, {d.alpha_max:g}]"
    ce = eq26[eq26["counter_example"]]
    if len(ce):
        r = ce.iloc[0]
        why = (f"supply ||theta||^2 + ||tau||^2 >= 0 whatever the system does; the paper hybrid "
               f"run ({r['reference']}, alpha = {r['alpha']:g}) diverges at t = {r['t_diverged']:.4g} s "
               f"while the curve stays >= {r['eq26_min']:.4g}")
        margin = float(r["eq26_min"])
    else:
        why = "supply ||theta||^2 + ||tau||^2 >= 0 whatever the system does (no counter-example run found)"
        margin = math.nan
    na = "n/a: not an LMI"
    return [
        {"kind": "paper_eq26",
         "certificate": f"paper eq. 23-26 dissipativity with supply eq. 24, M = 1 -- does not hold: {why}",
         "model": model_label(registry.model_for(study, "paper/hybrid"), study.simulation.derivative_tau),
         "controller": "hybrid",
         "reading": "paper", "alpha_range": rng, "solver": "n/a", "solver_status": "n/a",
         "margin": margin, "float_check": na, "exact_check": na, "holds": "no", "required": "no"},
        {"kind": "paper_eq30", "certificate": "paper eq. 19/30 gain bound ||K|| <= 0.22 -- does not hold: the plant "
                        "s/(s^2 + 0.2 alpha - 0.02) is never asymptotically stable, its H-inf norm "
                        "is infinite and eq. 30 gives K <= 0 (see gain_bound.csv)",
         "model": "eq. 30 plant", "controller": "hinf", "reading": "paper", "alpha_range": rng,
         "solver": "n/a", "solver_status": "n/a", "margin": 0.22, "float_check": na,
         "exact_check": na, "holds": "no", "required": "no"},
    ]


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    t0 = time.perf_counter()
    designs = ctx.json("tables/design.json")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate"
        rows = certificate_rows(study, designs, progress=ctx.progress)
    srows, sampled, cells = sampled_rows(study, designs, progress=ctx.progress)
    rows += srows
    eq26, curves = eq26_runs(study)
    rows += _paper_rows(study, eq26)
    certs = pd.DataFrame(rows, columns=COLUMNS)
    gb = gain_bound_table(study, grid=np.linspace(study.disturbance.alpha_min,
                                                  study.disturbance.alpha_max, NORM_GRID))
    if ctx.progress:
        print(f"  certificates stage: {time.perf_counter() - t0:.1f} s", flush=True)
    return {
        "tables/certificates.csv": certs,
        "tables/gain_bound.csv": gb,
        "tables/eq26.csv": eq26,
        "tables/sampled.csv": sampled,
        "tables/sampled_cells.csv": cells,
        "figures/eq26.png": _eq26_figure(eq26, curves),
    }
