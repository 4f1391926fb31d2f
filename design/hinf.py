"""H-infinity synthesis for the ``corrected`` reading: a polytopic state-feedback LMI.

Design model
------------
The rigid link linearised about theta_dot = 0 (eq. 18) in error coordinates
e = theta_d - theta with theta_d constant, the model feedforward
J_hat theta_d_ddot - d_hat(theta_dot) already applied (its linear part
-d_hat'(0) theta_dot is folded into the damping), the H-infinity torque v
as a state and its rate as the design input::

    x = [e, e_dot, v],   u = v_dot,   w = hub disturbance torque [N m],
    J e_ddot = -v - w + a e_dot,      a = c - b alpha - d_hat'(0)   [N m s/rad],
    z = [e / e_s,  v / tau_s,  v_dot / taudot_s].

(a > 0 is anti-damping.) The disturbance enters where the torque does, so
without the torque-rate channel the infimal gamma is approached only as the
gain grows without bound (cheap control); penalising v_dot makes it finite.

Synthesis
---------
With Y = P^-1 > 0 and W = K Y (K = W Y^-1), minimise gamma subject to, at both
vertices a_j of the damping interval (Boyd et al., LMIs in System and Control
Theory, SIAM 1994, Sec. 7.5.1; Gahinet & Apkarian 1994)::

    [ A_j Y + Y A_j' + B2 W + W' B2'   B1        (C1 Y + D12 W)' ]
    [ B1'                             -gamma I   0               ]  <= -eps I,
    [ C1 Y + D12 W                     0        -gamma I         ]

    [ -R Y            A_j Y + B2 W ]
    [ (A_j Y + B2 W)'  -R Y        ]  <= -eps I     (poles in |s| <= R; Chilali & Gahinet 1996)

One Y for both vertices: A(alpha) is affine in alpha, so the LMIs hold on the
whole interval and ||T_zw|| < gamma for every (even time-varying) alpha in it.
The controller is v_dot = k_e e + k_ed e_dot + k_v v, a first-order lag of
DC gain kp = -k_e / k_v on e and kd = -k_ed / k_v on e_dot.

The LMI is solved by cvxpy/Clarabel; the solution is re-checked in numpy
(eigenvalues of every LMI at the returned point) and the vertex norms are
recomputed from the closed loop with python-control after a pole check.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import cvxpy as cp
import numpy as np

from design import interrupts

__all__ = ["HinfSpec", "HinfDesign", "design_matrices", "vertex_closed_loop", "synthesise"]


@dataclass(frozen=True)
class HinfSpec:
    """Scales and constraints of the design (see module docstring).

    Attributes
    ----------
    J : float
        Inertia of the design model [kg m^2].
    damping : tuple of float
        (a_min, a_max): the two vertex values of a = c - b alpha - d_hat'(0) [N m s/rad].
    error_scale : float
        e_s [rad].
    torque_scale : float
        tau_s [N m].
    torque_rate_scale : float
        taudot_s [N m/s].
    disturbance_scale : float
        Size of the hub disturbance torque w [N m].
    pole_radius : float
        R [rad/s].
    eps : float
        Strictness margin of the LMIs.
    """

    # No defaults: the values come from the reading (design/readings.py), the
    # one place where they are chosen and justified.
    J: float
    damping: tuple[float, float]
    error_scale: float
    torque_scale: float
    torque_rate_scale: float
    disturbance_scale: float
    pole_radius: float
    eps: float

    def __post_init__(self) -> None:
        vals = (self.J, self.error_scale, self.torque_scale, self.torque_rate_scale,
                self.disturbance_scale, self.pole_radius, self.eps)
        if not all(np.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"HinfSpec: J, scales, pole_radius and eps must be > 0, got {vals}")
        d = tuple(float(x) for x in self.damping)
        if len(d) != 2 or not all(np.isfinite(d)) or d[0] > d[1]:
            raise ValueError(f"HinfSpec.damping must be (a_min, a_max) finite with a_min <= a_max, "
                             f"got {self.damping!r}")
        object.__setattr__(self, "damping", d)


@dataclass(frozen=True)
class HinfDesign:
    """Result of :func:`synthesise`.

    Attributes
    ----------
    spec : HinfSpec
    K : ndarray, (3,)
        (k_e, k_ed, k_v) of v_dot = k_e e + k_ed e_dot + k_v v.
    gamma : float
        The LMI bound on ||T_zw||_inf over the damping interval.
    status : str
        Solver status (``"optimal"`` is the only one accepted).
    certified : bool
        Solver optimal, Y > 0 and every LMI negative definite when re-checked in numpy.
    max_lmi_eig : float
        Largest eigenvalue of the LMIs at the solution (numpy; < 0 when certified).
    vertex_gamma : tuple of float
        ||T_zw||_inf at each damping vertex, by python-control (inf if unstable).
    vertex_poles : tuple of ndarray
        Closed-loop poles at each vertex [1/s].
    """

    spec: HinfSpec
    K: np.ndarray
    gamma: float
    status: str
    certified: bool
    max_lmi_eig: float
    vertex_gamma: tuple[float, float]
    vertex_poles: tuple[np.ndarray, np.ndarray]

    @property
    def kp(self) -> float:
        """DC gain on e [N m/rad]."""
        return float(-self.K[0] / self.K[2])

    @property
    def kd(self) -> float:
        """DC gain on e_dot [N m s/rad]."""
        return float(-self.K[1] / self.K[2])

    @property
    def lag_pole(self) -> float:
        """Pole k_v of the controller's torque lag [1/s] (< 0)."""
        return float(self.K[2])


def design_matrices(spec: HinfSpec, a: float) -> dict[str, np.ndarray]:
    """Generalised plant (A, B1, B2, C1, D11, D12) of the design model at damping ``a``."""
    J = spec.J
    return {
        "A": np.array([[0.0, 1.0, 0.0], [0.0, a / J, -1.0 / J], [0.0, 0.0, 0.0]]),
        "B1": np.array([[0.0], [-spec.disturbance_scale / J], [0.0]]),
        "B2": np.array([[0.0], [0.0], [1.0]]),
        "C1": np.array([[1.0 / spec.error_scale, 0.0, 0.0], [0.0, 0.0, 1.0 / spec.torque_scale],
                        [0.0, 0.0, 0.0]]),
        "D11": np.zeros((3, 1)),
        "D12": np.array([[0.0], [0.0], [1.0 / spec.torque_rate_scale]]),
    }


def vertex_closed_loop(spec: HinfSpec, K: np.ndarray, a: float) -> control.StateSpace:
    """Closed loop w -> z of the design model with u = K x, at damping ``a``."""
    m = design_matrices(spec, a)
    K = np.asarray(K, dtype=float).reshape(1, 3)
    return control.ss(m["A"] + m["B2"] @ K, m["B1"], m["C1"] + m["D12"] @ K, m["D11"])


def _lmis(spec: HinfSpec, a: float, Y, W, g):
    m = design_matrices(spec, a)
    A, B1, B2, C1, D12 = m["A"], m["B1"], m["B2"], m["C1"], m["D12"]
    AY = A @ Y + B2 @ W
    CY = C1 @ Y + D12 @ W
    nz, nw = C1.shape[0], B1.shape[1]
    hinf = [[AY + AY.T, B1, CY.T], [B1.T, -g * np.eye(nw), np.zeros((nw, nz))],
            [CY, np.zeros((nz, nw)), -g * np.eye(nz)]]
    R = spec.pole_radius
    disk = [[-R * Y, AY], [AY.T, -R * Y]]
    return hinf, disk


def _hinf_norm(sys: control.StateSpace) -> float:
    if np.max(np.real(sys.poles())) >= 0.0:
        return float("inf")
    return float(control.norm(sys, "inf", tol=1e-10, method="slycot", print_warning=False))


def synthesise(spec: HinfSpec) -> HinfDesign:
    """Minimise gamma over the LMIs of the module docstring (Clarabel).

    Never raises on solver failure: ``status``/``certified`` say what happened
    and K is NaN when there is no solution.
    """
    n = 3
    Y = cp.Variable((n, n), symmetric=True)
    W = cp.Variable((1, n))
    g = cp.Variable()
    eps = spec.eps
    cons = [Y >> eps * np.eye(n)]
    for a in spec.damping:
        hinf, disk = _lmis(spec, a, Y, W, g)
        H = cp.bmat(hinf)
        D = cp.bmat(disk)
        # symmetrise explicitly: ">>" on a non-symmetric expression constrains its symmetric part
        cons += [(H + H.T) / 2 << -eps * np.eye(H.shape[0]), (D + D.T) / 2 << -eps * np.eye(D.shape[0])]
    prob = cp.Problem(cp.Minimize(g), cons)
    try:
        interrupts.call(prob.solve, solver="CLARABEL")
        status = str(prob.status)
    except cp.error.SolverError as exc:  # pragma: no cover - solver failure path
        status = f"solver error: {exc}".splitlines()[0]
    if Y.value is None or W.value is None or g.value is None:
        nan3 = np.full(3, np.nan)
        return HinfDesign(spec, nan3, float("nan"), status, False, float("nan"),
                          (float("inf"), float("inf")), (nan3, nan3))
    Yv, Wv, gv = np.asarray(Y.value), np.asarray(W.value), float(g.value)
    Yv = 0.5 * (Yv + Yv.T)
    K = (Wv @ np.linalg.inv(Yv)).ravel()
    worst = -float(np.min(np.linalg.eigvalsh(Yv)))
    for a in spec.damping:
        for blocks in _lmis(spec, a, Yv, Wv, gv):
            M = np.block(blocks)
            worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))))
    v_gamma, v_poles = [], []
    for a in spec.damping:
        cl = vertex_closed_loop(spec, K, a)
        v_poles.append(np.sort_complex(cl.poles()))
        v_gamma.append(_hinf_norm(cl))
    # the solver was asked for LMI <= -eps; accept the point only with half that margin left
    certified = status == "optimal" and worst < -0.5 * spec.eps
    return HinfDesign(spec, K, gv, status, certified, worst, tuple(v_gamma), tuple(v_poles))
