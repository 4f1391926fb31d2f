"""Sliding-mode, H-infinity and hybrid controllers (paper Section IV, eq. 12-22).

:func:`make_controller` builds a batched discrete-time policy (the
:class:`design.simulate.Policy` protocol) for one reading
(:mod:`design.readings`) and one kind:

``"smc"``
    tau = tau_s. Reading ``paper``: tau_s = S - k sat(S / phi) (eq. 16);
    ``corrected``: tau_s = J_hat (theta_d_ddot + lam e_dot) - d_hat(theta_dot_m)
    + k sat(S / phi). In both S = e_dot + lam e, e = theta_d - theta_m,
    e_dot = theta_d_dot - theta_dot_m (eq. 12).
``"hinf"``
    tau = tau_inf. ``paper``: K times e, -theta, S or e_dot
    (``controller.K_multiplies``). ``corrected``: the synthesised controller of
    :mod:`design.hinf`, v_dot = k_e e + k_ed e_dot + k_v v, tau_inf =
    [J_hat theta_d_ddot - d_hat(theta_dot_m)] + hinf_scale v; v is the policy's
    state, advanced by the exact discretisation for inputs held over a sample.
``"hybrid"``
    tau = k_s tau_s + k_i tau_inf (eq. 20) with (k_s, k_i) =
    weights(theta_dot_m, d_hat(theta_dot_m)) (eq. 21-22, Table 3), normalised
    in ``corrected``.

:func:`closed_loop_linear` linearises the loop (plant, derivative filter,
controller) about theta = theta_d = 0, theta_dot = 0. Every controller carries
its linearisation about that point (:class:`LinearController`) and the
DC-equivalent PD gains ``kp``, ``kd`` (tau = -(kp theta + kd theta_dot_m) + ...).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

import control
import numpy as np

from design.affine import coefficients
from design.fuzzy import (
    FusedFuzzy,
    FuzzyEstimator,
    NeuroFuzzyWeights,
    _scalar,
    intuitive_estimator,
    optimal_estimator,
    paper_weights,
    sup_abs_error,
)
from design.hinf import HinfDesign, HinfSpec, synthesise
from design.kernels import blocks as kb
from design.params import ControllerParams, Study
from design.plant import FlexibleLink
from design.readings import READINGS, Reading, controller_fields_used

__all__ = [
    "closed_loop_state_matrix",
    "KINDS",
    "CL_OUTPUTS",
    "RESIDUAL_OUTPUT",
    "LinearController",
    "Controller",
    "FusedFuzzy",
    "make_controller",
    "closed_loop_linear",
    "closed_loop_affine",
    "hinf_design",
]

#: Controller kinds accepted by :func:`make_controller`.
KINDS = ("smc", "hinf", "hybrid")
#: Outputs of :func:`closed_loop_linear`, in order.
CL_OUTPUTS = ("e", "tau", "theta", "theta_dot", "tip_deflection")

_FD_STEP = 1e-6  # central-difference step for d_hat'(0) and the weights' slope [rad/s]


@dataclass(frozen=True)
class LinearController:
    """Linearisation of a controller about theta = theta_d = 0, theta_dot = 0.

    ``x_k_dot = Ak x_k + Bk y``, ``tau = tau0 + Ck x_k + Dk y`` with
    ``y = [theta_m, theta_dot_m]`` (rad, rad/s) and tau in N m.

    Attributes
    ----------
    Ak : ndarray, (nk, nk)
    Bk : ndarray, (nk, 2)
    Ck : ndarray, (1, nk)
    Dk : ndarray, (1, 2)
    tau0 : float
        Torque at the linearisation point [N m] (not part of the LTI model).
    """

    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: np.ndarray
    tau0: float = 0.0

    @property
    def n_states(self) -> int:
        """Controller order nk."""
        return self.Ak.shape[0]

    def dc_gain(self) -> np.ndarray:
        """DC gain y -> tau, (2,): Dk - Ck Ak^-1 Bk."""
        if self.n_states == 0:
            return self.Dk.ravel().copy()
        return (self.Dk - self.Ck @ np.linalg.solve(self.Ak, self.Bk)).ravel()


def _static(d_theta: float, d_theta_dot: float, tau0: float = 0.0) -> LinearController:
    return LinearController(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)),
                            np.array([[d_theta, d_theta_dot]]), tau0)


@dataclass(frozen=True, eq=False)
class Controller:
    """A batched controller satisfying :class:`design.simulate.Policy`.

    Build with :func:`make_controller`. Calling it does no validation (hot path).

    Attributes
    ----------
    reading : Reading
    kind : str
    params : ControllerParams
        The controller section actually used (with overrides).
    n_states : int
        Internal states per run (1 for the synthesised H-infinity branch, else 0).
    kp, kd : float
        DC-equivalent PD gains about the origin: tau ~ -(kp theta + kd theta_dot_m)
        [N m/rad, N m s/rad].
    linear : LinearController
        Linearisation about the origin.
    derivative_tau : float
        Time constant of the simulator's derivative filter the controller was built for [s].
    sample_period : float
        1 / sample rate [s].
    gains : Mapping
        Read-only named constants for reports (k, phi, K, J_hat, k_s0, k_i0, d_hat0, ...).
    hinf : HinfDesign or None
        The synthesis, for the synthesised H-infinity branch.
    estimator : FuzzyEstimator or None
    weights : NeuroFuzzyWeights or None
    """

    reading: Reading
    kind: str
    params: ControllerParams
    n_states: int
    kp: float
    kd: float
    linear: LinearController
    derivative_tau: float
    sample_period: float
    gains: Mapping[str, float]
    hinf: HinfDesign | None
    estimator: FuzzyEstimator | None
    weights: NeuroFuzzyWeights | None
    _step: Callable = field(repr=False)
    _kernel: tuple = field(default=(), repr=False)

    @property
    def name(self) -> str:
        """``"<reading>/<kind>"``."""
        return f"{self.reading.name}/{self.kind}"

    def kernel_blocks(self) -> tuple:
        """The torque law as the compiled simulator's blocks (:mod:`design.kernels.blocks`): the
        same constants as the numpy step, for :func:`design.simulate.simulate`'s fast path."""
        return self._kernel

    def initial_state(self, nb: int) -> np.ndarray:
        """Zero controller states, (nb, n_states)."""
        return np.zeros((int(nb), self.n_states))

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: Any,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Torque (nb,) [N m] for this sample and the next state (nb, n_states)."""
        return self._step(theta_m, theta_dot_m, ref, z)


# --------------------------------------------------------------------------- helpers
def _slope(f: Callable[[np.ndarray], np.ndarray]) -> float:
    """d f / d theta_dot at 0 by a central difference (f smooth there)."""
    h = _FD_STEP
    v = np.asarray(f(np.array([-h, h])), dtype=float)
    return float((v[1] - v[0]) / (2.0 * h))


@functools.lru_cache(maxsize=16)
def _cached_synthesis(spec: HinfSpec) -> HinfDesign:
    return synthesise(spec)


def hinf_design(study: Study, reading: Reading, d_hat_slope: float) -> HinfDesign:
    """The synthesised H-infinity design for ``study`` under ``reading`` (cached).

    The damping vertices are c - b alpha - d_hat'(0) at alpha_max and alpha_min
    (without the d_hat'(0) term when ``reading.hinf_feedforward`` is False).
    """
    dist = study.disturbance
    s = d_hat_slope if reading.hinf_feedforward else 0.0
    a_lo = dist.slope(dist.alpha_max) - s
    a_hi = dist.slope(dist.alpha_min) - s
    spec = HinfSpec(
        J=study.plant.J_rigid, damping=(a_lo, a_hi), error_scale=reading.error_scale,
        torque_scale=reading.torque_scale, torque_rate_scale=reading.torque_rate_scale,
        disturbance_scale=reading.disturbance_scale, pole_radius=reading.pole_radius,
        eps=reading.lmi_eps,
    )
    return _cached_synthesis(spec)


def _split_overrides(reading: Reading, overrides: dict[str, Any]
                     ) -> tuple[dict[str, Any], dict[str, Any]]:
    ctrl_fields = {f.name for f in fields(ControllerParams)}
    read_fields = {f.name for f in fields(Reading)} - {"name"}
    unknown = sorted(set(overrides) - ctrl_fields - read_fields)
    if unknown:
        raise ValueError(f"unknown override(s) {', '.join(map(repr, unknown))}; allowed: "
                         f"{', '.join(sorted(ctrl_fields | read_fields))}")
    ctrl = {k: v for k, v in overrides.items() if k in ctrl_fields}
    read = {k: v for k, v in overrides.items() if k in read_fields}
    return ctrl, read


# --------------------------------------------------------------------------- branches
# constants of the hot-path closures are read-only 0-d arrays (design.fuzzy._scalar): the
# same arithmetic as Python floats, less overhead per ufunc call
_const = _scalar
_ONE, _MINUS_ONE = _const(1.0), _const(-1.0)


def _sat(x: np.ndarray) -> np.ndarray:
    return np.minimum(np.maximum(x, _MINUS_ONE), _ONE)


def _k_sat(S: np.ndarray, inv_phi: float, k: float) -> np.ndarray:
    """``k * _sat(S * inv_phi)`` (the same operations, one temporary fewer)."""
    q = _sat(S * inv_phi)
    q *= k
    return q


def _surface(thm: np.ndarray, tdm: np.ndarray, ref: Any, lam: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e = r - theta_m, e_dot = r_dot - theta_dot_m, S = e_dot + lam e (eq. 12)."""
    e = ref.r - thm
    ed = ref.r_dot - tdm
    S = lam * e
    S += ed
    return e, ed, S


@dataclass(frozen=True, eq=False)
class _Branch:
    """One branch of the torque law: its hot-path function, linearisation and constants.

    ``tau_s(thm, tdm, ref, dh) -> (tau_s, e, e_dot, S)`` for a sliding-mode branch,
    ``tau_inf(thm, e, e_dot, S, ref, dh, z) -> (tau_inf, z_next)`` for an H-infinity branch.
    """

    torque: Callable
    linear: LinearController
    gains: dict[str, float]
    n_states: int = 0
    design: HinfDesign | None = None
    kernel: Any = None  # the same law as a block of design.kernels.blocks


def _resolve(reading: str | Reading, overrides: dict[str, Any], study: Study
             ) -> tuple[Reading, ControllerParams]:
    """The reading with its overrides applied, and the controller section with its own."""
    if isinstance(reading, Reading):
        rd = reading
    elif reading in READINGS:
        rd = READINGS[reading]
    else:
        raise ValueError(f"unknown reading {reading!r}; known: {', '.join(map(repr, READINGS))}")
    ctrl_over, read_over = _split_overrides(rd, overrides)
    if read_over:
        rd = replace(rd, **read_over)
    used = controller_fields_used(rd)
    unused = sorted(set(ctrl_over) - set(used))
    if unused:
        raise ValueError(f"override(s) {', '.join(map(repr, unused))} not used by reading "
                         f"{rd.name!r} (it uses {', '.join(used)})")
    return rd, (replace(study.controller, **ctrl_over) if ctrl_over else study.controller)


def _estimator(study: Study, rd: Reading, kind: str) -> FuzzyEstimator | None:
    """The fuzzy estimator of eq. 11 if the controller uses d_hat, else None."""
    use_s, use_i = kind != "hinf", kind != "smc"
    need = kind == "hybrid" or (use_s and rd.smc_law == "equivalent") or (
        use_i and rd.hinf == "synthesised" and rd.hinf_feedforward)
    if not need:
        return None
    if rd.estimator == "intuitive":
        return intuitive_estimator(study.fuzzy)
    res = optimal_estimator(study.fuzzy, study.disturbance, "minimax")
    if not res.success:
        raise RuntimeError(f"minimax estimator not found: {res.status}")
    return res.estimator


def _smc_printed(cp_: ControllerParams, lam: float) -> _Branch:
    """Eq. 16 as printed: tau_s = S - k sat(S / phi)."""
    k = float(cp_.k)
    phi = float(cp_.boundary_layer)
    c_lam, c_inv_phi, c_k = _const(lam), _const(1.0 / phi), _const(k)

    def tau_s(thm, tdm, ref, dh):
        e, ed, S = _surface(thm, tdm, ref, c_lam)
        return np.subtract(S, _k_sat(S, c_inv_phi, c_k)), e, ed, S

    g = 1.0 - k / phi  # linear zone |S| < phi
    return _Branch(tau_s, _static(-g * lam, -g, 0.0), {"k": k, "phi": phi},
                   kernel=kb.SmcPrinted(k, 1.0 / phi))


def _smc_equivalent(study: Study, rd: Reading, cp_: ControllerParams, lam: float,
                    est: FuzzyEstimator, d0: float, d1: float) -> _Branch:
    """Equivalent control: tau_s = J_hat (theta_d_ddot + lam e_dot) - d_hat + k sat(S / phi)."""
    J = float(study.plant.J_rigid)
    gains: dict[str, float] = {}
    if rd.switching_gain == "eq17":
        dist = study.disturbance
        bound = sup_abs_error(est, dist, dist.alpha_min, dist.alpha_max)
        k = (1.0 + rd.switching_margin) * bound
        gains["sup_estimation_error"] = bound
    else:
        k = float(cp_.k)
    phi = k / (lam * J) if rd.boundary_layer == "balance" else float(cp_.boundary_layer)
    if not phi > 0:
        raise ValueError(f"boundary layer phi = {phi!r} rad/s must be > 0 (k = {k!r})")
    inv_phi = 1.0 / phi
    Jl = J * lam
    c_lam, c_inv_phi, c_k, c_J, c_Jl = (_const(v) for v in (lam, inv_phi, k, J, Jl))

    def tau_s(thm, tdm, ref, dh):
        e, ed, S = _surface(thm, tdm, ref, c_lam)
        out = c_Jl * ed
        out += c_J * ref.r_ddot
        out -= dh
        out += _k_sat(S, c_inv_phi, c_k)  # J r_ddot + J lam e_dot - d_hat + k sat(S / phi)
        return out, e, ed, S

    gains.update(J_hat=J, k=k, phi=phi)
    return _Branch(tau_s, _static(-(k / phi) * lam, -(Jl + d1 + k / phi), -d0), gains,
                   kernel=kb.SmcEquivalent(J, Jl, k, inv_phi))


def _hinf_static(cp_: ControllerParams, lam: float) -> _Branch:
    """The paper's static gain K times e, -theta, S or e_dot (``controller.K_multiplies``)."""
    K = float(cp_.K_hinf)
    which = cp_.K_multiplies
    c_K, c_mK = _const(K), _const(-K)

    def tau_inf(thm, e, ed, S, ref, dh, z):
        if which == "e":
            return c_K * e, z
        if which == "-theta":
            return c_mK * thm, z
        if which == "S":
            return c_K * S, z
        return c_K * ed, z

    lin = _static(*{"e": (-K, 0.0), "-theta": (-K, 0.0), "S": (-K * lam, -K),
                    "e_dot": (0.0, -K)}[which])
    return _Branch(tau_inf, lin, {"K": K}, kernel=kb.HinfStatic(K, which))


def _hinf_synthesised(study: Study, rd: Reading, d0: float, d1: float, h: float) -> _Branch:
    """The synthesised controller (:mod:`design.hinf`): v_dot = k_e e + k_ed e_dot + k_v v, held
    over a sample (exact discretisation at period ``h``); tau_inf = [J_hat theta_d_ddot - d_hat]
    + hinf_scale v."""
    design = hinf_design(study, rd, d1)
    if not design.certified:
        raise RuntimeError(f"H-infinity synthesis not certified: status {design.status!r}, "
                           f"max LMI eigenvalue {design.max_lmi_eig:.3g}")
    J = float(study.plant.J_rigid)
    ke, ked, kv = (float(v) for v in design.K)
    ad = math.exp(kv * h)
    bd = math.expm1(kv * h) / kv
    scale = float(rd.hinf_scale)
    ff = rd.hinf_feedforward
    c_ke, c_ked, c_ad, c_bd, c_scale, c_J = (_const(v) for v in (ke, ked, ad, bd, scale, J))

    def tau_inf(thm, e, ed, S, ref, dh, z):
        v = z[:, 0]
        u = c_ke * e
        u += c_ked * ed
        u *= c_bd
        z_next = c_ad * v
        z_next += u  # ad v + bd (k_e e + k_ed e_dot)
        out = c_scale * v
        if ff:
            out += c_J * ref.r_ddot - dh
        return out, z_next[:, None]

    lin = LinearController(np.array([[kv]]), np.array([[-ke, -ked]]), np.array([[scale]]),
                           np.array([[0.0, -d1 if ff else 0.0]]), -d0 if ff else 0.0)
    gains = dict(k_e=ke, k_ed=ked, k_v=kv, hinf_scale=scale, gamma=design.gamma,
                 gamma_vertex_lo=design.vertex_gamma[0], gamma_vertex_hi=design.vertex_gamma[1],
                 hinf_kp=design.kp, hinf_kd=design.kd)
    return _Branch(tau_inf, lin, gains, n_states=1, design=design,
                   kernel=kb.HinfSynthesised(ke, ked, ad, bd, scale, J, ff))


def _smc_step(s: _Branch, est: FuzzyEstimator | None) -> Callable:
    """tau = tau_s."""
    tau_s = s.torque

    def step(thm, tdm, ref, z):
        dh = est(tdm) if est is not None else None
        return tau_s(thm, tdm, ref, dh)[0], z
    return step


def _hinf_step(i: _Branch, est: FuzzyEstimator | None, rd: Reading, lam: float) -> Callable:
    """tau = tau_inf."""
    tau_inf, c_lam = i.torque, _const(lam)

    def step(thm, tdm, ref, z):
        e, ed, S = _surface(thm, tdm, ref, c_lam)
        dh = est(tdm) if (est is not None and rd.hinf_feedforward) else None
        return tau_inf(thm, e, ed, S, ref, dh, z)
    return step


def _hybrid(study: Study, rd: Reading, s: _Branch, i: _Branch, est: FuzzyEstimator, d0: float,
            lam: float) -> tuple[Callable, LinearController, NeuroFuzzyWeights, dict[str, float], tuple]:
    """tau = k_s tau_s + k_i tau_inf (eq. 20), (k_s, k_i) = weights(theta_dot_m, d_hat) (eq. 21-22):
    the step, its linearisation (the weights' value and slope at the origin), the weights, their
    constants and the kernel blocks."""
    wts = paper_weights(replace(study.weighting, normalise=rd.normalise_weights), study.fuzzy)
    tau_s, tau_inf = s.torque, i.torque
    fused = FusedFuzzy.build(est, wts)
    branches = (kb.Surface(lam), s.kernel, i.kernel)
    if fused is not None:
        kernel = (kb.FusedWeights(fused),) + branches + (kb.Hybrid(),)

        def step(thm, tdm, ref, z):
            dh, ks, ki = fused(tdm)
            ts, e, ed, S = tau_s(thm, tdm, ref, dh)
            ti, z_next = tau_inf(thm, e, ed, S, ref, dh, z)
            ts *= ks
            ts += ki * ti  # k_s tau_s + k_i tau_inf (eq. 20)
            return ts, z_next
    else:
        kernel = (kb.Estimate(est),) + branches + (kb.Weights(wts), kb.Hybrid())

        def step(thm, tdm, ref, z):
            dh = est(tdm)
            ts, e, ed, S = tau_s(thm, tdm, ref, dh)
            ti, z_next = tau_inf(thm, e, ed, S, ref, dh, z)
            ks, ki = wts(tdm, dh)
            return ks * ts + ki * ti, z_next

    ks0, ki0 = (float(v) for v in wts(0.0, d0))
    dks = _slope(lambda x: wts(x, est(x))[0])
    dki = _slope(lambda x: wts(x, est(x))[1])
    lin_s, lin_inf = s.linear, i.linear
    Dk = ks0 * lin_s.Dk + ki0 * lin_inf.Dk
    Dk = Dk + np.array([[0.0, lin_s.tau0 * dks + lin_inf.tau0 * dki]])
    lin = LinearController(lin_inf.Ak, lin_inf.Bk, ki0 * lin_inf.Ck, Dk,
                           ks0 * lin_s.tau0 + ki0 * lin_inf.tau0)
    return step, lin, wts, dict(k_s0=ks0, k_i0=ki0, dk_s0=dks, dk_i0=dki), kernel


def make_controller(study: Study, reading: str | Reading, kind: str, **overrides: Any) -> Controller:
    """Build the controller ``kind`` of the named ``reading`` for ``study``.

    Parameters
    ----------
    study : Study
        Uses plant (J_hat), disturbance (alpha interval, eq. 17), fuzzy,
        weighting, controller and simulation (sample rate, derivative filter).
    reading : {"paper", "corrected"} or Reading
        A named reading, or a :class:`~design.readings.Reading` (e.g. a modified copy
        of one, as the optimised design of :mod:`design.tune` uses).
    kind : {"smc", "hinf", "hybrid"}
    **overrides
        Fields of :class:`~design.params.ControllerParams` (e.g. ``K_hinf=2.0``,
        ``K_multiplies="S"``) or of :class:`~design.readings.Reading` (e.g.
        ``hinf_scale=9.09``, ``normalise_weights=True``).

    Returns
    -------
    Controller

    Raises
    ------
    ValueError
        For an unknown reading, kind or override (the message names it), an
        invalid override value, or a ControllerParams override the reading does
        not use (e.g. ``K_hinf`` under ``corrected``, whose gain is synthesised).
    RuntimeError
        If the optimal estimator or the H-infinity synthesis fails.

    Examples
    --------
    >>> from design.params import Study
    >>> c = make_controller(Study(), "paper", "smc")
    >>> c.name, c.n_states, round(c.kd, 6)  # eq. 16 in its linear zone: kd = 1 - k / phi
    ('paper/smc', 0, 0.6)
    """
    if not isinstance(study, Study):
        raise TypeError(f"study must be a Study, got {type(study).__name__}")
    if not (isinstance(reading, Reading) or reading in READINGS):
        _resolve(reading, {}, study)  # raises the documented ValueError
    if kind not in KINDS:
        raise ValueError(f"unknown controller kind {kind!r}; known: {', '.join(map(repr, KINDS))}")
    rd, cp_ = _resolve(reading, overrides, study)
    h = 1.0 / study.simulation.sample_rate_hz
    lam = float(cp_.lam)
    gains: dict[str, float] = {"lam": lam}
    est = _estimator(study, rd, kind)  # eq. 11
    d0 = float(est(0.0)) if est is not None else 0.0
    d1 = _slope(est) if est is not None else 0.0
    if est is not None:
        gains.update(d_hat0=d0, d_hat_slope0=d1)
    s = i = None
    if kind != "hinf":
        s = _smc_printed(cp_, lam) if rd.smc_law == "printed" else \
            _smc_equivalent(study, rd, cp_, lam, est, d0, d1)
        gains.update(s.gains)
    if kind != "smc":
        i = _hinf_static(cp_, lam) if rd.hinf == "static" else _hinf_synthesised(study, rd, d0, d1, h)
        gains.update(i.gains)
    step, lin, wts, wgains, kernel = _law(study, rd, kind, s, i, est, d0, lam)
    gains.update(wgains)
    n_states = i.n_states if i is not None else 0
    if n_states != lin.n_states:  # pragma: no cover - internal consistency
        raise AssertionError("controller state count and linearisation disagree")
    dc = lin.dc_gain()
    return Controller(
        reading=rd, kind=kind, params=cp_, n_states=n_states, kp=float(-dc[0]), kd=float(-dc[1]),
        linear=lin, derivative_tau=float(study.simulation.derivative_tau), sample_period=h,
        gains=MappingProxyType(dict(gains)), hinf=i.design if i is not None else None, estimator=est,
        weights=wts, _step=step, _kernel=kernel,
    )


def _law(study: Study, rd: Reading, kind: str, s, i, est, d0: float, lam: float) -> tuple:
    """(step, linearisation, weights, their gains, kernel blocks) of ``kind`` from its branches:
    the sliding mode ``s`` alone, the H-infinity branch ``i`` alone, or their blend (eq. 19)."""
    if kind == "smc":
        kernel = ((kb.Estimate(est),) if est is not None else ()) + (kb.Surface(lam), s.kernel,
                                                                      kb.Copy("tau_s"))
        return _smc_step(s, est), s.linear, None, {}, kernel
    if kind == "hinf":
        kernel = (kb.Surface(lam),) + ((kb.Estimate(est),) if est is not None and rd.hinf_feedforward
                                       else ()) + (i.kernel, kb.Copy("tau_inf"))
        return _hinf_step(i, est, rd, lam), i.linear, None, {}, kernel
    return _hybrid(study, rd, s, i, est, d0, lam)


# --------------------------------------------------------------------------- linear closed loop
#: Extra output of :func:`closed_loop_linear` with ``residual_port=True``.
RESIDUAL_OUTPUT = "y_r"


def closed_loop_linear(model: FlexibleLink, controller: Controller, alpha: float, *,
                       residual_port: bool = False, noise_input: bool = False) -> control.StateSpace:
    """Continuous-time closed loop linearised about theta = theta_d = 0, theta_dot = 0.

    Plant ``model.linearise(alpha)`` (eq. 18), the derivative filter
    ``theta_dot_m = s / (tau_f s + 1) theta`` with tau_f =
    ``controller.derivative_tau`` (tau_f = 0: theta_dot_m = theta_dot), and
    the controller's :class:`LinearController`. ZOH and sampling are ignored,
    and so is the constant torque a + b + tau0 (it shifts the equilibrium; for
    the ``paper`` reading that shift can leave the linear zone of sat).

    Parameters
    ----------
    model : FlexibleLink
    controller : Controller
    alpha : float
        In the model's alpha range [s/rad].
    residual_port : bool
        Add the port through which the link's omitted modes act (the
        truncation certificate, :mod:`verify.certify.truncation`): an input ``v`` [rad/s],
        the hub velocity of the omitted modes, added to the hub rate (so the
        first state becomes the *total* hub angle theta_N + theta_R and the
        sensor, the derivative filter and the linearised disturbance see the total
        rate), and an output ``y_r = -(tau + w + (c - b alpha) theta_dot)`` [N m],
        minus the total hub torque that drives the omitted modes. The omitted
        modes close the port as ``v = R(s) (-y_r)`` with R the residual's hub
        mobility.
    noise_input : bool
        Add an input ``n`` [rad]: noise added to the measured angle (and so to what
        the derivative filter differentiates; with tau_f > 0 a filter state for the
        noise path is appended, since s/(tau_f s + 1) n = (n - n/(tau_f s + 1)) / tau_f).
        Refused with tau_f = 0 unless the controller ignores theta_dot_m (the ideal
        derivative of noise is not a proper system).

    Returns
    -------
    control.StateSpace
        Input ``w`` (hub torque entering like tau) [N m] (and ``v``); outputs
        :data:`CL_OUTPUTS` (e = theta_d - theta = -theta [rad], tau [N m]
        (controller output, without w), theta [rad], theta_dot [rad/s], tip
        deflection [m]) (and ``y_r``). The matrices are affine in alpha (see
        :func:`closed_loop_affine`); with the residual port B, C, D are too.
    """
    A, B, C, D = _closed_loop_matrices(model, controller, alpha, residual_port=residual_port,
                                       noise_input=noise_input)
    n_p = model.n_states
    names = [f"x{i}" for i in range(n_p)]
    if controller.derivative_tau > 0:
        names.append("theta_dot_m")
    names += [f"ctrl{i}" for i in range(controller.linear.n_states)]
    if noise_input and controller.derivative_tau > 0:
        names.append("noise_lowpass")
    inputs = ["w", "v"] if residual_port else ["w"]
    if noise_input:
        inputs.append("n")
    outputs = list(CL_OUTPUTS) + ([RESIDUAL_OUTPUT] if residual_port else [])
    return control.ss(A, B, C, D, inputs=inputs, outputs=outputs, states=names,
                      name=f"cl_{controller.name}")


def closed_loop_state_matrix(model: FlexibleLink, controller: Controller, alpha: float) -> np.ndarray:
    """``closed_loop_linear(model, controller, alpha).A`` without building the state-space object
    (for scans that need only the eigenvalues, thousands of times)."""
    return _closed_loop_matrices(model, controller, alpha)[0]


def closed_loop_affine(model: FlexibleLink, controller: Controller) -> tuple[np.ndarray, np.ndarray]:
    """``(A0, A1)`` with closed-loop state matrix ``A(alpha) = A0 + alpha A1``."""
    lo, hi = model.disturbance.alpha_min, model.disturbance.alpha_max
    return coefficients(_closed_loop_matrices(model, controller, lo)[0],
                        _closed_loop_matrices(model, controller, hi)[0], lo, hi)


def _closed_loop_matrices(model: FlexibleLink, controller: Controller, alpha: float, *,
                          residual_port: bool = False, noise_input: bool = False
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    alpha = model.disturbance.check_alpha(alpha)
    lin = controller.linear
    Ap, G, Cp = model.A(alpha), model.G, model.C
    n_p, nk = model.n_states, lin.n_states
    tau_f = controller.derivative_tau
    nf = 1 if tau_f > 0 else 0
    n = n_p + nf + nk
    # measured y = [theta_m, theta_dot_m] as rows over the full state, and over the
    # residual input v (the omitted modes' hub rate adds to the measured rate when
    # there is no filter state)
    My = np.zeros((2, n))
    My[0, :n_p] = Cp[0]
    My_v = np.zeros(2)
    if nf:
        My[1, n_p] = 1.0
    else:
        My[1, :n_p] = Cp[1]
        My_v[1] = 1.0
    T = lin.Dk @ My  # tau row (1, n)
    T[0, n_p + nf:] += lin.Ck[0]
    T_v = float(lin.Dk[0] @ My_v)
    A = np.zeros((n, n))
    A[:n_p, :n_p] = Ap
    A[:n_p] += np.outer(G, T[0])
    if nf:
        A[n_p, :n_p] = Cp[1] / tau_f
        A[n_p, n_p] = -1.0 / tau_f
    if nk:
        A[n_p + nf:, n_p + nf:] += lin.Ak
        A[n_p + nf:] += lin.Bk @ My
    m_in = 2 if residual_port else 1
    B = np.zeros((n, m_in))
    B[:n_p, 0] = G
    p_out = len(CL_OUTPUTS) + (1 if residual_port else 0)
    C = np.zeros((p_out, n))
    D = np.zeros((p_out, m_in))
    C[0, :n_p] = -Cp[0]
    C[1] = T[0]
    C[2, :n_p] = Cp[0]
    C[3, :n_p] = Cp[1]
    C[4, :n_p] = Cp[2]
    if residual_port:
        k_lin = model.damping_coefficient(alpha)  # c - b alpha, on the total hub rate
        B[0, 1] = 1.0  # d(theta_N + theta_R)/dt = theta_dot_N + v
        B[:n_p, 1] += G * (k_lin + T_v)
        if nf:
            B[n_p, 1] = 1.0 / tau_f
        if nk:
            B[n_p + nf:, 1] = lin.Bk @ My_v
        D[1, 1] = T_v
        D[3, 1] = 1.0  # total hub rate
        C[5] = -T[0]
        C[5, :n_p] -= k_lin * Cp[1]
        D[5, 0] = -1.0
        D[5, 1] = -(T_v + k_lin)
    if noise_input:
        A, B, C, D = _add_noise_input(A, B, C, D, lin, G, n_p, nf, nk, tau_f)
    return A, B, C, D


def _add_noise_input(A, B, C, D, lin: LinearController, G: np.ndarray, n_p: int, nf: int, nk: int,
                     tau_f: float):
    """Append the measured-angle noise input n (and its filter state when tau_f > 0)."""
    # y = [theta_m, theta_dot_m] gains: theta_m += n; theta_dot_m += (n - xi) / tau_f
    if nf == 0 and np.any(lin.Dk[0, 1]) or (nf == 0 and nk and np.any(lin.Bk[:, 1])):
        raise ValueError("noise on theta with tau_f = 0: the controller differentiates it ideally "
                         "(not a proper system); use a derivative filter or a rate observer")
    n = A.shape[0]
    extra = nf  # the noise low-pass xi, only with a filter
    A2 = np.zeros((n + extra, n + extra))
    A2[:n, :n] = A
    B2 = np.zeros((n + extra, B.shape[1] + 1))
    B2[:n, :B.shape[1]] = B
    C2 = np.zeros((C.shape[0], n + extra))
    C2[:, :n] = C
    D2 = np.zeros((D.shape[0], D.shape[1] + 1))
    D2[:, :D.shape[1]] = D
    j = B.shape[1]
    # rows of y over the new input and the new state
    y_n = np.array([1.0, 1.0 / tau_f if nf else 0.0])
    y_xi = np.array([0.0, -1.0 / tau_f if nf else 0.0])
    if nf:
        A2[n, n] = -1.0 / tau_f
        B2[n, j] = 1.0 / tau_f
    tau_n = float(lin.Dk[0] @ y_n)
    tau_xi = float(lin.Dk[0] @ y_xi)
    # the theta_dot_m filter state x_f integrates theta_dot only; the noise path is separate,
    # so the controller sees x_f + (n - xi) / tau_f
    B2[:n_p, j] += G * tau_n
    if nf:
        A2[:n_p, n] += G * tau_xi
    if nk:
        c0 = n_p + nf
        B2[c0:c0 + nk, j] += lin.Bk @ y_n
        if nf:
            A2[c0:c0 + nk, n] += lin.Bk @ y_xi
    # outputs: tau (row 1) sees it too
    D2[1, j] += tau_n
    if nf:
        C2[1, n] += tau_xi
    if C.shape[0] > len(CL_OUTPUTS):  # y_r = -(tau + ...)
        D2[5, j] -= tau_n
        if nf:
            C2[5, n] -= tau_xi
    return A2, B2, C2, D2
