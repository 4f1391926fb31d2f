"""Stage ``certificates``: stability, gain and dissipativity certificates that are proofs (issue 5).

Every LMI certificate is posed on the linearised closed loop
(:func:`design.controllers.closed_loop_linear`: plant eq. 18, the 10 ms
derivative filter, the controller's linearisation) over the **whole**
interval alpha in [alpha_min, alpha_max] through its two vertices, solved by
Clarabel (SCS as second opinion) and re-checked in floats and in exact
rational arithmetic (:mod:`verify.exact`); it *holds* only if the exact check
passes.

Which certificates are ``required``
-----------------------------------
The study's recommended design is the ``corrected`` reading's hybrid
controller (issue 4: "what a control engineer would accept"). Required are
the four certificates of that design on the N-mode flexible model: robust
stability, the bounded-real bound w -> e, the passivity-type QSR supply
w -> theta_dot with rho > 0 (finite L2 gain), and the regional circle
criterion for the exponential term on |theta_dot| <= theta_dot_region. Nothing
about the ``paper`` reading is required: the study does not claim it; its
rows show what can and cannot be certified (its eq. 26 and eq. 30 arguments
are rows with holds = no). The list :data:`REQUIRED` is fixed here, before any
result is seen; the gate (:mod:`verify.gate`) fails if one of them does not hold.
The LMIs ignore the sampling; the sampled-data rows (below) check the loop as
simulated (ZOH at the sample rate, discrete derivative filter) and are reported
next to them, never required.

Outputs
-------
tables/certificates.csv
    ``certificate, model, controller, reading, alpha_range, solver,
    solver_status, margin, float_check, exact_check, holds, required``. ``margin``
    is the smallest eigenvalue of the matrices that must be positive definite
    (P, the negated LMI, multipliers) at the solver's solution; the solver was
    asked for >= eps. Eq. 26 / eq. 30 rows: ``margin`` is the minimum of the
    eq. 26 curve on the counter-example / the printed bound.
    Sampled-data rows (``sampled-data stability at <f_s> Hz ...``, one per
    controller of :data:`CONTROLLERS` on the flexible model) are not LMIs: the
    spectral radius of the exact one-sample map of the simulated loop
    (:mod:`verify.sampled`: ZOH at ``simulation.sample_rate_hz``, the discrete
    derivative filter, the policy's Jacobian at the origin) on a grid of
    :data:`SAMPLED_N_ALPHA` alphas over [alpha_min, alpha_max] (the points of
    :func:`verify.sweep.alphas` under configs/paper.toml; not read from the
    ``sweep`` section, which this stage's stamp does not hash). ``margin`` is
    minus the largest growth rate [1/s]; the row holds iff the growth rate is
    below ``-SAMPLED_TOL`` at every grid point. A grid check, not a proof.
    None is required.
tables/sampled.csv
    ``controller, reading, alpha, growth_rate_1_s, continuous_abscissa_1_s``:
    the sampled-data growth rate ``max ln|lambda(T)| f_s`` and the largest real
    part of the continuous-time linearisation's poles, per controller and grid
    alpha, rounded to 1e-10 1/s (their accuracy is ~1e-12 1/s).
tables/gain_bound.csv
    :mod:`verify.gain_bound`.
tables/eq26.csv
    The paper's eq. 26 curve along simulated runs (paper hybrid, sine and
    square, alpha in {-1, 0, 1}) with divergence; ``counter_example`` marks a
    run that diverges while the curve stays positive.
figures/eq26.png
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design.controllers import Controller, closed_loop_linear, make_controller  # noqa: E402
from design.params import Study  # noqa: E402
from design.plant import FlexibleLink, build_model  # noqa: E402
from design.simulate import simulate  # noqa: E402
from verify import gate as _gate  # noqa: E402, F401  (same code hash for `run` and `check`)
from verify import lmi  # noqa: E402
from verify.exact import CheckedCertificate, check_certificate  # noqa: E402
from verify.gain_bound import gain_bound_table  # noqa: E402
from verify.norms import hinf_norm  # noqa: E402
from verify.pipeline import StageContext  # noqa: E402
from verify.sampled import sampled_growth  # noqa: E402
from verify.stage_simulate import substantiation_curve  # noqa: E402

__all__ = ["COLUMNS", "REQUIRED", "CONTROLLERS", "SAMPLED_COLUMNS", "certificate_rows",
           "sampled_data_rows", "eq26_runs", "run"]

COLUMNS = ["certificate", "model", "controller", "reading", "alpha_range", "solver",
           "solver_status", "margin", "float_check", "exact_check", "holds", "required"]
#: label -> (reading, kind, overrides); K = the config's K_hinf unless overridden.
CONTROLLERS: dict[str, tuple[str, str, dict]] = {
    "paper/hybrid": ("paper", "hybrid", {}),
    "paper/hybrid K=2": ("paper", "hybrid", {"K_hinf": 2.0}),
    "paper/smc": ("paper", "smc", {}),
    "paper/hinf": ("paper", "hinf", {}),
    "corrected/hybrid": ("corrected", "hybrid", {}),
    "corrected/smc": ("corrected", "smc", {}),
    "corrected/hinf": ("corrected", "hinf", {}),
}
#: (certificate kind, controller label, model) that must hold for the recommended design.
REQUIRED = frozenset({
    ("robust_stability", "corrected/hybrid", "flexible"),
    ("bounded_real", "corrected/hybrid", "flexible"),
    ("qsr_passivity", "corrected/hybrid", "flexible"),
    ("circle_sector", "corrected/hybrid", "flexible"),
})
#: LMI certificates beyond robust stability are posed for these controllers.
FULL_SET = ("paper/hybrid", "corrected/hybrid")
EQ26_ALPHAS = (-1.0, 0.0, 1.0)
NORM_GRID = 201
#: Grid of the sampled-data rows: this many evenly spaced alphas, endpoints included.
SAMPLED_N_ALPHA = 201
#: A grid point is stable when the sampled-data growth rate is below -SAMPLED_TOL [1/s].
SAMPLED_TOL = 1e-9
#: Columns of tables/sampled.csv.
SAMPLED_COLUMNS = ["controller", "reading", "alpha", "growth_rate_1_s", "continuous_abscissa_1_s"]


def _g(x: float | None, d: int = 6) -> str:
    if x is None:
        return "none"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return f"{x:.{d}g}"


def _row(cert_text: str, kind: str, model_label: str, model_key: str, ctrl_label: str,
         reading: str, chk: CheckedCertificate | None, *, extra_fail: str = "",
         alpha_range: str = "") -> dict:
    required = (kind, ctrl_label, model_key) in REQUIRED
    if chk is None:
        raise ValueError("a certificate row needs a checked certificate")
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
    return {"certificate": text, "model": model_label, "controller": ctrl_label.split("/", 1)[1],
            "reading": reading, "alpha_range": alpha_range or c.alpha_range, "solver": solver,
            "solver_status": c.status, "margin": chk.margin, "float_check": fc, "exact_check": ex,
            "holds": "yes" if holds else "no", "required": "yes" if required else "no"}


def _sup_norm(poly: lmi.Polytope, n: int = NORM_GRID) -> float:
    vals = [hinf_norm(poly.ss(a), on_unstable="inf")
            for a in np.linspace(poly.alpha_lo, poly.alpha_hi, n)]
    return float(max(vals))


def _error_row(title: str, kind: str, model_label: str, model_key: str, ctrl_label: str,
               exc: Exception, alpha_range: str) -> dict:
    """A row for a certificate that could not even be posed (never an exception)."""
    msg = f"{type(exc).__name__}: {exc}"
    return {"certificate": f"{title} -- does not hold: {msg}", "model": model_label,
            "controller": ctrl_label.split("/", 1)[1], "reading": ctrl_label.split("/")[0],
            "alpha_range": alpha_range, "solver": "n/a", "solver_status": f"not solved ({msg})",
            "margin": math.nan, "float_check": "not run", "exact_check": "not run", "holds": "no",
            "required": "yes" if (kind, ctrl_label, model_key) in REQUIRED else "no"}


def _solvers() -> tuple[tuple[str, ...], str]:
    """Installed solvers of :data:`verify.lmi.SOLVERS` in order, and a note on missing ones.

    A missing primary (Clarabel) is passed on, so that every LMI row fails with
    :class:`verify.lmi.SolverUnavailableError`; a missing second opinion is noted.
    """
    import cvxpy as cp

    have = set(cp.installed_solvers())
    if lmi.SOLVERS[0] not in have:
        return lmi.SOLVERS, ""
    missing = [s for s in lmi.SOLVERS[1:] if s not in have]
    return (tuple(s for s in lmi.SOLVERS if s in have),
            "; ".join(f"second opinion {s}: not installed" for s in missing))


def _certs_for(study: Study, model: FlexibleLink, model_label: str, model_key: str,
               ctrl_label: str, ctrl: Controller, full: bool) -> list[dict]:
    d, cfg = study.disturbance, study.certificates
    eps = cfg.eps
    reading = ctrl_label.split("/")[0]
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

    jobs = [("robust_stability", "robust stability", stability)]
    if full:
        jobs += [("bounded_real", "bounded-real lemma w -> e", bounded),
                 ("qsr_passivity", "QSR dissipativity w -> theta_dot", passivity),
                 ("circle_sector", "circle criterion (regional)", sector)]
    rows = []
    for kind, title, job in jobs:
        try:
            text, chk, fail = job()
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            rows.append(_error_row(title, kind, model_label, model_key, ctrl_label, exc, rng))
            continue
        row = _row(text, kind, model_label, model_key, ctrl_label, reading, chk, extra_fail=fail)
        if note:
            row["solver"] += f" ({note})"
        rows.append(row)
    return rows


def certificate_rows(study: Study, *, progress: bool = False) -> list[dict]:
    """All LMI certificate rows (see module docstring)."""
    flex = build_model(study.plant, study.disturbance, study.discretisation)
    rigid = build_model(study.plant, study.disturbance, replace(study.discretisation, n_modes=0))
    tau_f = study.simulation.derivative_tau
    models = [(f"flexible N={flex.n_modes}, tau_f={tau_f:g}", "flexible", flex),
              (f"rigid, tau_f={tau_f:g}", "rigid", rigid)]
    rows = []
    for label, (reading, kind, over) in CONTROLLERS.items():
        try:
            ctrl = make_controller(study, reading, kind, **over)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # e.g. the corrected H-inf synthesis is not certified for this plant:
            # every certificate of this controller is a failed row, never a crash
            ctrl, ctrl_exc = None, exc
        for mlabel, mkey, model in models:
            if mkey == "rigid" and label not in FULL_SET:
                continue
            if ctrl is None:
                full = label in FULL_SET and mkey == "flexible"
                kinds = ("robust_stability", "bounded_real", "qsr_passivity", "circle_sector") if full \
                    else ("robust_stability",)
                rows += [_error_row(f"{k}: the controller could not be built", k, mlabel, mkey, label,
                                    ctrl_exc, f"[{study.disturbance.alpha_min:g}, {study.disturbance.alpha_max:g}]")
                         for k in kinds]
                continue
            t0 = time.perf_counter()
            rows += _certs_for(study, model, mlabel, mkey, label, ctrl,
                               full=label in FULL_SET and mkey == "flexible")
            if progress:
                print(f"  certificates {label} {mkey}: {time.perf_counter() - t0:.1f} s")
    return rows


def _grid_runs(grid: np.ndarray, bad: np.ndarray) -> str:
    """Contiguous runs of grid points where ``bad`` is True, e.g. ``[-1, -0.37]; [0.5]``."""
    out, i = [], 0
    while i < len(grid):
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(grid) and bad[j + 1]:
            j += 1
        out.append(f"[{grid[i]:.6g}, {grid[j]:.6g}]" if j > i else f"[{grid[i]:.6g}]")
        i = j + 1
    return "; ".join(out)


def sampled_data_rows(study: Study) -> tuple[list[dict], pd.DataFrame]:
    """Sampled-data stability rows (one per controller, flexible model) and tables/sampled.csv.

    See the module docstring. Deterministic: no randomness, fixed grid, values
    rounded to 1e-10 1/s.

    Returns
    -------
    rows : list of dict
        Rows with :data:`COLUMNS`; ``required`` from :data:`REQUIRED` (kind
        ``"sampled_data"``: none is required).
    table : DataFrame
        :data:`SAMPLED_COLUMNS`, one row per controller and grid alpha (NaN for a
        controller that could not be built).
    """
    d, sim = study.disturbance, study.simulation
    flex = build_model(study.plant, study.disturbance, study.discretisation)
    mlabel = f"flexible N={flex.n_modes}, tau_f={sim.derivative_tau:g}"
    grid = np.linspace(d.alpha_min, d.alpha_max, SAMPLED_N_ALPHA)
    rng = f"[{d.alpha_min:g}, {d.alpha_max:g}] ({SAMPLED_N_ALPHA}-point grid)"
    title = (f"sampled-data stability at {sim.sample_rate_hz:g} Hz (ZOH, discrete derivative "
             f"filter)")
    na = "n/a: not an LMI"
    rows, tables = [], []
    for label, (reading, kind, over) in CONTROLLERS.items():
        ctrl_name = label.split("/", 1)[1]
        required = "yes" if ("sampled_data", label, "flexible") in REQUIRED else "no"
        growth = ct = np.full(grid.size, np.nan)
        try:
            ctrl = make_controller(study, reading, kind, **over)
            growth = np.round(sampled_growth(flex, ctrl, grid, sim), 10)
            ct = np.round([float(np.max(np.linalg.eigvals(closed_loop_linear(flex, ctrl, a).A).real))
                           for a in grid], 10)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            msg = f"{type(exc).__name__}: {exc}"
            rows.append({"certificate": f"{title} -- does not hold: {msg}", "model": mlabel,
                         "controller": ctrl_name, "reading": reading, "alpha_range": rng,
                         "solver": "n/a", "solver_status": "n/a", "margin": math.nan,
                         "float_check": "not run", "exact_check": na, "holds": "no",
                         "required": required})
        else:
            gmax = float(np.max(growth))
            bad = ~(growth < -SAMPLED_TOL)
            holds = not bad.any()
            text = (f"{title}: max growth rate over {grid.size} alphas = {_g(gmax)} 1/s -- grid "
                    f"check, numerical, not a proof")
            if not holds:
                text += (f" -- does not hold: growth rate >= -{SAMPLED_TOL:g} 1/s at {int(bad.sum())} "
                         f"of {grid.size} alphas, alpha in {_grid_runs(grid, bad)} (continuous-time "
                         f"spectral abscissa there: max {_g(float(np.max(ct[bad])))} 1/s)")
            rows.append({"certificate": text, "model": mlabel, "controller": ctrl_name,
                         "reading": reading, "alpha_range": rng, "solver": "n/a",
                         "solver_status": "n/a", "margin": -gmax,
                         "float_check": "pass" if holds else "fail", "exact_check": na,
                         "holds": "yes" if holds else "no", "required": required})
        tables.append(pd.DataFrame({"controller": ctrl_name, "reading": reading, "alpha": grid,
                                    "growth_rate_1_s": growth, "continuous_abscissa_1_s": ct}))
    return rows, pd.concat(tables, ignore_index=True)[SAMPLED_COLUMNS]


def eq26_runs(study: Study) -> tuple[pd.DataFrame, dict]:
    """The paper's eq. 26 (M = 1) along simulated runs of the paper hybrid controller."""
    flex = build_model(study.plant, study.disturbance, study.discretisation)
    ctrl = make_controller(study, "paper", "hybrid")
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


def _eq26_figure(df: pd.DataFrame, curves: dict):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for (ref, a), (t, cur, _, _) in curves.items():
        axes[0].plot(t, cur, lw=1, label=f"{ref}, alpha = {a:g}")
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("eq. 26: int(theta^2 + tau^2) - theta^2/2")
    axes[0].set_yscale("symlog", linthresh=1e-3)
    axes[0].set_title("paper hybrid: eq. 26 along the runs")
    axes[0].legend(fontsize=7)
    ce = df[df["counter_example"]]
    if len(ce):
        r = ce.iloc[0]
        t, cur, th, td = curves[(r["reference"], r["alpha"])]
        axes[1].semilogy(t, np.abs(th) + 1e-12, label="|theta| [rad]")
        axes[1].semilogy(t, np.abs(td) + 1e-12, label="|theta_dot| [rad/s]")
        axes[1].semilogy(t, np.maximum(cur, 1e-12), label="eq. 26 curve (> 0)")
        axes[1].axvline(r["t_diverged"], color="k", ls="--", lw=0.8,
                        label="divergence (|theta_dot| > theta_dot_max)")
        axes[1].set_title(f"counter-example: paper hybrid, {r['reference']}, alpha = {r['alpha']:g}")
        axes[1].set_xlabel("t [s]")
        axes[1].legend(fontsize=7)
    else:
        axes[1].text(0.5, 0.5, "no diverging run with a positive curve", ha="center")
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
        {"certificate": f"paper eq. 23-26 dissipativity with supply eq. 24, M = 1 -- does not hold: {why}",
         "model": f"flexible N={study.discretisation.n_modes}, tau_f={study.simulation.derivative_tau:g}",
         "controller": "hybrid",
         "reading": "paper", "alpha_range": rng, "solver": "n/a", "solver_status": "n/a",
         "margin": margin, "float_check": na, "exact_check": na, "holds": "no", "required": "no"},
        {"certificate": "paper eq. 19/30 gain bound ||K|| <= 0.22 -- does not hold: the plant "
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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy "solution may be inaccurate"
        rows = certificate_rows(study, progress=ctx.progress)
    t1 = time.perf_counter()
    srows, sampled = sampled_data_rows(study)
    rows += srows
    if ctx.progress:
        print(f"  certificates sampled-data rows: {time.perf_counter() - t1:.1f} s")
    eq26, curves = eq26_runs(study)
    rows += _paper_rows(study, eq26)
    certs = pd.DataFrame(rows, columns=COLUMNS)
    gb = gain_bound_table(study, grid=np.linspace(study.disturbance.alpha_min,
                                                  study.disturbance.alpha_max, NORM_GRID))
    if ctx.progress:
        print(f"  certificates stage: {time.perf_counter() - t0:.1f} s")
    return {
        "tables/certificates.csv": certs,
        "tables/gain_bound.csv": gb,
        "tables/eq26.csv": eq26,
        "tables/sampled.csv": sampled,
        "figures/eq26.png": _eq26_figure(eq26, curves),
    }
