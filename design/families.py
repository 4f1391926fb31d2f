"""Linear controller families of the design study: a 2-DOF PID, an LQG with integral action and
an H-infinity mixed-sensitivity design (issue 18).

Each family maps a few design variables (all positive, optimised in log scale) to a continuous
LTI controller ``(Ac, Bc, Cc, Dc)`` on the deviation ``u = [theta_m - theta_d, theta_dot_m -
theta_d']`` (or its first entry), sign convention ``tau_fb = Cc z + Dc u`` (a stabilising
controller has negative gains). The simulator runs its ZOH discretisation
(:class:`design.lti.LTIController`); the design model (:mod:`design.sampled_loop`) the same
discretisation written in casadi (:func:`design.casadi_linalg.zoh`), so the optimiser's
derivatives are exact. Every family is combined with the reference feedforward of
:mod:`design.tracking` (2-DOF: the reference enters through the feedforward and the reference
rate, never through a differentiated error).

``pid``
    ``tau_fb = -F(s) [kp e_theta + ki int e_theta + kd e_rate]`` with ``e_theta = theta_m -
    theta_d``, ``e_rate = theta_dot_m - theta_d'`` (the simulator's filtered derivative against
    the reference rate: a jump of the square pulse is not differentiated) and the second-order
    roll-off ``F(s) = 1 / (T^2 s^2 + 2 zeta T s + 1)``. Variables kp [N m/rad], ki
    [N m/(rad s)], kd [N m s/rad], T [s], zeta [-].
``lqg``
    The LQG controller of the kept-mode link at the nominal alpha (the interval's midpoint),
    with an integrator of the angle error: LQR on ``[x; int e]`` minimising ``int theta^2 +
    q_i (int e)^2 + rho tau^2``, and a Kalman filter for the measured angle with noise
    intensity P (the study's noise power) and a hub-torque process noise of intensity ``w``.
    Variables q_i [1/s^2], rho [rad^2/(N m)^2], w [N^2 m^2 s]. Both Riccati equations are
    solved in casadi (:func:`design.casadi_linalg.care`).
``mixsyn``
    python-control's ``mixsyn`` on the rigid link at the nominal alpha, synthesised for the plant
    shifted by 0.05 1/s (A + 0.05 I) and shifted back, so that the nominal loop decays at least
    that fast (and the integrator leaves the imaginary axis, as the synthesis needs), with
    ``W1 = (s / M + w_b) / (s + 0.2)`` (sensitivity, near-integral action below 0.2 rad/s),
    ``W2 = w_u`` (control effort) and ``W3 = (s + w_t / M) / (eps s + w_t)`` (complementary
    sensitivity: roll-off above w_t, where the flexible modes are), M = 2, eps = 1e-3. Variables
    w_b [rad/s], w_u [rad/(N m)], w_t [rad/s]. Not differentiable (mixsyn's gamma iteration):
    tuned derivative-free (Nelder-Mead in :mod:`design.optimise`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from design.casadi_linalg import care
from design.plant import FlexibleLink

__all__ = ["FamilyContext", "Family", "PID", "LQG", "MIXSYN", "SMC", "HYBRID", "FAMILIES", "family",
           "numeric_matrices", "describing_gain"]


@dataclass(frozen=True)
class FamilyContext:
    """What a family may build its controller from (numbers).

    Attributes
    ----------
    A0 : ndarray, (n, n)
        The kept-mode link's state matrix at the nominal alpha.
    G, c_theta : ndarray, (n,)
        Torque input column and hub-angle row.
    J : float
        Rigid-body inertia [kg m^2].
    slope0 : float
        c - b alpha at the nominal alpha [N m s/rad].
    noise_power : float
        Intensity of the angle noise (its PSD at low frequency) [rad^2 s].
    h : float
        Sample period [s].
    """

    A0: np.ndarray
    G: np.ndarray
    c_theta: np.ndarray
    J: float
    slope0: float
    noise_power: float
    h: float
    constants: tuple = ()

    @property
    def const(self) -> dict:
        """Family-specific constants (the paper structure's fixed parts), name -> value."""
        return dict(self.constants)

    @classmethod
    def of(cls, model: FlexibleLink, alpha0: float, noise_power: float, h: float, J: float) -> FamilyContext:
        """The context of ``model`` at the nominal ``alpha0``."""
        return cls(model.A(alpha0), model.G.copy(), model.C[0].copy(), float(J),
                   float(model.disturbance.slope(alpha0)), float(noise_power), float(h))


@dataclass(frozen=True)
class Family:
    """A controller family: its variables and their continuous controller.

    Attributes
    ----------
    name : str
    variables : tuple of str
    units : tuple of str
    n_inputs : int
        1 (theta_m - theta_d) or 2 (and theta_dot_m - theta_d').
    differentiable : bool
        Whether :meth:`matrices` accepts casadi symbols.
    """

    name: str
    variables: tuple[str, ...]
    units: tuple[str, ...]
    n_inputs: int
    differentiable: bool
    what: str

    def matrices(self, v, ctx: FamilyContext):
        """(Ac, Bc, Cc, Dc) of the values ``v`` (a sequence in :attr:`variables` order; casadi
        symbols for a differentiable family, floats otherwise)."""
        return _BUILDERS[self.name](v, ctx)

    def norm_bound(self, hi: dict[str, float], lo: dict[str, float], ctx: FamilyContext) -> float:
        """A bound on ||[[Ac, Bc], [0, 0]] h||_1 over the box [lo, hi] (fixes the ZOH's squarings)."""
        return _NORM_BOUNDS[self.name](hi, lo, ctx) * ctx.h


def _pid(v, ctx):
    kp, ki, kd, T, z = v
    # states [integral of e_theta, f, T f'] with T^2 f'' + 2 zeta T f' + f = kp e + ki int e + kd e_rate
    A = ca.vertcat(ca.horzcat(0, 0, 0), ca.horzcat(0, 0, 1 / T), ca.horzcat(ki / T, -1 / T, -2 * z / T))
    B = ca.vertcat(ca.horzcat(1, 0), ca.horzcat(0, 0), ca.horzcat(kp / T, kd / T))
    C = ca.DM([[0.0, -1.0, 0.0]])
    D = ca.DM.zeros(1, 2)
    return A, B, C, D


def _pid_norm(hi, lo, ctx):
    T = lo["T"]
    return max(hi["ki"] / T, 2.0 / T + 2 * hi["zeta"] / T, 1.0 + hi["kp"] / T, hi["kd"] / T, 1.0 / T)


def _lqg(v, ctx):
    qi, rho, w = v
    vn = ctx.noise_power
    A0, G, ct = ca.DM(ctx.A0), ca.DM(ctx.G), ca.DM(ctx.c_theta).T
    n = ctx.A0.shape[0]
    # LQR on [x; z_i], z_i' = -(theta - theta_d): the deviation's integral
    Aa = ca.vertcat(ca.horzcat(A0, ca.DM.zeros(n, 1)), ca.horzcat(-ct, ca.DM.zeros(1, 1)))
    Ba = ca.vertcat(G, ca.DM.zeros(1, 1))
    Qa = ca.vertcat(ca.horzcat(ca.mtimes(ct.T, ct), ca.DM.zeros(n, 1)),
                    ca.horzcat(ca.DM.zeros(1, n), ca.MX(1.0) * qi))
    X = care(Aa, Ba, Qa, ca.MX(1.0) * rho)
    K = ca.mtimes(Ba.T, X) / rho  # tau = -K [x; z_i]
    Kx, ki = K[:, :n], K[:, n]
    # Kalman filter: process noise w on the torque input, measurement noise P on theta
    Y = care(A0.T, ct.T, ca.mtimes(G, G.T) * w, ca.MX(1.0) * vn)
    L = ca.mtimes(Y, ct.T) / vn
    # controller on u = theta_m - theta_d: x_hat' = A0 x_hat + G tau + L (u - C x_hat); z_i' = -u
    Ac = ca.vertcat(ca.horzcat(A0 - ca.mtimes(G, Kx) - ca.mtimes(L, ct), -G * ki),
                    ca.horzcat(ca.DM.zeros(1, n), ca.DM.zeros(1, 1)))
    Bc = ca.vertcat(L, ca.DM([[-1.0]]))
    Cc = ca.horzcat(-Kx, -ki)
    Dc = ca.DM.zeros(1, 1)
    return Ac, Bc, Cc, Dc


def _lqg_norm(hi, lo, ctx):
    # ||A0|| plus generous room for the gains (checked against the realised norm in build)
    return float(np.max(np.sum(np.abs(ctx.A0), axis=0))) * 4.0 + 1e4


#: mixsyn's weights: peak bound M, roll-off floor eps, and the pole of W1 [rad/s] (its near-integral
#: action stops there: below the designs' decay margin would make the loop's slowest pole slower).
MIXSYN_M, MIXSYN_EPS, MIXSYN_W1_POLE, MIXSYN_SHIFT = 2.0, 1e-3, 0.2, 0.05
#: mixsyn controller poles faster than this are residualised away [rad/s] (10x the Nyquist rate at 1 kHz).
MIXSYN_FAST_POLE = 3e4


def _mixsyn(v, ctx):
    wb, wu, wt = (float(x) for x in v)
    s = control.tf("s")
    # the rigid link 1 / (s (J s - (c - b alpha0))), synthesised with every pole shifted right by
    # MIXSYN_SHIFT (A + shift I) and the controller shifted back: the nominal closed loop's poles
    # then lie left of -MIXSYN_SHIFT (the classic decay-rate shift), and the integrator is no
    # longer on the imaginary axis, where the H-infinity Riccati solution cannot have it
    rigid = control.ss(control.tf([1.0], [ctx.J, -ctx.slope0, 0.0]))
    n = rigid.nstates
    g = control.ss(rigid.A + MIXSYN_SHIFT * np.eye(n), rigid.B, rigid.C, rigid.D)
    w1 = (s / MIXSYN_M + wb) / (s + MIXSYN_W1_POLE)
    w3 = (s + wt / MIXSYN_M) / (MIXSYN_EPS * s + wt)
    with warnings.catch_warnings():  # python-control 0.10's augw calls its own deprecated connect()
        warnings.simplefilter("ignore", FutureWarning)
        k, _, _ = control.mixsyn(g, w1, control.tf([wu], [1.0]), w3)
    k = control.ss(k)
    k = control.ss(k.A - MIXSYN_SHIFT * np.eye(k.nstates), k.B, k.C, k.D)
    # a balanced, minimal realisation without the poles far beyond the sample rate (W3's eps puts
    # one near -w_t / eps; residualised, DC gain kept): mixsyn's own has entries of 1e6 beside 1e-3
    for _ in range(3):  # a reduction can leave a fast pole of a recombined state: again
        fast = int(np.sum(np.abs(np.linalg.eigvals(k.A)) > MIXSYN_FAST_POLE)) if k.nstates else 0
        try:
            with warnings.catch_warnings():  # "order greater than a minimal realization's": reduced to it
                warnings.simplefilter("ignore")
                k = control.balred(k, k.nstates - fast, method="matchdc" if fast else "truncate")
        except (ValueError, np.linalg.LinAlgError, ArithmeticError):
            break
        if not fast:
            break
    # mixsyn's u = -k y with y = theta: tau_fb = -k (theta_m - theta_d)
    return (np.asarray(k.A, float), np.asarray(k.B, float), -np.asarray(k.C, float),
            -np.asarray(k.D, float))


def _mixsyn_norm(hi, lo, ctx):
    return math.inf  # numeric family: discretised with scipy


PID = Family("pid", ("kp", "ki", "kd", "T", "zeta"),
             ("N m/rad", "N m/(rad s)", "N m s/rad", "s", "-"), 2, True,
             "2-DOF PID with second-order roll-off")
LQG = Family("lqg", ("q_i", "rho", "w"), ("1/s^2", "rad^2/(N m)^2", "N^2 m^2 s"), 1, True,
             "LQG with integral action at the nominal alpha")
MIXSYN = Family("mixsyn", ("w_b", "w_u", "w_t"), ("rad/s", "rad/(N m)", "rad/s"), 1, False,
                "H-infinity mixed sensitivity (python-control mixsyn) at the nominal alpha")
def _paper_structure(v, ctx, hybrid: bool):
    """The observed sliding-mode (and hybrid) controller of design.tune linearised at the origin
    with the switching term at the describing-function gain g_eq (issue 10's model):
    the observer of design.observer in front of the linearised inner law of design.controllers."""
    c = ctx.const
    J, d1 = c["J"], c["d1"]
    if hybrid:
        lam, _k_ratio, _gain, w_o, scale, g_eq = v
    else:
        lam, _k_ratio, _gain, w_o, g_eq = v
    Ds = ca.horzcat(-g_eq * lam, -(J * lam + d1 + g_eq))  # equivalent-control SMC on (theta_hat, omega_hat)
    if hybrid:
        ks0, ki0 = c["k_s0"], c["k_i0"]
        Di = ks0 * Ds + ki0 * ca.DM([[0.0, -d1]]) + ca.DM([[0.0, -c["d0"] * (c["dk_s0"] + c["dk_i0"])]])
        Ci = ki0 * scale
    else:
        Di = Ds
    zo = c["observer_damping"]
    l1, l2 = 2 * zo * w_o, w_o**2
    row2 = ca.horzcat(-l2 + Di[0] / J, (Di[1] + d1) / J)
    Aobs = ca.vertcat(ca.horzcat(-l1, 1.0), row2)
    if hybrid:
        A = ca.vertcat(ca.horzcat(Aobs, ca.vertcat(0.0, Ci / J)),
                       ca.horzcat(ca.DM([[-c["k_e"], -c["k_ed"]]]), ca.DM([[c["k_v"]]])))
        B = ca.vertcat(l1, l2, 0.0)
        C = ca.horzcat(Di, Ci)
    else:
        A, B, C = Aobs, ca.vertcat(l1, l2), Di
    return A, B, C, ca.DM.zeros(1, 1)


def _paper_norm(hi, lo, ctx):
    c = ctx.const
    w = hi["observer_bandwidth"]
    g = hi["gain"]
    return 2 * w + w * w + (c["J"] * hi["lam"] + abs(c["d1"]) + g) * (1 + hi["lam"]) / c["J"] + 1e3


#: The switching term's random-input describing function: g_eq = gain erf(phi / (sqrt 2 sigma_S)),
#: phi = k / gain = k17 k_ratio / gain (Gelb & Vander Velde 1968).
def describing_gain(v, sigma_S, ctx, hybrid: bool):
    _lam, k_ratio, gain = v[0], v[1], v[2]
    phi = ctx.const["k17"] * k_ratio / gain
    return gain * ca.erf(phi / (math.sqrt(2.0) * sigma_S))


SMC = Family("smc", ("lam", "k_ratio", "gain", "observer_bandwidth", "g_eq"),
             ("1/s", "-", "N m s/rad", "rad/s", "N m s/rad"), 1, True,
             "sliding mode (equivalent control, boundary layer) behind a rate observer")
HYBRID = Family("hybrid", ("lam", "k_ratio", "gain", "observer_bandwidth", "hinf_scale", "g_eq"),
                ("1/s", "-", "N m s/rad", "rad/s", "-", "N m s/rad"), 1, True,
                "the paper's hybrid (sliding mode + H-infinity branch, fuzzy estimator and weights) "
                "behind a rate observer")
FAMILIES = {f.name: f for f in (PID, LQG, MIXSYN, SMC, HYBRID)}
_BUILDERS = {"pid": _pid, "lqg": _lqg, "mixsyn": _mixsyn,
             "smc": lambda v, ctx: _paper_structure(v, ctx, False),
             "hybrid": lambda v, ctx: _paper_structure(v, ctx, True)}
_NORM_BOUNDS = {"pid": _pid_norm, "lqg": _lqg_norm, "mixsyn": _mixsyn_norm,
                "smc": _paper_norm, "hybrid": _paper_norm}


def family(name: str) -> Family:
    """The family ``name``.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    """
    if name not in FAMILIES:
        raise ValueError(f"unknown controller family {name!r}; known: {', '.join(FAMILIES)}")
    return FAMILIES[name]


def numeric_matrices(fam: Family, values: dict[str, float], ctx: FamilyContext):
    """(Ac, Bc, Cc, Dc) as numpy arrays for the design values ``values`` (the same arithmetic
    the optimiser differentiated: a differentiable family is evaluated through casadi)."""
    v = [float(values[k]) for k in fam.variables]
    if not fam.differentiable:
        return fam.matrices(v, ctx)
    sym = ca.MX.sym("v", len(v))
    mats = fam.matrices([sym[i] for i in range(len(v))], ctx)
    f = ca.Function("m", [sym], [ca.MX(m) if not isinstance(m, ca.MX) else m for m in mats])
    return tuple(np.array(m, dtype=float) for m in f(v))
