"""Design by optimisation: the hybrid (and the pure sliding mode) tuned for the paper's noise.

What is optimised
-----------------
The corrected hybrid (equivalent-control sliding mode + synthesised H-infinity
lag, fuzzy estimator and normalised weights) behind a rate observer
(:mod:`design.observer`), with five design variables (:data:`VARIABLES`; bounds and start in ``[design]``):

* ``lam`` -- the sliding slope lambda of S = e_dot + lambda e [1/s];
* ``k_ratio`` -- the switching gain k of k sat(S/phi) over the paper's eq. 17 minimum
  sup|d - d_hat| (>= 1 keeps eq. 17) [-];
* ``gain`` -- the linear gain k/phi of the switching term [N m s/rad] (phi = k / gain is
  the boundary layer);
* ``observer_bandwidth`` -- omega_o of the rate observer [rad/s];
* ``hinf_scale`` -- factor on the synthesised H-infinity branch's output [-].

The pure sliding mode gets the same budget: the same observer, the same
objective and constraints, and its own ``lam``, ``k_ratio``, ``gain``,
``observer_bandwidth`` (it has no H-infinity branch).

The model the optimiser sees
----------------------------
The linearised closed loop (:func:`design.controllers.closed_loop_linear`) on the
kept-mode model of the link with the damping assumption, at ``design.n_alpha``
values of alpha over the interval, under each noise reading:

* measurement noise on theta (input ``n``) or a hub-torque noise (input ``w``):
  Simulink's band-limited white noise of power P held over Ts, modelled by the
  first-order shaping filter ``1 / (1 + (Ts/2) s)`` driven by white noise of intensity
  P (:func:`noise_shaping`): it has the held noise's variance P/Ts and its spectral
  density P at omega = 0 exactly; above 2/Ts it keeps more power than the held noise's
  P sinc^2(omega Ts/2), and below it less. The stationary covariance is a Lyapunov
  equation; against the exact sampled-data covariance of the held noise, the variance of
  e it gives is 0.91--0.99 of the truth on the start and optimised designs (within 15 %,
  tested in ``tests/unit/test_tune.py``): slightly optimistic;
* the sine reference: the disturbance the fuzzy estimator leaves,
  ``d(cos t; alpha) - d_hat(cos t)``, as a periodic hub torque through the closed
  loop's frequency response (harmonics 0..8 of 1 rad/s);
* the square pulse: two unit steps per period (their error energy from the
  observability Gramian, the step being a shift of every angle-like state) and the
  constant ``d(0; alpha) - d_hat(0)`` it holds against.

Objective: the mean over alpha and noise readings of ``weight_sine * MSE_sine +
weight_square * MSE_square`` [rad^2], each MSE including the noise variance of e.
Constraints (``[design]`` of the config), at every alpha of the constraint grid:
every closed-loop pole has Re <= -``decay_margin``; under each noise reading the rms
noise torque is at most ``torque_rms_max`` and the rms hub rate at most
``rate_rms_max``; along the unit step the peak torque and hub rate stay within
``torque_peak_max`` and ``rate_peak_max``; the closed loop from the hub disturbance to
the hub rate keeps the QSR index ``qsr_rho_min`` (the frequency-domain form of the
truncation-robust QSR certificate at ``certificates.qsr_nu``). The switching term
k sat(S/phi) enters through its random-input describing function
(:func:`equivalent_gain`) at the rms sliding variable the noise causes: the gain the
loop sees is a variable of its own, tied by an equality constraint to the
describing-function gain it produces (a fixed point) -- with the nominal gain k/phi
instead, the optimiser drives k/phi to its bound and designs a relay it cannot see.
The hybrid counts twice, at theta_dot = 0 and as its own sliding-mode branch.
Solved by casadi/IPOPT (:func:`solve_nlp`: limited-memory
Hessian, derivatives by casadi's finite differences through a ``casadi.Callback``:
the model is numerical linear algebra, not a symbolic expression), from several
starts. The result is then re-checked by simulation with fresh noise seeds (the
design stage), and certified in the certificates stage like any other design.

Why this and not a simulator-in-the-loop NLP or an LMI synthesis: the linear model
is deterministic and smooth in the design variables, so finite-difference gradients
mean something (one evaluation: ~0.2 s here, 5 frequency sweeps and 6 Lyapunov solves,
twice for the hybrid), whereas a simulated objective carries the Monte-Carlo error of
its seeds, which a finite-difference step of size h amplifies by 1/h; the simulator
re-checks the optimum instead. The LMI route (mixed H2/H-infinity synthesis) designs a
different, full-order controller rather than the paper's hybrid.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import scipy.linalg

from design import interrupts
from design.controllers import closed_loop_linear, make_controller
from design.observer import ObservedController, ObserverParams, observe
from design.params import DesignParams, Study
from design.plant import FlexibleLink, build_model
from design.readings import READINGS, reading_plant

__all__ = ["VARIABLES", "TunedDesign", "build_tuned", "linear_cost", "optimise", "noise_shaping",
           "disturbance_residual", "DesignError", "solve_nlp", "NLPSolution"]

#: Design variables per controller kind.
VARIABLES = {"hybrid": ("lam", "k_ratio", "gain", "observer_bandwidth", "hinf_scale"),
             "smc": ("lam", "k_ratio", "gain", "observer_bandwidth")}


#: Constraint violation accepted at a solution (IPOPT's own constr_viol_tol is 1e-4; relative
#: units: the torque, rate and peak constraints are scaled by their bounds, the fixed point is
#: a log ratio).
FEAS_TOL = 1e-4
#: The constraints of the design NLP, in the order of its constraint vector (the config keys).
CONSTRAINTS = ("design.decay_margin", "design.torque_rms_max", "describing-function fixed point",
               "design.torque_peak_max", "design.rate_peak_max", "design.rate_rms_max",
               "design.qsr_rho_min")
#: Phase 1 (feasibility restoration) starts from up to this many points of the Sobol sample,
#: with this multiple of design.max_iter iterations.
PHASE1_STARTS, PHASE1_ITER_FACTOR = 6, 3
#: A constraint within this fraction of its bound counts as active (the NLP aims 1 % inside).
ACTIVE_TOL = 0.02
#: IPOPT statuses whose point is accepted when it meets every constraint.
ACCEPTED_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")


class DesignError(RuntimeError):
    """The design problem could not be solved (infeasible, solver failure); names what failed."""


@dataclass(frozen=True)
class TunedDesign:
    """An optimised design and how it was found.

    Attributes
    ----------
    kind : str
        ``"hybrid"`` or ``"smc"``.
    values : dict
        Design variable -> value.
    objective : float
        The linear-model objective at the optimum [rad^2].
    status : str
        IPOPT's return status.
    iterations : int
    active : tuple of str
        Constraints and bounds active at the optimum (within 1e-6 relative).
    metrics : dict
        Per-alpha and per-reading numbers of the linear model at the optimum.
    seconds : float
        Wall time of the optimisation.
    """

    kind: str
    values: dict
    objective: float
    status: str
    iterations: int
    active: tuple[str, ...]
    metrics: dict
    seconds: float


def _tuned_reading(kind: str, hinf_scale: float):
    base = READINGS["corrected"]
    return base.with_(name="optimised", switching_gain="config", boundary_layer="config",
                      hinf_scale=float(hinf_scale))


def build_tuned(study: Study, kind: str, values: dict, *, label: str = "") -> ObservedController:
    """The tuned controller of ``kind`` with design variable ``values``.

    Raises
    ------
    ValueError
        For an unknown kind or a value outside what the controller accepts.
    """
    if kind not in VARIABLES:
        raise ValueError(f"unknown design kind {kind!r}; known: {', '.join(VARIABLES)}")
    missing = set(VARIABLES[kind]) - set(values)
    if missing:
        raise ValueError(f"design values miss {sorted(missing)} for kind {kind!r}")
    rd = _tuned_reading(kind, values.get("hinf_scale", 1.0))
    # k = eq. 17 (the paper's rule) is fixed by the estimator; phi = k / gain. The values
    # go in through the study's controller section (the reading and the section both have
    # a field called boundary_layer: the rule and the width).
    lam = float(values["lam"])
    k = _switching_gain(study, kind) * float(values["k_ratio"])
    phi = k / float(values["gain"])
    st = study.replace(controller=replace(study.controller, lam=lam, k=k, boundary_layer=phi))
    inner = make_controller(st, rd, kind)
    return observe(inner, ObserverParams(float(values["observer_bandwidth"])),
                   label=label or f"optimised/{kind}")


def paper_structure_constants(study: Study, kind: str) -> tuple[tuple, object]:
    """The fixed parts of the observed sliding-mode / hybrid controller's linearisation (what
    :func:`design.families` needs besides the design variables) and its fuzzy estimator.

    Returns
    -------
    (constants, estimator)
        ``constants``: sorted (name, value) pairs: J, d0 = d_hat(0), d1 = d_hat'(0), k17 (eq. 17's
        switching gain with its margin), observer_damping, and for the hybrid the weights' values
        and slopes at 0 (k_s0, k_i0, dk_s0, dk_i0) and the H-infinity branch (k_e, k_ed, k_v).
    """
    from design.controllers import _slope

    start = study.design.start_map
    ctrl = build_tuned(study, kind, {k: start[k] for k in VARIABLES[kind]})
    est = ctrl.estimator
    g = dict(ctrl.inner.gains)
    c = {"J": float(g["J_hat"]), "d0": float(est(np.array([0.0]))[0]), "d1": float(_slope(est)),
         "k17": float(_switching_gain(study, kind)), "observer_damping": float(ctrl.observer.damping)}
    if kind == "hybrid":
        c.update({k: float(g[k]) for k in ("k_s0", "k_i0", "dk_s0", "dk_i0", "k_e", "k_ed", "k_v")})
    return tuple(sorted(c.items())), est


@functools.lru_cache(maxsize=8)
def _switching_gain(study: Study, kind: str) -> float:
    """k of eq. 17 for the corrected reading (with its margin; independent of lambda and phi)."""
    probe = make_controller(study, READINGS["corrected"], kind)
    return float(probe.gains["k"])


# --------------------------------------------------------------------------- the linear model
def noise_shaping(sample_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of 1 / (1 + (Ts/2) s): the held noise's variance, its PSD at omega = 0, and
    twice its average PSD at high frequency (conservative where rate estimates amplify)."""
    Ts = float(sample_time)
    tau = Ts / 2.0
    return np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), np.array([[1.0]])


def disturbance_residual(study: Study, ctrl: ObservedController, alpha: float, theta_dot: np.ndarray
                         ) -> np.ndarray:
    """d(theta_dot; alpha) - d_hat(theta_dot) [N m], what the estimator leaves of eq. 4."""
    d = study.disturbance.torque(theta_dot, alpha)
    est = ctrl.estimator
    return d - (est(theta_dot) if est is not None else 0.0)


def _stationary(A: np.ndarray, Bw: np.ndarray, intensity: float) -> np.ndarray:
    return scipy.linalg.solve_continuous_lyapunov(A, -intensity * (Bw @ Bw.T))


def linear_cost(study: Study, ctrl: ObservedController, model: FlexibleLink, spec: DesignParams,
                alphas: np.ndarray | None = None) -> dict:
    """Objective, constraints and per-alpha metrics of the linear model (module docstring).

    Returns
    -------
    dict
        ``objective`` [rad^2]; ``abscissa`` (max Re of the closed-loop poles over the
        constraint grid) [1/s]; ``torque_rms`` (worst over alpha and readings) [N m];
        ``zone``: worst 3 sigma_S / phi (the sliding variable's noise against the boundary
        layer; <= 1 keeps the switching term in its linear zone, where this model holds);
        ``rows``: one dict per (alpha, reading) with ``var_e``, ``rms_tau``, ``mse_sine``,
        ``mse_square``; ``stable``: all grids stable.
    """
    d = study.disturbance
    sim = study.simulation
    grid = np.linspace(d.alpha_min, d.alpha_max, spec.n_alpha) if alphas is None else alphas
    As, Bs, Cs = noise_shaping(sim.noise_sample_time)
    t = np.linspace(0.0, 2 * np.pi, 256, endpoint=False)
    harmonics = np.arange(0, 9)
    rows, total = [], 0.0
    worst_tau = 0.0
    zone = 0.0
    peak_tau = peak_rate = 0.0
    worst_rate = 0.0
    # the constraint grid: the objective's alphas and the interval ends, finer
    cgrid = np.linspace(d.alpha_min, d.alpha_max, spec.n_alpha_constraint)
    abscissa = -math.inf
    qsr = -math.inf
    nu = study.certificates.qsr_nu
    wgrid = np.logspace(-2, 3, 80)
    for a in cgrid:
        cl0 = closed_loop_linear(model, ctrl, float(a))
        A = cl0.A
        abscissa = max(abscissa, float(np.max(np.linalg.eigvals(A).real)))
        # the QSR certificate's frequency-domain condition, w -> theta_dot:
        # Re T - rho |T|^2 + nu >= 0 at every frequency, with rho >= qsr_rho_min
        iw_, io_ = cl0.input_labels.index("w"), cl0.output_labels.index("theta_dot")
        # lightly damped resonances are narrow (width ~ 2 zeta omega): add each closed-loop
        # pole's frequency and its half-power points to the log grid
        lam = np.linalg.eigvals(A)
        lam = lam[lam.imag > 0]
        wres = np.concatenate([lam.imag, lam.imag + lam.real, lam.imag - lam.real])
        wall = np.concatenate([wgrid, wres[wres > 0]])
        T = np.array([cl0.C[io_] @ np.linalg.solve(1j * w_ * np.eye(A.shape[0]) - A, cl0.B[:, iw_])
                      for w_ in wall])
        qsr = max(qsr, float(np.max(spec.qsr_rho_min * np.abs(T) ** 2 - nu - T.real)) / nu)
    if not abscissa < 0:
        return {"objective": math.inf, "abscissa": abscissa, "torque_rms": math.inf, "zone": math.inf,
                "step_peak_torque": math.inf, "step_peak_rate": math.inf, "rate_rms": math.inf,
                "qsr_excess": math.inf, "rows": [], "stable": False}
    for a in grid:
        cl = closed_loop_linear(model, ctrl, float(a), noise_input=True)
        A, B, C, D = cl.A, cl.B, cl.C, cl.D
        ie, it = cl.output_labels.index("e"), cl.output_labels.index("tau")
        itd = cl.output_labels.index("theta_dot")
        iw, i_n = cl.input_labels.index("w"), cl.input_labels.index("n")
        n = A.shape[0]
        # deterministic parts (noise-free): sine harmonics and square steps
        dd = disturbance_residual(study, ctrl, float(a), np.cos(t))
        ck = np.fft.rfft(dd)[: harmonics.size] / t.size
        resp = []
        for k, c in zip(harmonics, ck, strict=True):
            Gk = (C[ie] @ np.linalg.solve(1j * k * np.eye(n) - A, B[:, iw]) + D[ie, iw])
            resp.append(Gk * c)
        resp = np.array(resp)
        mse_sine = float(abs(resp[0]) ** 2 + 2.0 * np.sum(np.abs(resp[1:]) ** 2))
        # the square: two unit steps per period of 20 s
        x0 = np.zeros(n)
        x0[0] = -1.0
        for j in getattr(ctrl, "position_states", (0,)):
            x0[model.n_states + (1 if ctrl.derivative_tau > 0 else 0) + j] = -1.0
        Wo = scipy.linalg.solve_continuous_lyapunov(A.T, -np.outer(C[ie], C[ie]))
        step_energy = float(x0 @ Wo @ x0)
        # peaks of the torque and the hub rate along the step's transient (10 s, 20 ms grid)
        E = scipy.linalg.expm(A * 0.02)
        x = x0.copy()
        pk_tau, pk_rate = abs(float(C[it] @ x)), abs(float(C[itd] @ x))
        for _ in range(500):
            x = E @ x
            pk_tau = max(pk_tau, abs(float(C[it] @ x)))
            pk_rate = max(pk_rate, abs(float(C[itd] @ x)))
        peak_tau = max(peak_tau, pk_tau)
        peak_rate = max(peak_rate, pk_rate)
        offset = disturbance_residual(study, ctrl, float(a), np.array([0.0]))[0]
        G0 = C[ie] @ np.linalg.solve(-A, B[:, iw]) + D[ie, iw]
        period = 1.0 / 0.05
        mse_square = 2.0 * step_energy / period + float(G0 * offset) ** 2
        for reading in spec.noise_readings:
            j_in = i_n if reading == "theta" else iw
            # series: shaping filter -> channel j_in
            ns = As.shape[0]
            Aa = np.block([[A, np.outer(B[:, j_in], Cs[0])], [np.zeros((ns, n)), As]])
            Ba = np.vstack([np.zeros((n, 1)), Bs])
            X = _stationary(Aa, Ba, sim.power_of(reading))
            Ce = np.concatenate([C[ie], D[ie, j_in] * Cs[0]])
            Ct = np.concatenate([C[it], D[it, j_in] * Cs[0]])
            var_e = float(Ce @ X @ Ce)
            rms_tau = math.sqrt(max(float(Ct @ X @ Ct), 0.0))
            worst_tau = max(worst_tau, rms_tau)
            Cr = np.concatenate([C[itd], D[itd, j_in] * Cs[0]])
            rms_rate = math.sqrt(max(float(Cr @ X @ Cr), 0.0))
            worst_rate = max(worst_rate, rms_rate)
            # the sliding variable S = e_dot + lam e from the observer's estimates
            c0 = model.n_states + (1 if ctrl.derivative_tau > 0 else 0)
            cS = np.zeros(Aa.shape[0])
            cS[c0] = -ctrl.gains["lam"]
            cS[c0 + 1] = -1.0
            sigma_S = math.sqrt(max(float(cS @ X @ cS), 0.0))
            zone = max(zone, 3.0 * sigma_S / ctrl.gains["phi"])
            cost = spec.weight_sine * (mse_sine + var_e) + spec.weight_square * (mse_square + var_e)
            total += cost
            rows.append({"alpha": float(a), "noise_on": reading, "var_e": var_e, "rms_tau": rms_tau,
                         "rms_rate": rms_rate, "sigma_S": sigma_S, "mse_sine": mse_sine, "mse_square": mse_square,
                         "cost": cost})
    return {"objective": total / max(len(rows), 1), "abscissa": abscissa, "torque_rms": worst_tau,
            "zone": zone, "step_peak_torque": peak_tau, "step_peak_rate": peak_rate,
            "rate_rms": worst_rate, "qsr_excess": qsr, "rows": rows, "stable": True}


def equivalent_gain(values: dict, sigma_S: float, phi: float) -> float:
    """Random-input describing-function gain of k sat(S/phi) for Gaussian S [N m s/rad].

    ``(k/phi) erf(phi / (sqrt(2) sigma_S))`` (Gelb & Vander Velde, *Multiple-Input
    Describing Functions and Nonlinear System Design*, McGraw-Hill 1968): k/phi inside
    the boundary layer, ``k sqrt(2/pi) / sigma_S`` for a relay (phi -> 0).
    """
    g = float(values["gain"])
    return g * math.erf(phi / (math.sqrt(2.0) * sigma_S)) if sigma_S > 0 else g


def quasi_linear_cost(study: Study, kind: str, values: dict, gain_equivalent: float,
                      model: FlexibleLink, spec: DesignParams) -> dict:
    """:func:`linear_cost` with the switching term at the gain ``gain_equivalent``.

    The loop is evaluated with k/phi replaced by ``gain_equivalent``; the returned dict adds
    ``sigma_S`` (rms of the sliding variable over the grid and readings) and ``gain_fixed_point``:
    the describing-function gain of the *real* boundary layer at that sigma_S
    (:func:`equivalent_gain`). The design is self-consistent where the two agree; the NLP
    of :func:`optimise` makes that an equality constraint.
    """
    ctrl = build_tuned(study, kind, {**values, "gain": gain_equivalent})
    out = linear_cost(study, ctrl, model, spec)
    if kind == "hybrid" and out["stable"]:
        # the weights of eq. 20-22 are linearised at theta_dot = 0, where the H-infinity branch
        # weighs most; along the references |theta_dot| reaches 1 rad/s and k_s -> 1 (Table 3):
        # the hybrid must also work as its own sliding-mode branch, so both count
        branch = linear_cost(study, build_tuned(study, "smc", {**values, "gain": gain_equivalent}),
                             model, spec)
        out = _combine(out, branch)
    if out["stable"] and out["rows"]:
        sig = math.sqrt(float(np.mean([r["sigma_S"] ** 2 for r in out["rows"]])))
        phi = _switching_gain(study, kind) * float(values["k_ratio"]) / float(values["gain"])
        out["sigma_S"] = sig
        out["gain_fixed_point"] = equivalent_gain(values, sig, phi)
    else:
        out["sigma_S"] = math.inf
        out["gain_fixed_point"] = math.nan
    out["gain_equivalent"] = gain_equivalent
    return out


def _combine(a: dict, b: dict) -> dict:
    """The hybrid at theta_dot = 0 and as its sliding-mode branch: mean cost, worst constraints."""
    if not b["stable"]:
        return {**b, "rows": a["rows"] + b["rows"]}
    out = dict(a)
    out["objective"] = 0.5 * (a["objective"] + b["objective"])
    for k in ("abscissa", "torque_rms", "step_peak_torque", "step_peak_rate", "rate_rms", "zone",
              "qsr_excess"):
        out[k] = max(a[k], b[k])
    out["rows"] = a["rows"] + [{**r, "branch": "smc"} for r in b["rows"]]
    return out


# --------------------------------------------------------------------------- the NLP
class _Model(ca.Callback):
    """casadi Callback around a numerical function z -> [f, g_1, ..., g_m] (finite differences)."""

    def __init__(self, evaluate, n: int, m: int):
        ca.Callback.__init__(self)
        self._evaluate = evaluate
        self._n, self._m = n, m
        self.construct("design_model", {"enable_fd": True, "fd_method": "forward"})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self._m + 1, 1)

    def eval(self, arg):
        if interrupts.cancelled():  # abandoned: answer at once; the iteration callback stops IPOPT
            return [ca.DM.zeros(self._m + 1)]
        x = np.asarray(arg[0]).ravel()
        return [ca.DM(self._evaluate(x))]


@dataclass(frozen=True)
class NLPSolution:
    """What :func:`solve_nlp` found.

    Attributes
    ----------
    z : ndarray or None
        The best accepted point (None: none found).
    values : ndarray
        ``evaluate(z)``: the objective, then the constraints.
    status : str
        IPOPT's return status of the run that found ``z`` (with "; best feasible point
        visited" when it came from the fallback).
    iterations : int
        IPOPT iterations of that run (-1 for the fallback).
    tried : list of tuple
        (status, objective, worst constraint violation) per start.
    """

    z: np.ndarray
    values: np.ndarray
    status: str
    iterations: int
    tried: list


def _violations(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> np.ndarray:
    """Violation of each constraint of lbg <= g <= ubg (0 where met, inf where g is not finite)."""
    g = np.asarray(g, float)
    up = np.where(np.isfinite(ubg), g - ubg, -math.inf)
    down = np.where(np.isfinite(lbg), lbg - g, -math.inf)
    v = np.maximum(np.maximum(up, down), 0.0)
    return np.where(np.isfinite(g), v, math.inf)


def _violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    """Worst violation of lbg <= g <= ubg (inf for a non-finite g)."""
    return float(np.max(_violations(g, lbg, ubg), initial=0.0))


def solve_nlp(evaluate, lo: np.ndarray, hi: np.ndarray, starts: list[np.ndarray], *,
              lbg: np.ndarray, ubg: np.ndarray, aim_lbg: np.ndarray | None = None,
              aim_ubg: np.ndarray | None = None, max_iter: int = 40, tol: float = 1e-6,
              feas_tol: float = FEAS_TOL) -> NLPSolution:
    """Minimise ``evaluate(z)[0]`` over ``lo <= z <= hi`` subject to ``lbg <= evaluate(z)[1:] <= ubg``.

    IPOPT (limited-memory Hessian, forward finite differences through a casadi Callback)
    runs from every point of ``starts``, aiming at ``aim_lbg <= g <= aim_ubg`` (tighter
    bounds: a finite-difference IPOPT ends within its own tolerance of a boundary, possibly
    on the wrong side). A run's point is accepted if its status is in
    :data:`ACCEPTED_STATUS` and it meets ``lbg - feas_tol <= g <= ubg + feas_tol``; the best
    accepted point wins. If no run ends accepted, the best feasible point any run
    *evaluated* is returned (``evaluate`` is called through a cache that keeps them all).

    Parameters
    ----------
    evaluate : callable
        ``z -> [f, g_1, ..., g_m]`` (finite floats; return a large number for a failed
        evaluation rather than inf or nan, which IPOPT cannot step from).
    lo, hi : ndarray
        Bounds on z.
    starts : list of ndarray
        Start points (clipped to the bounds).
    lbg, ubg : ndarray
        Bounds on the constraints for acceptance (``-inf`` / ``inf`` for one-sided ones).
    aim_lbg, aim_ubg : ndarray, optional
        The bounds IPOPT is given (default: ``lbg`` and ``ubg``).
    max_iter, tol : int, float
        IPOPT's ``max_iter`` and ``tol``.
    feas_tol : float
        Constraint violation accepted at a solution.

    Returns
    -------
    NLPSolution
        With ``z = None`` when no feasible point was found (``tried`` says what each run
        ended with; the caller names what failed).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    lbg, ubg = np.asarray(lbg, float), np.asarray(ubg, float)
    aim_lbg = lbg if aim_lbg is None else np.asarray(aim_lbg, float)
    aim_ubg = ubg if aim_ubg is None else np.asarray(aim_ubg, float)
    cache: dict[tuple, np.ndarray] = {}

    def cached(z: np.ndarray) -> np.ndarray:
        key = tuple(np.round(np.asarray(z, float).ravel(), 14))
        if key not in cache:
            cache[key] = np.asarray(evaluate(np.array(key)), float)
        return cache[key]

    n, m = lo.size, lbg.size
    fn = _Model(cached, n, m)
    z = ca.MX.sym("z", n)
    out = fn(z)
    nlp = {"x": z, "f": out[0], "g": out[1:]}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": int(max_iter),
            "ipopt.tol": float(tol), "ipopt.acceptable_tol": 1e-4}
    solver = interrupts.IpoptSolver("design", nlp, opts)
    best: NLPSolution | None = None
    tried = []
    for xs in starts:
        xs = np.clip(np.asarray(xs, float), lo, hi)
        sol = solver(x0=xs, lbx=lo, ubx=hi, lbg=aim_lbg, ubg=aim_ubg)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        zs = np.asarray(sol["x"]).ravel()
        v = cached(zs)
        viol = _violation(v[1:], lbg, ubg)
        tried.append((status, float(v[0]), viol))
        if status in ACCEPTED_STATUS and viol <= feas_tol and (best is None or v[0] < best.values[0]):
            best = NLPSolution(zs, v, status, int(stats.get("iter_count", -1)), tried)
    if best is None:
        feas = sorted(((v[0], k) for k, v in cache.items() if _violation(v[1:], lbg, ubg) <= feas_tol),
                      key=lambda t: t[0])
        if feas:
            zs = np.array(feas[0][1])
            last = tried[-1][0] if tried else "no start"
            best = NLPSolution(zs, cache[feas[0][1]], f"{last}; best feasible point visited", -1, tried)
    if best is None:
        return NLPSolution(None, None, "no feasible point", -1, tried)
    return replace(best, tried=tried)


def optimise(study: Study, kind: str, *, spec: DesignParams | None = None,
             also_from: dict | None = None, progress: bool = False) -> TunedDesign:
    """Optimise the design variables of ``kind`` (module docstring).

    Variables are scaled to log space (every one is positive) so that IPOPT sees
    O(1) steps; bounds from ``spec``. IPOPT runs (:func:`solve_nlp`) from ``spec.start``,
    from the best points of a Sobol sample (:func:`_sobol_starts`) and from ``also_from``
    (design values; missing variables take ``spec.start``'s) if given -- the design stage
    starts the hybrid also from the optimised sliding mode, its own branch.

    Raises
    ------
    DesignError
        If IPOPT does not converge to an acceptable point, or the optimum violates
        a constraint (the message names it). A failed run never overwrites a result:
        the caller writes nothing.
    """
    spec = spec or study.design
    names = VARIABLES[kind]
    bmap, smap = spec.bounds_map, spec.start_map
    lo = np.log([bmap[n][0] for n in names])
    hi = np.log([bmap[n][1] for n in names])
    x0 = np.log([smap[n] for n in names])
    model = build_model(reading_plant(study, "corrected"), study.disturbance, study.discretisation)
    cache: dict[tuple, dict] = {}
    big = 1e3

    def result(z: np.ndarray) -> dict:
        key = tuple(np.round(z, 14))
        if key not in cache:
            vals = dict(zip(names, np.exp(z[:-1]), strict=True))
            try:
                cache[key] = quasi_linear_cost(study, kind, vals, float(np.exp(z[-1])), model, spec)
            except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                cache[key] = {"objective": math.inf, "abscissa": math.inf, "torque_rms": math.inf,
                              "gain_fixed_point": math.nan, "error": str(exc)}
        return cache[key]

    def finite(x: float, f) -> float:
        return f(x) if math.isfinite(x) else big

    def evaluate(z: np.ndarray) -> np.ndarray:
        r = result(z)
        gfp = r["gain_fixed_point"]
        fix = (z[-1] - math.log(gfp)) if (math.isfinite(gfp) and gfp > 0) else big
        # objective in log scale: it spans decades over the box
        return np.array([
            finite(r["objective"], math.log),
            finite(r["abscissa"], lambda v: v + spec.decay_margin),
            finite(r["torque_rms"], lambda v: v / spec.torque_rms_max - 1.0),
            fix,
            finite(r.get("step_peak_torque", math.inf), lambda v: v / spec.torque_peak_max - 1.0),
            finite(r.get("step_peak_rate", math.inf), lambda v: v / spec.rate_peak_max - 1.0),
            finite(r.get("rate_rms", math.inf), lambda v: v / spec.rate_rms_max - 1.0),
            finite(r.get("qsr_excess", math.inf), lambda v: v),
        ])

    # constraint order of evaluate(): decay, rms torque, fixed point (equality), peak torque,
    # peak rate, rms rate, QSR; the inequalities aim 1 % inside their bounds
    inf = np.inf
    lbg = np.array([-inf, -inf, 0.0, -inf, -inf, -inf, -inf])
    ubg = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    aim_ubg = np.array([-0.01 * spec.decay_margin, -0.01, 0.0, -0.01, -0.01, -0.01, -0.01])
    # the equivalent gain is a variable of its own, tied to the others by the fixed point
    glo, ghi = math.log(1e-6 * bmap["gain"][0]), math.log(bmap["gain"][1])
    lo, hi = np.append(lo, glo), np.append(hi, ghi)
    x0 = np.append(x0, x0[names.index("gain")])
    t0 = time.perf_counter()
    g_start = evaluate(x0)
    if not result(x0)["abscissa"] < -spec.decay_margin:
        start = {n: float(f"{v:.6g}") for n, v in zip(names, np.exp(x0[:-1]), strict=True)}
        raise DesignError(f"the start point {start} of the "
                          f"{kind} design is not stable with margin {spec.decay_margin:g} 1/s "
                          f"(max Re = {g_start[1] - spec.decay_margin:.4g} 1/s; design.start): "
                          "choose a stabilising start")
    starts = [x0] + _sobol_starts(evaluate, lo, hi, spec, names)
    if also_from is not None:
        v = {**smap, **{k: also_from[k] for k in names if k in also_from}}
        z1 = np.log([min(max(v[n], bmap[n][0]), bmap[n][1]) for n in names])
        starts.append(np.append(z1, z1[names.index("gain")]))
    sol = solve_nlp(evaluate, lo, hi, starts, lbg=lbg, ubg=ubg, aim_ubg=aim_ubg,
                    max_iter=spec.max_iter, tol=spec.tol)
    if sol.z is None:
        # phase 1 (as in any SQP/interior-point code's restoration): find a feasible point
        # by minimising the squared violations of the inequality limits, keeping the decay
        # margin and the fixed point as constraints; then optimise from where it ends
        ineq = [1, 3, 4, 5, 6]  # of the constraint vector: torque, peaks, rms rate, QSR

        def violation(z: np.ndarray) -> np.ndarray:
            v = evaluate(z)
            g = v[1:]
            excess = np.maximum(g[ineq] - aim_ubg[ineq], 0.0)
            return np.array([float(np.sum(excess**2)), g[0], g[2]])

        # from more of the Sobol sample than phase 2 uses (cheap: no objective to trade off),
        # each with a longer iteration budget
        seen = {tuple(z) for z in starts}
        p1_starts = starts + [z for z in _sobol_starts(evaluate, lo, hi, spec, names,
                                                        count=min(PHASE1_STARTS, spec.sobol_points))
                              if tuple(z) not in seen]
        feas = solve_nlp(violation, lo, hi, p1_starts, lbg=np.array([-inf, 0.0]),
                         ubg=np.array([0.0, 0.0]), aim_ubg=np.array([aim_ubg[0], 0.0]),
                         max_iter=PHASE1_ITER_FACTOR * spec.max_iter, tol=spec.tol)
        # feasible for the design problem itself (the phase-1 objective aims 1 % inside)
        p1_viol = (_violation(evaluate(feas.z)[1:], lbg, ubg) if feas.z is not None else math.inf)
        p1 = (f"phase 1 from {len(p1_starts)} start(s): {feas.status}", big, p1_viol)
        if p1_viol <= FEAS_TOL:
            sol2 = solve_nlp(evaluate, lo, hi, [feas.z], lbg=lbg, ubg=ubg, aim_ubg=aim_ubg,
                             max_iter=spec.max_iter, tol=spec.tol)
            sol = replace(sol2, tried=sol.tried + [p1] + sol2.tried) \
                if sol2.z is not None else replace(sol, tried=sol.tried + [p1] + sol2.tried)
        else:
            sol = replace(sol, tried=sol.tried + [p1])
    # the objective is optimised in log scale; report it in rad^2
    tried = [(s, math.exp(f) if f < big else math.inf, v) for s, f, v in sol.tried]
    if sol.z is None:
        # name what failed: the constraints each start ended violating
        ends = []
        for s_, f_, v_ in tried:
            ends.append(f"{s_} (objective {f_:.4g} rad^2, worst violation {v_:.3g})")
        worst = {}
        for z_ in starts:
            viol = _violations(evaluate(z_)[1:], lbg, ubg)
            for i in np.flatnonzero(viol > FEAS_TOL):
                worst[CONSTRAINTS[i]] = max(worst.get(CONSTRAINTS[i], 0.0), float(viol[i]))
        raise DesignError(
            f"IPOPT found no feasible point of the {kind} design problem from {len(starts)} start(s): "
            + "; ".join(ends)
            + (". Violated at the start(s) (relative): "
               + ", ".join(f"{k} by {v:.3g}" for k, v in sorted(worst.items())) if worst else "")
            + ". Widen design.bounds or relax the [design] limits")
    zs, g = sol.z, sol.values[1:]
    vals = dict(zip(names, (float(v) for v in np.exp(zs[:-1])), strict=True))
    active = []
    for i, n in enumerate(names):
        if abs(zs[i] - lo[i]) < 1e-6 * max(1.0, abs(lo[i])):
            active.append(f"{n} >= {bmap[n][0]:g}")
        if abs(zs[i] - hi[i]) < 1e-6 * max(1.0, abs(hi[i])):
            active.append(f"{n} <= {bmap[n][1]:g}")
    labels = (f"decay margin {spec.decay_margin:g} 1/s", f"rms noise torque <= {spec.torque_rms_max:g} N m",
              None, f"peak step torque <= {spec.torque_peak_max:g} N m",
              f"peak step rate <= {spec.rate_peak_max:g} rad/s", f"rms noise rate <= {spec.rate_rms_max:g} rad/s",
              f"QSR passivity index >= {spec.qsr_rho_min:g}")
    # IPOPT aims 1 % inside each bound (aim_ubg): a constraint within 2 % of its bound is active
    for gi, label in zip(g, labels, strict=True):
        if label is not None and gi > -ACTIVE_TOL * (spec.decay_margin if label.startswith("decay") else 1.0):
            active.append(label)
    metrics = {**result(zs), "starts": tried}
    return TunedDesign(kind, vals, float(metrics["objective"]), sol.status, sol.iterations,
                       tuple(active), metrics, time.perf_counter() - t0)


def _sobol_starts(evaluate, lo: np.ndarray, hi: np.ndarray, spec: DesignParams,
                  names: tuple[str, ...], count: int | None = None) -> list[np.ndarray]:
    """The best ``count`` (default ``spec.extra_starts``) stable points of a scrambled Sobol
    sample of the log box.

    Best: feasible points by objective first, then the others by their worst constraint
    violation (IPOPT can start outside the feasible set; it cannot start from an unstable
    loop, where the model is undefined). The fixed point is left out of the ranking: each
    point's equivalent gain starts at its nominal gain. Deterministic (fixed seed).
    """
    from scipy.stats import qmc

    count = spec.extra_starts if count is None else count
    if count == 0:
        return []
    n = len(names)
    pts = qmc.Sobol(d=n, scramble=True, seed=12345).random(spec.sobol_points)
    inequalities = [1, 2, 4, 5, 6, 7]  # evaluate()'s entries besides the objective and fixed point
    scored = []
    for u in pts:
        z = lo[:n] + u * (hi[:n] - lo[:n])
        z = np.append(z, z[names.index("gain")])
        g = evaluate(z)
        if not (np.isfinite(g[0]) and g[1] <= 0):
            continue  # not stable with the decay margin
        viol = float(np.max(np.maximum(g[inequalities], 0.0)))
        scored.append((viol > 0, viol, float(g[0]), tuple(z)))
    scored.sort()
    return [np.array(t[-1]) for t in scored[:count]]
