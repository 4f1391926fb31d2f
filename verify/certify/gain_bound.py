"""The paper's gain bound (eq. 30), as printed and as it should be.

Three parts, one table (``tables/gain_bound.csv``, :func:`gain_bound_table`):

``eq30_literal``
    Eq. 30 evaluated step by step. The plant s / (s^2 + 0.2 alpha - 0.02) has
    no s term in its denominator: its poles sum to zero, so it is never
    asymptotically stable (real poles +-r for alpha < 0.1, a double pole at 0
    for alpha = 0.1, imaginary poles for alpha > 0.1). Its H-infinity norm is
    infinite for every alpha; ``control.norm`` returns the L-infinity norm,
    1 / (2 sqrt(0.02 - 0.2 alpha)) for alpha < 0.1 and infinity otherwise. The
    split of line 3 is not an identity of norms, and neither reading of it
    gives 0.22; 0.22 = 0.02 + 0.2 = c + b max|alpha| = b + c follows only if
    ||s / (s^2 - 0.02)||^-1 is read as the constant 0.02. That number is the
    largest anti-damping c - b alpha of the linearised disturbance (eq. 18).
``true_set``
    For each reading and controller, the set of gains for which the
    linearised closed loop (:func:`design.controllers.closed_loop_linear`) is
    asymptotically stable for every alpha in [alpha_min, alpha_max]: rigid
    link in closed form (Routh-Hurwitz, :func:`verify.certify.robust.rigid_pd_gain_set`)
    and by the guardian map; N-mode link by the guardian map with the
    boundary bisected (tolerance reported). For the ``paper`` reading the gain
    is K (``K_hinf``), for ``corrected`` it is ``hinf_scale`` (the factor on the
    synthesised controller; the paper's K = 0.22 corresponds to 1).
``closed_loop_hinf``
    sup over the alpha sweep of the closed-loop H-infinity norm from the hub
    disturbance torque w to the tracking error e, for K = 0.22 and K = 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import control
import numpy as np
import pandas as pd

from design.controllers import Controller, closed_loop_linear, make_controller
from design.params import Study
from design.plant import FlexibleLink, build_model, paper_eq30_tf
from design.readings import reading_plant
from verify.certify import lmi
from verify.certify.norms import NORM_RTOL, hinf_norm, linf_norm, sup_hinf_norm
from verify.certify.robust import Interval, format_set, gain_set, rigid_pd_gain_set, robustly_hurwitz

__all__ = ["COLUMNS", "eq30_rows", "true_set_rows", "closed_loop_rows", "gain_bound_table",
           "K_GRID", "SCALE_GRID", "EQ30_ALPHAS"]

COLUMNS = ["part", "step", "model", "controller", "gain", "quantity", "value", "text",
           "tolerance", "note"]
EQ30_ALPHAS = (-1.0, -0.5, 0.0, 0.05, 0.1, 0.5, 1.0)
#: Gains scanned for the true sets (both signs, log-spaced, and 0).
K_GRID = np.concatenate([-np.logspace(3, -3, 25), [0.0], np.logspace(-3, 3, 25)])
#: hinf_scale values scanned for the corrected reading (the scale is >= 0).
SCALE_GRID = np.concatenate([[0.0], np.logspace(-3, 3, 37)])
#: Bisection tolerance of the boundaries (relative).
RTOL = 1e-9

_PAPER_CASES = (("hinf", "e"), ("hinf", "S"), ("hinf", "e_dot"), ("hybrid", "e"),
                ("hybrid", "S"), ("hybrid", "e_dot"))


def _row(**kw) -> dict:
    base = dict.fromkeys(COLUMNS, "")
    base.update(value=math.nan, tolerance=math.nan)
    base.update(kw)
    return base


# --------------------------------------------------------------------------- eq. 30 literally
def eq30_rows(study: Study) -> list[dict]:
    """Eq. 30 evaluated step by step (see module docstring)."""
    d = study.disturbance
    b, c = d.b, d.c
    amax = max(abs(d.alpha_min), abs(d.alpha_max))
    tf = "s/(s^2 + 0.2 alpha - 0.02)"
    rows = []
    worst_linf = 0.0
    for a in EQ30_ALPHAS:
        if not d.alpha_min <= a <= d.alpha_max:
            continue
        G = paper_eq30_tf(a, d)
        p = np.roots([1.0, 0.0, b * a - c])
        rows.append(_row(part="eq30_literal", step="1 poles", model="eq. 30 plant",
                         quantity=f"max Re pole at alpha = {a:g}", value=float(np.max(p.real)),
                         text=" ".join(f"{z:.6g}" for z in np.sort_complex(p)),
                         note="poles sum to 0 (no s term): never asymptotically stable"))
        h = hinf_norm(G, on_unstable="inf")
        rows.append(_row(part="eq30_literal", step="1 H-inf norm", model="eq. 30 plant",
                         quantity=f"||{tf}||_H-inf at alpha = {a:g}", value=h,
                         text="verify.certify.norms.hinf_norm", tolerance=NORM_RTOL,
                         note="infinite: not asymptotically stable"))
        lv = linf_norm(G)
        cf = 1.0 / (2.0 * math.sqrt(c - b * a)) if c - b * a > 0 else math.inf
        worst_linf = max(worst_linf, lv)
        rows.append(_row(part="eq30_literal", step="1 L-inf norm", model="eq. 30 plant",
                         quantity=f"control.norm({tf}, 'inf') at alpha = {a:g}",
                         value=float(control.norm(G, "inf", tol=NORM_RTOL, method="slycot",
                                                  print_warning=False)) if math.isfinite(lv)
                         else math.inf,
                         text=f"closed form 1/(2 sqrt(c - b alpha)) = {cf:.10g}",
                         tolerance=NORM_RTOL,
                         note="the L-inf norm, finite only for alpha < c/b; not an H-inf norm"))
    rows.append(_row(part="eq30_literal", step="2 K <= inf_alpha ||T||^-1", model="eq. 30 plant",
                     quantity="H-inf reading", value=0.0,
                     text="||T||_H-inf = inf for every alpha", note="K <= 0: no gain at all"))
    rows.append(_row(part="eq30_literal", step="2 K <= inf_alpha ||T||^-1", model="eq. 30 plant",
                     quantity="L-inf reading", value=0.0 if math.isinf(worst_linf) else 1 / worst_linf,
                     text=("sup_alpha ||T||_L-inf = inf" + (f" (alpha -> {c / b:g} from below)" if b > 0 else "")),
                     note="K <= 0 again"))
    G0 = paper_eq30_tf(0.0, d)
    l0 = linf_norm(G0)
    rows.append(_row(part="eq30_literal", step="3 ||s/(s^2-0.02)||^-1 + ||0.2 alpha||",
                     model="eq. 30 plant", quantity="H-inf reading", value=0.0 + b * amax,
                     text=f"1/inf + {b * amax:g}",
                     note="the split is not a norm identity (alpha sits in the denominator)"))
    rows.append(_row(part="eq30_literal", step="3 ||s/(s^2-0.02)||^-1 + ||0.2 alpha||",
                     model="eq. 30 plant", quantity="L-inf reading", value=1.0 / l0 + b * amax,
                     text=f"1/{l0:.10g} + {b * amax:g} = 2 sqrt({c:g}) + {b * amax:g}",
                     note=f"{1.0 / l0 + b * amax:.4g}, not {c + b * amax:.4g}"))
    rows.append(_row(part="eq30_literal", step="4 K <= 0.22", model="eq. 30 plant",
                     quantity="the printed result", value=c + b * amax,
                     text=f"{c + b * amax:g} = {c:g} + {b * amax:g} = c + b max|alpha| = b + c",
                     note="follows only by reading ||s/(s^2-0.02)||^-1 as the constant 0.02; "
                          "b + c = max_alpha (c - b alpha) is the largest anti-damping of eq. 18"))
    rows.append(_row(part="eq30_literal", step="eq. 19 small gain", model="eq. 30 plant",
                     quantity="||K T||_inf <= ||K|| ||T||_inf <= 1",
                     text="small-gain theorem needs T stable; T is unstable or marginal for every alpha",
                     note="certifies nothing"))
    J = study.plant.J_rigid
    for a in (d.alpha_min, c / b if b > 0 else 0.0, d.alpha_max):
        if not d.alpha_min <= a <= d.alpha_max:
            continue
        G = control.tf([1.0], [J, b * a - c])
        h = hinf_norm(G, on_unstable="inf")
        rows.append(_row(part="eq30_literal", step="intended plant", model="rigid theta_dot/tau",
                         quantity=f"||1/(J s + b alpha - c)||_H-inf at alpha = {a:g}", value=h,
                         text=f"1/(b alpha - c) = {1 / (b * a - c) if b * a - c > 0 else math.inf:.10g}",
                         note="eq. 18 from tau to theta_dot (J = 1.1667): stable only for alpha > c/b"))
    return rows


# --------------------------------------------------------------------------- true sets
def _affine_family(study: Study, model: FlexibleLink, make: Callable[[float], Controller],
                   g0: float = 0.0, g1: float = 1.0):
    """A(alpha_lo, K), A(alpha_hi, K) affine in the gain K, checked at a third gain."""
    lo, hi = study.disturbance.alpha_min, study.disturbance.alpha_max
    c0, c1, c2 = make(g0), make(g1), make(2.5 * g1 + 0.5)
    A = {g: (closed_loop_linear(model, c, lo).A, closed_loop_linear(model, c, hi).A)
         for g, c in ((g0, c0), (g1, c1), (2.5 * g1 + 0.5, c2))}
    dlo = (A[g1][0] - A[g0][0]) / (g1 - g0)
    dhi = (A[g1][1] - A[g0][1]) / (g1 - g0)
    g2 = 2.5 * g1 + 0.5
    pred = A[g0][0] + (g2 - g0) * dlo
    scale = max(1.0, float(np.max(np.abs(pred))))
    if float(np.max(np.abs(pred - A[g2][0]))) > 1e-9 * scale:
        raise ValueError("closed loop is not affine in the gain")

    def robust(K: float) -> bool:
        return robustly_hurwitz(A[g0][0] + (K - g0) * dlo, A[g0][1] + (K - g0) * dhi, lo, hi).stable

    return robust, c0, c1


def _relation(ivs: list[Interval]) -> tuple[str, str]:
    inside = lambda x: any(x in iv for iv in ivs)  # noqa: E731
    return ("yes" if inside(0.22) else "no"), ("yes" if inside(2.0) else "no")


def true_set_rows(study: Study, models: dict[str, tuple[FlexibleLink, FlexibleLink]]) -> list[dict]:
    """True sets of robustly stabilising gains (module docstring).

    ``models``: reading -> (flexible, rigid) model of that reading's plant.
    """
    d = study.disturbance
    flex, rigid = models["paper"]
    tau_f = study.simulation.derivative_tau
    J = study.plant.J_rigid
    flex0 = replace(study.simulation, derivative_tau=0.0)
    study0 = study.replace(simulation=flex0)
    rows = []
    n = flex.n_modes
    for kind, km in _PAPER_CASES:
        label = f"paper/{kind} K*{km}"

        def make(K, _kind=kind, _km=km, _st=study):
            return make_controller(_st, "paper", _kind, K_hinf=float(K), K_multiplies=_km)

        c0, c1 = make(0.0), make(1.0)
        kp = (c0.kp, c1.kp - c0.kp)
        kd = (c0.kd, c1.kd - c0.kd)
        iv, words = rigid_pd_gain_set(J, d.b, d.c, d.alpha_min, d.alpha_max, tau_f, kp, kd)
        txt = format_set([iv])
        in22, in2 = _relation([iv])
        rows.append(_row(part="true_set", step="Routh-Hurwitz closed form", model="rigid",
                         controller=label, gain="K", quantity="K with robust stability",
                         value=iv.lo if not iv.empty else math.nan, text=txt, tolerance=0.0,
                         note=f"kp = {kp[0] + 0.0:.6g} + {kp[1] + 0.0:.6g} K, kd = {kd[0] + 0.0:.6g} + "
                              f"{kd[1] + 0.0:.6g} K; conditions: {'; '.join(words)}; "
                              f"contains 0.22: {in22}, 2: {in2}"))
        for mname, model, st in (("rigid", rigid, study), (f"flexible N={n}", flex, study),
                                 (f"flexible N={n}, ideal theta_dot (tau_f = 0)", flex, study0)):
            robust, *_ = _affine_family(
                st, model, lambda K, _kind=kind, _km=km, _st=st: make_controller(
                    _st, "paper", _kind, K_hinf=float(K), K_multiplies=_km))
            ivs, tol = gain_set(robust, K_GRID, rtol=RTOL)
            txt = format_set(ivs, grid_lo=float(K_GRID[0]), grid_hi=float(K_GRID[-1]))
            in22, in2 = _relation(ivs)
            rows.append(_row(part="true_set", step="guardian map + bisection", model=mname,
                             controller=label, gain="K", quantity="K with robust stability",
                             value=ivs[0].lo if ivs else math.nan, text=txt, tolerance=tol,
                             note=f"scanned |K| <= {K_GRID[-1]:g}; Hurwitz: Re < -1e-15 ||A||_F; "
                                  f"contains 0.22: {in22}, 2: {in2}"))
    flex, rigid = models["corrected"]
    for kind in ("hinf", "hybrid"):
        label = f"corrected/{kind} hinf_scale"
        for mname, model in (("rigid", rigid), (f"flexible N={n}", flex)):
            robust, *_ = _affine_family(
                study, model, lambda s, _kind=kind: make_controller(
                    study, "corrected", _kind, hinf_scale=float(max(s, 0.0))), 0.0, 1.0)
            ivs, tol = gain_set(robust, SCALE_GRID, rtol=RTOL)
            txt = format_set(ivs, grid_lo=0.0, grid_hi=float(SCALE_GRID[-1]))
            in1 = "yes" if any(1.0 in iv for iv in ivs) else "no"
            in9 = "yes" if any(2 / 0.22 in iv for iv in ivs) else "no"
            rows.append(_row(part="true_set", step="guardian map + bisection", model=mname,
                             controller=label, gain="hinf_scale",
                             quantity="hinf_scale with robust stability",
                             value=ivs[0].lo if ivs else math.nan, text=txt, tolerance=tol,
                             note=f"scanned [0, {SCALE_GRID[-1]:g}]; Hurwitz: Re < -1e-15 ||A||_F; "
                                  f"contains 1 (design): {in1}, "
                                  f"2/0.22 (Fig. 6c analogue): {in9}"))
    for reading in ("paper", "corrected"):
        c = make_controller(study, reading, "smc")
        flex, rigid = models[reading]
        for mname, model in (("rigid", rigid), (f"flexible N={n}", flex)):
            v = robustly_hurwitz(closed_loop_linear(model, c, d.alpha_min).A,
                                 closed_loop_linear(model, c, d.alpha_max).A, d.alpha_min, d.alpha_max)
            rows.append(_row(part="true_set", step="guardian map", model=mname,
                             controller=f"{reading}/smc", gain="-",
                             quantity="robustly stable (no gain to choose)",
                             value=v.abscissa, text="yes" if v.stable else "no",
                             note=f"kp = {c.kp:.6g}, kd = {c.kd:.6g}; {v.detail}; value = max Re "
                                  f"pole at alpha = {v.worst_alpha:g}"))
    return rows


# --------------------------------------------------------------------------- closed-loop norms
def _sup_norm(model: FlexibleLink, ctrl: Controller, grid: np.ndarray) -> tuple[float, float, str]:
    """sup over grid of ||w -> e||_H-inf (closed loop evaluated by affine interpolation)."""
    poly = lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a), float(grid[0]),
                                      float(grid[-1]), inputs="w", outputs="e", coords="none")
    sup = sup_hinf_norm(poly.ss, grid)
    worst, arg, unstable = sup.value, sup.alpha, sup.unstable
    if unstable:
        txt = f"not asymptotically stable at {len(unstable)} of {len(grid)} alphas " \
              f"(alpha in [{min(unstable):g}, {max(unstable):g}])"
    else:
        txt = f"max at alpha = {arg:g}"
    return worst, arg, txt


def closed_loop_rows(study: Study, models: dict[str, tuple[FlexibleLink, FlexibleLink]],
                     grid: np.ndarray) -> list[dict]:
    """sup_alpha ||w -> e||_H-inf for the paper's gains 0.22 and 2 (and the corrected analogue)."""
    rows = []
    n = study.discretisation.n_modes
    cases = [(f"paper/{kind} K*e", "K", K, dict(K_hinf=K)) for kind in ("hinf", "hybrid")
             for K in (0.22, 2.0)]
    cases += [(f"corrected/{kind}", "hinf_scale", s, dict(hinf_scale=s)) for kind in ("hinf", "hybrid")
              for s in (1.0, 2.0 / 0.22)]
    for label, gname, g, kw in cases:
        reading, kind = label.split()[0].split("/")
        ctrl = make_controller(study, reading, kind, **kw)
        flex, rigid = models[reading]
        for mname, model in (("rigid", rigid), (f"flexible N={n}", flex)):
            h, _, txt = _sup_norm(model, ctrl, grid)
            rows.append(_row(part="closed_loop_hinf", step=f"{gname} = {g:.6g}", model=mname,
                             controller=label, gain=gname,
                             quantity=f"sup_alpha ||w -> e||_H-inf over {len(grid)} alphas",
                             value=h, text=txt, tolerance=NORM_RTOL,
                             note="verify.certify.norms.hinf_norm (slycot), inf if not asymptotically stable"))
    return rows


def gain_bound_table(study: Study, *, grid: np.ndarray | None = None) -> pd.DataFrame:
    """The whole ``gain_bound.csv`` (module docstring)."""
    models = {}
    for reading in ("paper", "corrected"):
        plant = reading_plant(study, reading)
        models[reading] = (build_model(plant, study.disturbance, study.discretisation),
                           build_model(plant, study.disturbance, replace(study.discretisation, n_modes=0)))
    if grid is None:
        s = study.sweep
        grid = np.linspace(s.alpha_min, s.alpha_max, s.n_alpha) if s.n_alpha > 1 else np.array(
            [s.alpha_min])
    rows = eq30_rows(study) + true_set_rows(study, models) + closed_loop_rows(study, models, grid)
    return pd.DataFrame(rows, columns=COLUMNS)
