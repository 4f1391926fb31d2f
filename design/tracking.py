"""Tracking controllers: an LTI feedback plus the reference feedforward (issue 18).

``tau_k = tau_fb,k + tau_ff,k`` with

* ``tau_fb`` an LTI controller on the deviation ``theta_m - theta_d`` (:class:`design.lti.LTIController`,
  discrete as run: the ZOH of a continuous design);
* ``tau_ff = J theta_d'' - d_ff(theta_d')`` (:func:`design.sampled_loop.feedforward_torque`), or with
  the model inverse ``inverse(theta_d'')`` in place of ``J theta_d''`` (:mod:`design.inverse`); with
  the midrange of d over the alpha interval (the baselines, which do not know alpha) or with
  ``d(theta_d'; alpha_hat)`` for an online estimate ``alpha_hat`` (:mod:`design.adaptive`).

Because the feedforward is a function of the reference (and, for the adaptive design, of
alpha_hat, which is projected onto the alpha interval and so bounded), the feedback loop is
the LTI loop: its certificates are those of ``feedback`` on the plant for every alpha
(``linear`` is the feedback's), and the feedforward enters as a bounded exogenous torque.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from design.lti import LTIController
from design.params import DisturbanceParams
from design.sampled_loop import FEEDFORWARDS, feedforward_torque
from design.startup import StartUp

__all__ = ["FeedbackDesign", "TrackingController"]


def _n_filter(inverse) -> int:
    return 0 if inverse is None else inverse.n_states


def _checked_inverse(inverse, feedback: LTIController, J_ff: float):
    """``inverse`` (a :class:`design.inverse.InverseFeedforward` or None) if it fits: its period is
    the feedback's and its direct term the feedforward's inertia ``J_ff``."""
    if inverse is None:
        return None
    if not math.isclose(inverse.h, feedback.sample_period, rel_tol=1e-12):
        raise ValueError(f"the inverse feedforward's h = {inverse.h!r} s differs from the feedback's "
                         f"sample period {feedback.sample_period!r} s")
    if not math.isclose(inverse.D, J_ff, rel_tol=1e-12):
        raise ValueError(f"J_ff = {J_ff!r} kg m^2 must be the inverse feedforward's direct term {inverse.D!r}")
    return inverse


def _checked_startup(startup, feedback: LTIController):
    """``startup`` (a :class:`design.startup.StartUp` or None) if it fits the feedback's period."""
    if startup is None:
        return None
    if not isinstance(startup, StartUp):
        raise TypeError(f"startup must be a design.startup.StartUp or None, got {type(startup).__name__}")
    if not math.isclose(startup.h, feedback.sample_period, rel_tol=1e-12):
        raise ValueError(f"the start-up's h = {startup.h!r} s differs from the feedback's sample period "
                         f"{feedback.sample_period!r} s")
    return startup


def _n_start(startup) -> int:
    return 0 if startup is None else startup.n_states


def _start_blocks(startup) -> tuple:
    return () if startup is None else startup.kernel_blocks()


def _started(startup, ref: Any, z: np.ndarray):
    """(the reference the controller tracks, the start-up's next states or None, the other
    states) at one sample (:mod:`design.startup`)."""
    if startup is None:
        return ref, None, z
    from design.simulate import RefSample

    ns = startup.n_states
    r, rd, rdd, zs = startup.step(z[:, :ns], ref.r, ref.r_dot, ref.r_ddot)
    return RefSample(r, rd, rdd), zs, z[:, ns:]


def _filter_blocks(inverse) -> tuple:
    from design.kernels import blocks as kb

    if _n_filter(inverse) == 0:
        return ()
    return (kb.ReferenceFilter(inverse.Ad, inverse.Bd, inverse.C),)


class FeedbackDesign:
    """What a feedback-plus-feedforward design shares: its name, and the LTI feedback's loop data
    (``linear``, ``kp``, ``kd``, ``sample_period``, ``derivative_tau``) -- the loop the
    certificates are posed on. Subclasses set ``label`` and ``feedback``."""

    label: str
    feedback: LTIController
    #: The start-up trajectory (:mod:`design.startup`), or None: theta_d tracked from t = 0.
    startup: StartUp | None = None

    @property
    def name(self) -> str:
        return self.label

    @property
    def n_states(self) -> int:
        return self.feedback.n_states

    @property
    def linear(self):
        return self.feedback.linear

    @property
    def kp(self) -> float:
        return self.feedback.kp

    @property
    def kd(self) -> float:
        return self.feedback.kd

    @property
    def sample_period(self) -> float:
        return self.feedback.sample_period

    @property
    def derivative_tau(self) -> float:
        return self.feedback.derivative_tau


class TrackingController(FeedbackDesign):
    """``feedback`` plus a reference feedforward: a :class:`design.simulate.Policy`.

    Parameters
    ----------
    feedback : LTIController
        On ``[theta_m - theta_d, theta_dot_m - theta_d_dot]`` (sign: tau = K y).
    feedforward : str
        ``"midrange"`` or ``"none"`` (a constant-alpha feedforward; the adaptive design is
        :class:`design.adaptive.AdaptiveController`).
    J_ff : float
        Inertia of the feedforward [kg m^2].
    disturbance : DisturbanceParams
    name : str
        Registry label.
    inverse : design.inverse.InverseFeedforward, optional
        The model-inverse filter on theta_d'' (its direct term is ``J_ff``): the feedforward is
        then ``inverse(theta_d'') - d_ff(theta_d')``; states appended to the feedback's.
    startup : design.startup.StartUp, optional
        Track the start-up trajectory that leaves rest and joins theta_d (its three states come
        first); None: theta_d from t = 0.

    Attributes
    ----------
    linear, kp, kd, sample_period, derivative_tau, n_states
        Those of ``feedback`` (the loop the certificates pose).
    """

    estimator = None  # no fuzzy estimator (stages that inspect one skip it)
    weights = None
    hinf = None

    def __init__(self, feedback: LTIController, feedforward: str, J_ff: float,
                 disturbance: DisturbanceParams, *, name: str, kind: str = "lti",
                 gains: dict | None = None, inverse=None, startup: StartUp | None = None) -> None:
        if not isinstance(feedback, LTIController):
            raise TypeError(f"feedback must be an LTIController, got {type(feedback).__name__}")
        if feedforward not in FEEDFORWARDS or feedforward == "known":
            raise ValueError(f"feedforward must be 'midrange' or 'none' here, got {feedforward!r}")
        if not (np.isfinite(J_ff) and J_ff > 0):
            raise ValueError(f"J_ff must be > 0 kg m^2, got {J_ff!r}")
        self.feedback = feedback
        self.feedforward = feedforward
        self.J_ff = float(J_ff)
        self.disturbance = disturbance
        self.label = str(name)
        self.kind = str(kind)
        self.gains = dict(gains or {})
        self.gains.setdefault("J_ff", self.J_ff)
        self.inverse = _checked_inverse(inverse, feedback, self.J_ff)
        self.startup = _checked_startup(startup, feedback)

    @property
    def n_states(self) -> int:
        return _n_start(self.startup) + self.feedback.n_states + _n_filter(self.inverse)

    def initial_state(self, nb: int) -> np.ndarray:
        z = np.zeros((int(nb), self.n_states))
        ns = _n_start(self.startup)
        z[:, ns:ns + self.feedback.n_states] = self.feedback.initial_state(nb)
        return z

    def torque_feedforward(self, ref: Any):
        """tau_ff at one sample [N m]: a float (the same for every run), or per run when the
        reference is (the start-up's, :mod:`design.startup`)."""
        ff = feedforward_torque(self.feedforward, self.J_ff, self.disturbance, None, ref.r_ddot, ref.r_dot)
        return float(ff) if np.ndim(ff) == 0 else ff

    def kernel_blocks(self) -> tuple:
        """The same law as blocks of the compiled simulator (:mod:`design.kernels.blocks`)."""
        from design.kernels import blocks as kb

        head = _start_blocks(self.startup)
        if self.feedforward == "none":
            return head + self.feedback.kernel_blocks()
        return head + self.feedback.kernel_blocks(output="u") + (
            kb.FeedforwardMidrange(self.J_ff, self.disturbance), *_filter_blocks(self.inverse),
            kb.Add("u", "ff"))

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: Any,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ref, zs, z = _started(self.startup, ref, z)
        nf = self.feedback.n_states
        tau, z_next = self.feedback(t, theta_m, theta_dot_m, ref, z[:, :nf])
        ff = np.broadcast_to(self.torque_feedforward(ref), theta_m.shape)
        parts = [] if zs is None else [zs]
        if _n_filter(self.inverse) == 0:
            parts.append(z_next)
        else:
            ff, w = self.inverse.step(z[:, nf:], ff, ref.r_ddot)
            parts += [z_next, w]
        return tau + ff, (parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1))

    def __repr__(self) -> str:
        return f"TrackingController({self.label!r}, feedforward={self.feedforward!r}, {self.feedback!r})"
