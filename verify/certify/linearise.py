"""The discrete controller as the simulator runs it, linearised exactly (issue 19).

:func:`verify.certify.sampled.policy_jacobian` differentiates a policy by finite differences:
a float with an unproven error. The proofs of :mod:`verify.certify.sampled_certificate` instead
take the controller's one-sample map from its own matrices:

* a policy with a ``discrete`` python-control ``StateSpace`` (``dt`` = the sample period,
  inputs ``[theta_m, theta_dot_m]`` deviations, output the torque), such as
  :class:`design.lti.LTIController`, *is* that map: its matrices are taken exactly
  (binary64 floats are rationals). An integrator is a state with ``A = 1`` exactly;
* the study's own nonlinear controllers (:class:`design.controllers.Controller`, and
  :class:`design.observer.ObservedController` around one) are differentiated at the
  origin from the design's formula: the branch gains (k / phi, lambda, J_hat, the
  H-infinity gains, the ZOH exp(k_v h) of the synthesised state, the observer's ZOH
  matrices) enter exactly, and the fuzzy estimator's and weights' values and slopes at
  theta_dot = 0 are evaluated by the design's own eq. 11 / eq. 20-22 code
  (:mod:`design.fuzzy`, written against a namespace of array operations) run on
  truncated power series in ball arithmetic (``flint.arb_series``): an automatic
  derivative whose every rounding is enclosed.

The result (:class:`DiscreteLinear`) is a ball matrix map; its radii (about 1e-35 at
the 128-bit working precision) are part of what the proofs carry. What is linearised is
the ideal real-arithmetic formula with the controller's parameters: the simulator's own
rounding (one ulp per operation) is no more part of it than the integrator's.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from flint import arb, arb_mat, arb_series

from design import fuzzy as _fz
from verify.certify.balls import PREC, ball, bmat, mid, prec

__all__ = ["DiscreteLinear", "NoExactLinearisation", "exact_linearisation", "fuzzy_taylor"]


class NoExactLinearisation(TypeError):
    """A policy whose one-sample map cannot be read off exactly (the message says why)."""


@dataclass(frozen=True, eq=False)
class DiscreteLinear:
    """``z_k+1 = A z_k + B y_k``, ``tau_k = C z_k + D y_k``, ``y = [theta_m, theta_dot_m]``.

    The policy's map about the origin (zero reference), as ball matrices.

    Attributes
    ----------
    A : arb_mat, (n_z, n_z)
    B : arb_mat, (n_z, 2)
    C : arb_mat, (1, n_z)
    D : arb_mat, (1, 2)
    source : str
        How it was obtained (for the certificate's text and the log).
    """

    A: arb_mat
    B: arb_mat
    C: arb_mat
    D: arb_mat
    source: str

    @property
    def n_z(self) -> int:
        """Controller states."""
        return self.A.nrows()

    def floats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Midpoints (A, B, C, D) as float arrays (a heuristic copy, not a bound)."""
        n = self.n_z
        f = [mid(M) if M.nrows() and M.ncols() else np.zeros((M.nrows(), M.ncols()))
             for M in (self.A, self.B, self.C, self.D)]
        f[0] = f[0].reshape(n, n)
        return f[0], f[1].reshape(n, 2), f[2].reshape(1, n), f[3].reshape(1, 2)


# --------------------------------------------------------------------------- fuzzy Taylor
class _Series:
    """The array namespace of :mod:`design.fuzzy` for one scalar input as a power series.

    Values are lists (one entry per rule) of ``arb_series``, or a single series; the
    constants (centres, precisions, consequents) are the estimator's floats, taken exactly.
    ``clip`` is the identity: it is only used where the input's constant term lies strictly
    inside the universe (checked by :func:`fuzzy_taylor`), where clip is the identity near it.
    """

    @staticmethod
    def _c(x):
        return ball(float(x))

    @staticmethod
    def clip(x, lo, hi):
        return x

    @staticmethod
    def rules(x):
        return x

    @staticmethod
    def sub(a, b):
        b = np.atleast_1d(np.asarray(b, dtype=float))
        return [a - _Series._c(v) for v in b] if not isinstance(a, list) else \
            [ai - bi for ai, bi in zip(a, _Series._bcast(b, len(a)), strict=True)]

    @staticmethod
    def _bcast(b, n):
        if isinstance(b, list):
            return b
        arr = np.atleast_1d(np.asarray(b, dtype=float))
        return [_Series._c(v) for v in (arr if arr.size == n else np.full(n, float(arr.ravel()[0])))]

    @staticmethod
    def sub_(a, b):
        if isinstance(b, list):
            return [ai - bi for ai, bi in zip(a, b, strict=True)]
        return [ai - b for ai in a]

    @staticmethod
    def square_(a):
        return [v * v for v in a]

    @staticmethod
    def mul_(a, b):
        return [ai * bi for ai, bi in zip(a, _Series._bcast(b, len(a)), strict=True)]

    @staticmethod
    def exp_(a):
        return [v.exp() for v in a]

    @staticmethod
    def rmax(z):
        # any common constant leaves the centre average unchanged: the largest constant term
        return ball(max(float(_coeffs(v)[0].mid()) for v in z))

    @staticmethod
    def rsum(w):
        s = w[0]
        for v in w[1:]:
            s = s + v
        return s

    @staticmethod
    def dot(w, y):
        ys = _Series._bcast(y, len(w))
        s = w[0] * ys[0]
        for wi, yi in zip(w[1:], ys[1:], strict=True):
            s = s + wi * yi
        return s

    @staticmethod
    def tanh(x):
        return 1 - 2 / ((2 * x).exp() + 1)

    @staticmethod
    def where(ok, a, b):
        if ok is not True:
            raise ArithmeticError("the normalised weights' 0/0 branch at the origin")
        return a


def _coeffs(s) -> tuple[arb, arb]:
    c = s.coeffs()
    return (c[0] if len(c) > 0 else arb(0)), (c[1] if len(c) > 1 else arb(0))


def fuzzy_taylor(est, wts=None) -> dict[str, tuple[arb, arb]]:
    """Values and slopes at theta_dot = 0 of d_hat (eq. 11) and, with ``wts``, of
    k_s(theta_dot, d_hat(theta_dot)), k_i(...) (eq. 20-22), as balls.

    Returns
    -------
    dict
        ``{"d_hat": (d0, d1)}`` (and ``"k_s"``, ``"k_i"``): (value, derivative) [N m, N m s/rad; -].

    Raises
    ------
    ArithmeticError
        If 0 is not strictly inside a universe (clip would kink there).
    """
    with prec(PREC):
        x = arb_series([0, 1], prec=2)
        if not (est.x_min < 0 < est.x_max):
            raise ArithmeticError("theta_dot = 0 is not inside the estimator's universe")
        dh = _fz._centre_average(_Series, x, est.x_min, est.x_max, est.centres, est._nhp,
                                 est.consequents)
        out = {"d_hat": _coeffs(dh)}
        if wts is not None:
            if not (wts.x_min < 0 < wts.x_max):
                raise ArithmeticError("theta_dot = 0 is not inside the weights' universe")
            ks, ki = _fz._nf_gains(_Series, x, dh, wts.x_min, wts.x_max, wts.centres, wts._nhp,
                                   wts.omega_s, wts.omega_i, wts.normalise)
            out["k_s"], out["k_i"] = _coeffs(ks), _coeffs(ki if not isinstance(ki, float) else x * 0 + ki)
    return out


# --------------------------------------------------------------------------- the study's controllers
def _row(*v) -> arb_mat:
    return arb_mat(1, len(v), [ball(x) if not isinstance(x, arb) else x for x in v])


def _branches(ctrl) -> tuple[arb_mat, arb_mat, arb_mat, arb_mat]:
    """(A, B, C, D) of a :class:`design.controllers.Controller` (the design's formula)."""
    rd, g = ctrl.reading, ctrl.gains
    kind = ctrl.kind
    lam = ball(g["lam"])
    est = ctrl.estimator
    tay = fuzzy_taylor(est, ctrl.weights if kind == "hybrid" else None) if est is not None else {}
    d0, d1 = tay.get("d_hat", (arb(0), arb(0)))
    h = ball(ctrl.sample_period)
    zero = arb(0)
    # sliding-mode branch: (D row, torque at the origin)
    Ds, ts0 = None, zero
    if kind != "hinf":
        k, phi = ball(g["k"]), ball(g["phi"])
        if rd.smc_law == "printed":
            gg = 1 - k / phi
            Ds = _row(-gg * lam, -gg)
        else:
            J = ball(g["J_hat"])
            Ds = _row(-(k / phi) * lam, -(J * lam + d1 + k / phi))
            ts0 = -d0
    # H-infinity branch: (A, B, C, D, torque at the origin)
    Ai = Bi = Ci = Di = None
    ti0 = zero
    if kind != "smc":
        if rd.hinf == "static":
            K = ball(g["K"])
            Di = {"e": _row(-K, 0), "-theta": _row(-K, 0), "S": _row(-K * lam, -K),
                  "e_dot": _row(0, -K)}[ctrl.params.K_multiplies]
            Ai, Bi, Ci = arb_mat(0, 0), arb_mat(0, 2), arb_mat(1, 0)
        else:
            ke, ked, kv, sc = (ball(g[n]) for n in ("k_e", "k_ed", "k_v", "hinf_scale"))
            ad = (kv * h).exp()
            bd = (kv * h).expm1() / kv
            Ai = arb_mat(1, 1, [ad])
            Bi = arb_mat(1, 2, [-bd * ke, -bd * ked])  # bd (k_e e + k_ed e_dot), e = -theta_m
            Ci = arb_mat(1, 1, [sc])
            ff = rd.hinf_feedforward
            Di = _row(0, -d1 if ff else 0)
            ti0 = -d0 if ff else zero
    if kind == "smc":
        return arb_mat(0, 0), arb_mat(0, 2), arb_mat(1, 0), Ds
    if kind == "hinf":
        return Ai, Bi, Ci, Di
    (ks0, dks), (ki0, dki) = tay["k_s"], tay["k_i"]
    D = Ds * ks0 + Di * ki0 + _row(0, ts0 * dks + ti0 * dki)
    return Ai, Bi, Ci * ki0, D


def _observed(ctrl) -> tuple[arb_mat, arb_mat, arb_mat, arb_mat]:
    """(A, B, C, D) of a :class:`design.observer.ObservedController`: the observer's ZOH
    (its own matrices Phi, Gam) fed with the held (tau_k + d_hat(omega_hat_k)) / J_hat."""
    Ai, Bi, Ci, Di = _branches(ctrl.inner)
    est = ctrl.inner.estimator
    d1 = fuzzy_taylor(est)["d_hat"][1] if est is not None else arb(0)
    J = ball(ctrl.J_hat)
    phi, gam = bmat(ctrl._phi), bmat(ctrl._gam)
    ni = Ai.nrows()
    n = 2 + ni
    # u = (tau + d_hat(om)) / J over [th, om, z_i]
    urow = [Di[0, 0] / J, (Di[0, 1] + d1) / J] + [Ci[0, j] / J for j in range(ni)]
    A = arb_mat(n, n)
    for r in range(2):
        for c in range(2):
            A[r, c] = phi[r, c] + gam[r, 1] * urow[c]
        for c in range(ni):
            A[r, 2 + c] = gam[r, 1] * urow[2 + c]
    for r in range(ni):
        A[2 + r, 0], A[2 + r, 1] = Bi[r, 0], Bi[r, 1]
        for c in range(ni):
            A[2 + r, 2 + c] = Ai[r, c]
    B = arb_mat(n, 2)
    B[0, 0], B[1, 0] = gam[0, 0], gam[1, 0]  # theta_m enters through the observer only
    C = arb_mat(1, n, [Di[0, 0], Di[0, 1]] + [Ci[0, j] for j in range(ni)])
    return A, B, C, arb_mat(1, 2)


def exact_linearisation(ctrl) -> DiscreteLinear:
    """The policy's one-sample map about the origin, in ball arithmetic (module docstring).

    Raises
    ------
    NoExactLinearisation
        For a policy that is neither a discrete LTI controller nor one of the study's.
    ArithmeticError
        If the study's controller is not differentiable at the origin.
    """
    from design.controllers import Controller
    from design.observer import ObservedController

    with prec(PREC):
        sysd = getattr(ctrl, "discrete", None)
        if isinstance(sysd, control.StateSpace) and sysd.dt not in (None, 0):
            n = sysd.nstates
            A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (sysd.A, sysd.B, sysd.C, sysd.D))
            if sysd.ninputs != 2 or sysd.noutputs != 1:
                raise NoExactLinearisation(f"the discrete controller must map [theta_m, theta_dot_m] to "
                                           f"the torque, found {sysd.ninputs} inputs, {sysd.noutputs} outputs")
            return DiscreteLinear(bmat(A.reshape(n, n)) if n else arb_mat(0, 0),
                                  bmat(B.reshape(n, 2)) if n else arb_mat(0, 2),
                                  bmat(C.reshape(1, n)) if n else arb_mat(1, 0), bmat(D.reshape(1, 2)),
                                  "its discrete-time matrices, exactly")
        if isinstance(ctrl, ObservedController):
            return DiscreteLinear(*_observed(ctrl), "the design's formula (observer ZOH, branch gains); "
                                  "fuzzy slopes in ball arithmetic")
        if isinstance(ctrl, Controller):
            return DiscreteLinear(*_branches(ctrl), "the design's formula (branch gains); fuzzy slopes "
                                  "in ball arithmetic")
    raise NoExactLinearisation(f"{type(ctrl).__name__} has no exact one-sample map: give it a discrete "
                               "python-control StateSpace as 'discrete' (design.lti.LTIController)")
