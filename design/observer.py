"""A rate observer in front of a controller: theta and theta_dot estimated from the noisy angle.

The paper differentiates the measured angle (eq. 12); a filtered derivative of
"white noise with the power of 0.001" held over 0.1 s (the study's reading of
Section V) has a rate noise of about 1 rad/s rms even at tau_f = 50 ms, which
is what makes the sliding surface, the fuzzy estimator and the weights jump.
An observer uses the model instead: on the rigid link ``J_hat theta_ddot =
tau + d_hat(theta_dot)`` it propagates the applied torque and corrects with the
angle only,

    theta_hat' = omega_hat + l1 (theta_m - theta_hat),
    omega_hat' = (tau + d_hat(omega_hat)) / J_hat + l2 (theta_m - theta_hat),

with the error poles at the observer bandwidth ``omega_o`` (``l1 = 2 z omega_o``,
``l2 = omega_o^2``), so the rate noise rolls off as 1/omega above it. The
controller behind it (:class:`design.controllers.Controller`) is called with
``(theta_hat, omega_hat)`` in place of ``(theta_m, theta_dot_m)``.

Discretisation: the observer's linear part is integrated exactly over each
sample period with its inputs ``theta_m,k`` and ``(tau_k + d_hat(omega_hat_k)) / J_hat``
held (ZOH), the same hold as the plant's torque; the controller uses the
prediction ``x_hat_k`` made at the previous sample (one sample of measurement
delay, 1 ms at the default rate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import scipy.linalg

from design.controllers import Controller, LinearController, _slope
from design.kernels import blocks as kb

__all__ = ["ObserverParams", "ObservedController", "observe"]


@dataclass(frozen=True)
class ObserverParams:
    """The rate observer.

    Attributes
    ----------
    bandwidth : float
        omega_o, natural frequency of the estimation-error poles [rad/s].
    damping : float
        Damping ratio of those poles [-] (1/sqrt(2) default).
    """

    bandwidth: float
    damping: float = 1.0 / math.sqrt(2.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise ValueError(f"observer bandwidth must be > 0 rad/s and finite, got {self.bandwidth!r}")
        if not (math.isfinite(self.damping) and 0 < self.damping <= 10):
            raise ValueError(f"observer damping must be in (0, 10], got {self.damping!r}")

    @property
    def gains(self) -> tuple[float, float]:
        """(l1 [1/s], l2 [1/s^2])."""
        return 2.0 * self.damping * self.bandwidth, self.bandwidth**2


@dataclass(frozen=True, eq=False)
class ObservedController:
    """``inner`` fed by the rate observer; satisfies :class:`design.simulate.Policy`.

    Build with :func:`observe`. State per run: ``[theta_hat, omega_hat, inner states]``.

    Attributes
    ----------
    inner : Controller
    observer : ObserverParams
    J_hat : float
        Inertia of the observer's model [kg m^2].
    linear : LinearController
        Continuous-time linearisation about the origin (observer + inner), inputs
        ``[theta_m, theta_dot_m]`` (the second is not used).
    kp, kd : float
        DC-equivalent gains (as :class:`~design.controllers.Controller`).
    """

    inner: Controller
    observer: ObserverParams
    J_hat: float
    linear: LinearController
    kp: float
    kd: float
    gains: Mapping[str, float]
    label: str
    _phi: np.ndarray = field(repr=False)
    _gam: np.ndarray = field(repr=False)

    # what the stages read from a Controller, delegated
    @property
    def name(self) -> str:
        """The registry label of this design."""
        return self.label

    @property
    def n_states(self) -> int:
        """2 observer states plus the inner controller's."""
        return 2 + self.inner.n_states

    @property
    def reading(self):
        return self.inner.reading

    @property
    def kind(self) -> str:
        return self.inner.kind

    @property
    def params(self):
        return self.inner.params

    @property
    def hinf(self):
        return self.inner.hinf

    @property
    def estimator(self):
        return self.inner.estimator

    @property
    def weights(self):
        return self.inner.weights

    @property
    def derivative_tau(self) -> float:
        return self.inner.derivative_tau

    @property
    def sample_period(self) -> float:
        return self.inner.sample_period

    def initial_state(self, nb: int) -> np.ndarray:
        """Zero states (the simulator starts at rest at the origin), (nb, n_states)."""
        return np.zeros((int(nb), self.n_states))

    def kernel_blocks(self) -> tuple | None:
        """The observer and the inner law as compiled-simulator blocks (:class:`~design.kernels.
        blocks.Observer`, the matrices of :meth:`__call__`), or None if the inner has none."""
        inner = kb.kernel_blocks(self.inner)
        if inner is None:
            return None
        return (kb.Observer(self._phi, self._gam, self.J_hat, self.inner.estimator, inner),)

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: Any,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Torque (nb,) and the next state; ``theta_dot_m`` is not used."""
        th, om = z[:, 0], z[:, 1]
        th.flags.writeable = False
        om.flags.writeable = False
        tau, z_in = self.inner(t, th, om, ref, z[:, 2:])
        est = self.inner.estimator
        d_hat = est(om) if est is not None else 0.0
        u = (tau + d_hat) / self.J_hat
        z_next = np.empty_like(z)
        # x_hat_{k+1} = Phi x_hat_k + Gam [theta_m, u]
        z_next[:, 0] = self._phi[0, 0] * z[:, 0] + self._phi[0, 1] * z[:, 1] \
            + self._gam[0, 0] * theta_m + self._gam[0, 1] * u
        z_next[:, 1] = self._phi[1, 0] * z[:, 0] + self._phi[1, 1] * z[:, 1] \
            + self._gam[1, 0] * theta_m + self._gam[1, 1] * u
        if z_in.shape[1]:
            z_next[:, 2:] = z_in
        return tau, z_next


def _observer_matrices(obs: ObserverParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous observer x_hat' = A x_hat + B [theta_m, u]."""
    l1, l2 = obs.gains
    A = np.array([[-l1, 1.0], [-l2, 0.0]])
    B = np.array([[l1, 0.0], [l2, 1.0]])
    return A, B


def observe(inner: Controller, obs: ObserverParams, *, label: str = "") -> ObservedController:
    """Put the rate observer ``obs`` in front of ``inner``.

    The observer's model inertia is the inner controller's J_hat (its rigid-body
    inertia) and its disturbance model the inner controller's estimator (if any).

    Raises
    ------
    ValueError
        For a non-positive sample period or observer parameters (see :class:`ObserverParams`).
    """
    J = float(inner.gains.get("J_hat", 0.0)) or None
    if J is None:
        raise ValueError("the inner controller carries no J_hat (an equivalent-control law is needed)")
    h = float(inner.sample_period)
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"sample period must be > 0 s, got {h!r}")
    A, B = _observer_matrices(obs)
    # exact ZOH: expm([[A h, B h], [0, 0]])
    M = np.zeros((4, 4))
    M[:2, :2] = A * h
    M[:2, 2:] = B * h
    E = scipy.linalg.expm(M)
    phi, gam = E[:2, :2].copy(), E[:2, 2:].copy()
    # continuous-time linearisation: x_hat' = A x_hat + B [theta_m, (tau + d_hat) / J]
    lin = inner.linear
    est = inner.estimator
    d1 = _slope(est) if est is not None else 0.0
    ni = lin.n_states
    Di, Ci = lin.Dk, lin.Ck  # tau = Di [theta_hat, omega_hat] + Ci x_i
    e2 = np.array([[0.0], [1.0]])
    Ak = np.zeros((2 + ni, 2 + ni))
    Ak[:2, :2] = A + (e2 @ (Di + np.array([[0.0, d1]]))) / J
    if ni:
        Ak[:2, 2:] = (e2 @ Ci) / J
        Ak[2:, :2] = lin.Bk
        Ak[2:, 2:] = lin.Ak
    Bk = np.zeros((2 + ni, 2))
    Bk[:2, 0] = B[:, 0]
    Ck = np.hstack([Di, Ci])
    Dk = np.zeros((1, 2))
    linear = LinearController(Ak, Bk, Ck, Dk, lin.tau0)
    dc = linear.dc_gain()
    gains = dict(inner.gains)
    l1, l2 = obs.gains
    gains.update(observer_bandwidth=obs.bandwidth, observer_damping=obs.damping, observer_l1=l1,
                 observer_l2=l2)
    return ObservedController(inner, obs, J, linear, float(-dc[0]), float(-dc[1]),
                              MappingProxyType(gains), label or f"{inner.name}+observer", phi, gam)
