"""The start from rest: a trajectory that leaves the hub's rest and joins theta_d (issue 18).

Every run of the study starts with the hub at rest at theta = 0, while the sine asks for
theta_d'(0) = 1 rad/s and the square pulse for theta_d(0) = 1 rad. A controller that tracks
theta_d from t = 0 meets that mismatch as an initial error its (noise-limited, hence slow)
feedback then removes for seconds; with an integrator, the error it integrated meanwhile leaks
out for the rest of the run. A 2-DOF controller need not: the start is known in advance, so
it can track, and feed forward, a trajectory that starts where the hub is and *is* theta_d
from ``T`` on,

    r(t) = theta_d(t) - delta(t),   delta(t) = (1 - sigma(t / T)) (theta_d(0) + theta_d'(0) t),

with sigma the quintic smoothstep ``s^3 (10 - 15 s + 6 s^2)`` (sigma = 0 and 1 at s = 0, 1;
its first two derivatives vanish at both ends), so that r(0) = 0, r'(0) = 0, and r, r', r''
are continuous and equal to theta_d's for t >= T. The controller sees (r, r', r'') in place of
theta_d's everywhere: its feedback, its feedforward d(r'; .) and its model inverse on r''
(which makes the *hub* follow r although the start-up excites the beam: the first mode is not
fast beside T). The study's metric still measures theta_d - theta, from
``simulation.metric_start_s`` on, which must not precede T.

Why this is not tuning to the metric: it changes no gain and no loop (the certificates are the
feedback's; the start-up adds a bounded exogenous torque: -J delta'' on [0, T], and with the model
inverse that filter's response to it, which rings on after T -- for T = 1 s on the default arm
up to 3.4 (sine) and 5.1 N m (square) after T, still 2.9 and 4.3 N m in the run's last second, the
clamped modes being lightly damped); it is what a
tracking controller does when its reference does not start at the plant's state. ``T = 0`` (the
default) turns it off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["StartUp", "STATES", "start_up"]

#: Controller states of the start-up: the sample count, theta_d(0) and theta_d'(0) (captured at
#: the first sample, so the controller needs no advance copy of the reference).
STATES = 3


@dataclass(frozen=True)
class StartUp:
    """The start-up trajectory (module docstring).

    Attributes
    ----------
    T : float
        Duration [s]; > 0.
    h : float
        Sample period [s] (t = count h).
    """

    T: float
    h: float

    def __post_init__(self) -> None:
        for name in ("T", "h"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"startup.{name} must be > 0 and finite, got {v!r}")

    def delta(self, t, r0, rd0):
        """(delta, delta', delta'') at times ``t`` [s] for theta_d(0) = r0, theta_d'(0) = rd0:
        arrays of the broadcast shape; 0 for t >= T. The operations, in this order, are those of
        the kernel's ``op_start_shape``."""
        t = np.asarray(t, dtype=float)
        inv = 1.0 / self.T
        s = t * inv
        on = s < 1.0
        s = np.where(on, s, 1.0)
        s2 = s * s
        sig = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
        dsig = s2 * (30.0 + s * (-60.0 + 30.0 * s))
        ddsig = s * (60.0 + s * (-180.0 + 120.0 * s))
        p = r0 + rd0 * t
        one = 1.0 - sig
        d0 = one * p
        d1 = one * rd0 - (dsig * inv) * p
        d2 = -((ddsig * inv * inv) * p) - 2.0 * ((dsig * inv) * rd0)
        zero = np.zeros_like(d0)
        return np.where(on, d0, zero), np.where(on, d1, zero), np.where(on, d2, zero)

    def step(self, z: np.ndarray, r, r_dot, r_ddot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One sample: (r, r', r'' of the start-up trajectory, the next states), per run.

        ``z`` (nb, :data:`STATES`): [count, theta_d(0), theta_d'(0)]; at count 0 the reference
        of this sample is captured."""
        count = z[:, 0]
        first = count == 0.0
        r0 = np.where(first, r, z[:, 1])
        rd0 = np.where(first, r_dot, z[:, 2])
        d0, d1, d2 = self.delta(count * self.h, r0, rd0)
        z_next = np.stack([count + 1.0, r0, rd0], axis=1)
        return r - d0, r_dot - d1, r_ddot - d2, z_next

    def kernel_block(self):
        """The same as a block of the compiled simulator (:class:`design.kernels.blocks.StartShape`)."""
        from design.kernels import blocks as kb

        return kb.StartShape(self.T, self.h)


def start_up(study) -> StartUp | None:
    """The linear designs' start-up (``design.start_blend_s`` of the :class:`design.params.Study`)
    at the study's sample period; None when the duration is 0."""
    T = float(study.design.start_blend_s)
    if T <= 0:
        return None
    return StartUp(T, 1.0 / float(study.simulation.sample_rate_hz))
