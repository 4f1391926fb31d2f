"""The design that learns alpha: an LTI feedback plus the feedforward d(theta_d'; alpha_hat) with
alpha_hat from an extended Kalman filter (issue 18).

The paper gives d's form (eq. 4, 28) up to one constant, alpha. So the controller estimates
alpha online and cancels ``d(theta_d'; alpha_hat)`` along the reference; the feedback is an
LTI controller (:mod:`design.families`) that is never scheduled.

Estimator
    An extended Kalman filter on the rigid link, states ``s = [theta, omega, alpha]``,
    ``J theta'' = tau + d(omega; alpha)``, input the commanded torque ``tau_k`` (held over the
    period; Euler step) -- with a model-inverse feedforward, the torque the rigid feedforward
    ``J r'' - d(r'; alpha_hat)`` would have commanded instead: the inverse's extra torque moves
    the beam, which the rigid model does not have, and read as the hub's it would be taken for
    d's (measured: with the start-up of :mod:`design.startup`, alpha_hat ran to the interval's
    end within 2 s at every alpha) -- measurement ``theta_m``. Noise model from what the study states: the
    angle noise of power P has the white-equivalent variance ``P / h`` per sample; the torque
    noise of power P and the unmodelled dynamics (flexible modes, linearisation) enter as a
    white hub torque of intensity ``P + model_power`` (per-step variance ``(P + model_power)
    h / J^2`` on omega); alpha is a random walk of intensity ``alpha_drift`` [1/s] (per-step
    variance ``alpha_drift h``; 0 would let its covariance collapse). The filter starts at
    rest with alpha_hat the interval's midpoint and the variance of the uniform distribution
    on the interval.
Projection
    After every update alpha_hat is projected onto [alpha_min, alpha_max]; a non-finite
    estimate (an overflow) resets the filter to its prior. Both are counted
    (:func:`ekf_history`).
Excitation
    The information about alpha is d's sensitivity ``-b omega exp(-alpha omega)``: nothing
    when the hub rests. A reference at rest leaves alpha_hat at its prior; on the square pulse
    only the edges (where the hub swings) teach it, and between them it holds its value -- where
    the feedforward needs no alpha anyway (d(0; alpha) = a + b for every alpha).

Stability argument
    alpha_hat enters only ``tau_ff = J theta_d'' - d(theta_d'; alpha_hat)``, and alpha_hat is
    always in the interval, so |tau_ff - tau_ff(alpha)| <= max over the interval of
    |d(theta_d'; .) - d(theta_d'; alpha)|: the estimator adds a bounded torque, whatever it
    does. The feedback loop is exactly the LTI loop of ``feedback`` on the plant, whose
    certificates (for every alpha in the interval) are those of :attr:`AdaptiveController.linear`.
    The loop from the estimator back to the feedforward is not certified beyond that bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from design.lti import LTIController
from design.params import DisturbanceParams
from design.startup import StartUp
from design.tracking import (
    FeedbackDesign,
    _checked_inverse,
    _checked_startup,
    _filter_blocks,
    _n_filter,
    _n_start,
    _start_blocks,
    _started,
)

__all__ = ["EKFParams", "AdaptiveController", "ekf_history", "estimator_torque_offset", "EKF_STATES",
           "ekf_params", "learning_torque"]

#: EKF states appended to the feedback's: theta, omega, alpha, P11, P12, P13, P22, P23, P33.
EKF_STATES = 9


@dataclass(frozen=True)
class EKFParams:
    """The alpha estimator.

    Attributes
    ----------
    J : float
        Inertia of its rigid model [kg m^2].
    h : float
        Sample period [s].
    angle_power, torque_power : float
        Powers of the angle and torque noise the study states [rad^2 s, N^2 m^2 s].
    model_power : float
        Intensity of the hub torque standing for the unmodelled dynamics [N^2 m^2 s].
    alpha_drift : float
        Random-walk intensity of alpha [(s/rad)^2 / s].
    """

    J: float
    h: float
    angle_power: float
    torque_power: float
    model_power: float = 1e-3
    alpha_drift: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("J", "h", "angle_power"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"adaptive.{name} must be > 0 and finite, got {v!r}")
        for name in ("torque_power", "model_power", "alpha_drift"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"adaptive.{name} must be >= 0 and finite, got {v!r}")


def ekf_params(study) -> EKFParams:
    """The estimator of the study's adaptive designs (a :class:`design.params.Study`): its rigid
    inertia and sample period, the noise powers it states and ``design.adaptive``'s model noise."""
    sim = study.simulation
    ad = study.design.adaptive
    return EKFParams(float(study.plant.J_rigid), 1.0 / float(sim.sample_rate_hz), sim.power_of("theta"),
                     sim.power_of("torque"), ad.model_power, ad.alpha_drift)


def _prior(dist: DisturbanceParams) -> tuple[float, float]:
    lo, hi = dist.alpha_min, dist.alpha_max
    return 0.5 * (lo + hi), (hi - lo) ** 2 / 12.0


def _ekf_step(s: np.ndarray, tau: np.ndarray, theta_m: np.ndarray, p: EKFParams,
              dist: DisturbanceParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample: update with theta_m, project, then predict with the held torque tau.

    ``s`` (nb, 9) is [theta, omega, alpha, P11, P12, P13, P22, P23, P33] before the update.
    Returns (the new state, projected (bool), reset (bool)).
    """
    th, om, al = s[:, 0], s[:, 1], s[:, 2]
    P11, P12, P13, P22, P23, P33 = (s[:, i] for i in range(3, 9))
    # measurement update, H = [1, 0, 0]
    R = p.angle_power / p.h
    Sg = P11 + R
    k1, k2, k3 = P11 / Sg, P12 / Sg, P13 / Sg
    y = theta_m - th
    th = th + k1 * y
    om = om + k2 * y
    al = al + k3 * y
    P11, P12, P13, P22, P23, P33 = (P11 - k1 * P11, P12 - k1 * P12, P13 - k1 * P13,
                                    P22 - k2 * P12, P23 - k2 * P13, P33 - k3 * P13)
    bad = ~(np.isfinite(al) & np.isfinite(th) & np.isfinite(om))
    lo, hi = dist.alpha_min, dist.alpha_max
    proj = (al < lo) | (al > hi)
    al = np.clip(al, lo, hi)
    # prediction: J omega' = tau + d(omega; alpha), Euler over h
    h, J = p.h, p.J
    e = np.exp(-al * om)
    d = dist.a + dist.b * e + dist.c * om
    d_om = dist.c - dist.b * al * e
    d_al = -dist.b * om * e
    f22 = 1.0 + h * d_om / J
    f23 = h * d_al / J
    th_n = th + h * om
    om_n = om + h * (tau + d) / J
    q22 = (p.torque_power + p.model_power) * h / J**2
    q33 = p.alpha_drift * h
    # P <- F P F' + Q with F = [[1, h, 0], [0, f22, f23], [0, 0, 1]]
    a11 = P11 + 2 * h * P12 + h * h * P22
    a12 = f22 * (P12 + h * P22) + f23 * (P13 + h * P23)
    a13 = P13 + h * P23
    a22 = f22 * f22 * P22 + 2 * f22 * f23 * P23 + f23 * f23 * P33 + q22
    a23 = f22 * P23 + f23 * P33
    a33 = P33 + q33
    out = np.stack([th_n, om_n, al, a11, a12, a13, a22, a23, a33], axis=1)
    bad |= ~np.all(np.isfinite(out), axis=1)
    if bad.any():
        out[bad] = _initial(int(bad.sum()), dist)
    return out, proj, bad


def _initial(nb: int, dist: DisturbanceParams) -> np.ndarray:
    a0, v0 = _prior(dist)
    s = np.zeros((nb, EKF_STATES))
    s[:, 2] = a0
    s[:, 3] = 1e-6  # the hub starts at rest, known
    s[:, 6] = 1e-6
    s[:, 8] = v0
    return s


class AdaptiveController(FeedbackDesign):
    """``feedback`` plus the feedforward with the EKF's alpha_hat: a :class:`design.simulate.Policy`.

    State per run: the feedback's states, the :data:`EKF_STATES` of the estimator, then the inverse
    feedforward's filter (if any).

    Parameters
    ----------
    feedback : LTIController
    J_ff : float
        Inertia of the feedforward [kg m^2].
    disturbance : DisturbanceParams
    ekf : EKFParams
    name : str
    inverse : design.inverse.InverseFeedforward, optional
        The model-inverse filter on theta_d'' (direct term ``J_ff``;
        :class:`design.tracking.TrackingController`); its states follow the estimator's.
    """

    estimator = None
    weights = None
    hinf = None

    def __init__(self, feedback: LTIController, J_ff: float, disturbance: DisturbanceParams,
                 ekf: EKFParams, *, name: str, kind: str = "adaptive", gains: dict | None = None,
                 inverse=None, startup: StartUp | None = None) -> None:
        if not isinstance(feedback, LTIController):
            raise TypeError(f"feedback must be an LTIController, got {type(feedback).__name__}")
        if not math.isclose(ekf.h, feedback.sample_period, rel_tol=1e-12):
            raise ValueError(f"the estimator's h = {ekf.h!r} s differs from the feedback's sample period "
                             f"{feedback.sample_period!r} s")
        self.feedback = feedback
        self.J_ff = float(J_ff)
        self.disturbance = disturbance
        self.ekf = ekf
        self.label = str(name)
        self.kind = str(kind)
        self.feedforward = "estimated"
        self.gains = dict(gains or {})
        self.gains.setdefault("J_ff", self.J_ff)
        self.inverse = _checked_inverse(inverse, feedback, self.J_ff)
        self.startup = _checked_startup(startup, feedback)

    @property
    def n_states(self) -> int:
        return _n_start(self.startup) + self.feedback.n_states + EKF_STATES + _n_filter(self.inverse)

    def initial_state(self, nb: int) -> np.ndarray:
        z = np.zeros((int(nb), self.n_states))
        nf = _n_start(self.startup) + self.feedback.n_states
        z[:, nf - self.feedback.n_states:nf] = self.feedback.initial_state(int(nb))
        z[:, nf:nf + EKF_STATES] = _initial(int(nb), self.disturbance)
        return z

    def torque_feedforward(self, ref: Any, alpha_hat: np.ndarray) -> np.ndarray:
        """J theta_d'' - d(theta_d'; alpha_hat) [N m], (nb,) (without the inverse's filter)."""
        return self.J_ff * ref.r_ddot - self.disturbance.torque(ref.r_dot, alpha_hat)

    def kernel_blocks(self) -> tuple:
        """The same law as blocks of the compiled simulator (:mod:`design.kernels.blocks`): the
        feedback, alpha_hat after the update, the feedforward with it, then the estimator's step."""
        from design.kernels import blocks as kb

        ekf = kb.Ekf(self.ekf, self.disturbance)
        rigid = ()
        if _n_filter(self.inverse):  # the estimator's torque: the rigid feedforward's (class docstring)
            rigid = (kb.Feedforward(self.ekf.J, self.disturbance, alpha_from="alpha_hat", output="tau_s"),
                     kb.Add("u", "tau_s", output="tau_s"))
        return _start_blocks(self.startup) + self.feedback.kernel_blocks(output="u") + (
            kb.EkfUpdate(ekf), *rigid, kb.Feedforward(self.J_ff, self.disturbance, alpha_from="alpha_hat"),
            *_filter_blocks(self.inverse), kb.Add("u", "ff"), kb.EkfStep(ekf, torque="tau_s" if rigid else "tau"))

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: Any,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ref, zs, z = _started(self.startup, ref, z)
        nf = self.feedback.n_states
        ne = nf + EKF_STATES
        s = z[:, nf:ne]
        # alpha_hat of this sample: after the update with theta_m (the filter's own step)
        tau_fb, zf = self.feedback(t, theta_m, theta_dot_m, ref, z[:, :nf])
        s_upd = _update_only(s, theta_m, self.ekf, self.disturbance)
        ff = self.torque_feedforward(ref, s_upd[:, 2])
        parts = [zf] if zs is None else [zs, zf]
        tau_rigid = None
        if _n_filter(self.inverse):
            tau_rigid = tau_fb + (self.ekf.J * ref.r_ddot - self.disturbance.torque(ref.r_dot, s_upd[:, 2]))
            ff, w = self.inverse.step(z[:, ne:], ff, ref.r_ddot)
        tau = tau_fb + ff
        s_next, _, _ = _ekf_step(s, tau if tau_rigid is None else tau_rigid, theta_m, self.ekf, self.disturbance)
        parts.append(s_next)
        if _n_filter(self.inverse):
            parts.append(w)
        return tau, np.concatenate(parts, axis=1)

    def __repr__(self) -> str:
        return f"AdaptiveController({self.label!r}, {self.feedback!r})"


def _update_only(s: np.ndarray, theta_m: np.ndarray, p: EKFParams, dist: DisturbanceParams) -> np.ndarray:
    """The state after the measurement update and projection (what the feedforward uses)."""
    P11, P13 = s[:, 3], s[:, 5]
    Sg = P11 + p.angle_power / p.h
    al = s[:, 2] + (P13 / Sg) * (theta_m - s[:, 0])
    out = s.copy()
    out[:, 2] = np.clip(np.where(np.isfinite(al), al, _prior(dist)[0]), dist.alpha_min, dist.alpha_max)
    return out


def estimator_torque_offset(ctrl: AdaptiveController, reference: str, nt: int, fs: float) -> np.ndarray:
    """(nt,) what the commanded torque has beyond the estimator's input: the model inverse's
    feedforward on the tracked r'' minus the rigid ``J r''`` [N m] (0 without the inverse). A
    function of the reference alone (the d terms are the same in both)."""
    if _n_filter(ctrl.inverse) == 0:
        return np.zeros(int(nt))
    from design.simulate import reference as ref_of

    t = np.arange(int(nt)) / float(fs)
    ref = ref_of(reference, t)
    rdd = np.asarray(ref.r_ddot, float)
    if ctrl.startup is not None:
        rdd = rdd - ctrl.startup.offsets(ref.r, ref.r_dot)[2]
    return ctrl.inverse.run(rdd) - ctrl.ekf.J * rdd


def ekf_history(ctrl: AdaptiveController, theta_m: np.ndarray, tau_cmd: np.ndarray,
                reference=None, fs: float | None = None) -> dict:
    """Re-run the estimator of ``ctrl`` on recorded signals (every sample).

    Parameters
    ----------
    theta_m, tau_cmd : ndarray, (nb, nt)
        The measured angle and the commanded torque (without torque noise) of recorded runs.
    reference : str or sequence of str, optional
        The runs' reference (a name of :data:`design.simulate.REFERENCES`, or one per run), and
        ``fs`` [Hz] their sample rate: needed when ``ctrl`` has a model-inverse feedforward, whose
        flexible part the estimator's rigid model does not see
        (:func:`estimator_torque_offset`; to rounding, the estimator's input in the run).

    Returns
    -------
    dict
        ``alpha_hat`` (nb, nt) after each update, ``sigma`` (nb, nt) its standard deviation,
        ``projected`` and ``reset`` (nb,) counts of samples.
    """
    nb, nt = theta_m.shape
    if _n_filter(ctrl.inverse):
        if reference is None or fs is None:
            raise ValueError("ekf_history: a controller with a model-inverse feedforward needs the runs' "
                             "reference and fs (the estimator's input is the rigid feedforward's torque)")
        names = [reference] * nb if isinstance(reference, str) else list(reference)
        if len(names) != nb:
            raise ValueError(f"ekf_history: {len(names)} references for {nb} runs")
        offsets = {n: estimator_torque_offset(ctrl, n, nt, fs) for n in dict.fromkeys(names)}
        tau_cmd = tau_cmd - np.stack([offsets[n] for n in names])
    return _replay(ctrl.ekf, ctrl.disturbance, theta_m, tau_cmd)


def _replay(ekf: EKFParams, dist: DisturbanceParams, theta_m: np.ndarray, tau: np.ndarray) -> dict:
    """The estimator from its prior on the (nb, nt) signals: :func:`ekf_history`'s dict."""
    nb, nt = theta_m.shape
    s = _initial(nb, dist)
    ah = np.empty((nb, nt))
    sig = np.empty((nb, nt))
    n_proj = np.zeros(nb, dtype=np.int64)
    n_reset = np.zeros(nb, dtype=np.int64)
    for k in range(nt):
        u = _update_only(s, theta_m[:, k], ekf, dist)
        ah[:, k] = u[:, 2]
        s, proj, bad = _ekf_step(s, tau[:, k], theta_m[:, k], ekf, dist)
        sig[:, k] = np.sqrt(np.maximum(s[:, 8], 0.0))
        n_proj += proj
        n_reset += bad
    return {"alpha_hat": ah, "sigma": sig, "projected": n_proj, "reset": n_reset}


def learning_torque(ekf: EKFParams, dist: DisturbanceParams, alphas, references, startup: StartUp,
                    n: int) -> np.ndarray:
    """The feedforward's torque error while the estimator learns alpha [N m], (len(alphas),
    len(references), n): ``d(r'_k; alpha) - d(r'_k; alpha_hat_k)`` on samples 0..n-1, for the
    design model (:mod:`design.sampled_loop`: an exogenous torque on the loop whose feedforward
    knows alpha).

    alpha_hat_k is the estimator of :class:`AdaptiveController` started from its prior and run on
    the start-up's trajectory r (:mod:`design.startup`, its jumps' blend included) of each reference (names of
    :data:`design.simulate.REFERENCES`) as if the hub followed it exactly: measured angle r_k, and
    as its torque input the one a rigid hub on r takes, ``J r''_k - d(r'_k; alpha)`` (in the loop it
    is the rigid feedforward's torque plus the feedback's, which is that when the hub follows r).
    The assumption is the start-up's: without one the hub does not start on its reference, and
    this model of the learning does not apply (measured: from rest it moved the model's sine
    metric away from the simulation's). Where the reference rests, d(0; .) is the same for every
    alpha and the error is 0.
    """
    from design.simulate import reference

    if not math.isclose(ekf.h, startup.h, rel_tol=1e-12):
        raise ValueError(f"the estimator's h = {ekf.h!r} s differs from the start-up's {startup.h!r} s")
    a = np.asarray(alphas, dtype=float).ravel()
    names = list(references)
    t = np.arange(int(n)) * ekf.h
    r, rd, rdd = [], [], []
    for name in names:
        ref = reference(name, t)
        d0, d1, d2 = startup.offsets(ref.r, ref.r_dot)
        r.append(np.asarray(ref.r, float) - d0)
        rd.append(np.asarray(ref.r_dot, float) - d1)
        rdd.append(np.asarray(ref.r_ddot, float) - d2)
    # one run per (alpha, reference), alpha-major
    al = np.repeat(a, len(names))
    R, RD, RDD = (np.tile(np.stack(x), (a.size, 1)) for x in (r, rd, rdd))
    tau = ekf.J * RDD - dist.torque(RD, al[:, None])
    ah = _replay(ekf, dist, R, tau)["alpha_hat"]
    err = dist.torque(RD, al[:, None]) - dist.torque(RD, ah)
    return err.reshape(a.size, len(names), -1)

