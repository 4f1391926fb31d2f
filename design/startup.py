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

Jumps (``jump_T > 0``; issue 18)
    The square pulse's edges are the same mismatch in mid-run: theta_d jumps while the hub
    rests. The controller sees a jump as a change of r its rate does not explain,
    ``j_k = r_k - r_(k-1) - (h/2)(r'_(k-1) + r'_k)`` (the trapezoid rule: for a smooth reference
    ``|j_k| <= h^3 max|r^(3)| / 12``, 8e-11 rad for the sine at 1 kHz), and a jump when
    ``|j_k| >`` :attr:`StartUp.jump_tol` (1e-6 rad; 100 h^3 at sample rates below ~46 Hz). It
    then blends from where its tracked reference was onto the new theta_d over ``jump_T``,
    ``delta_j(s) = (1 - sigma(s / jump_T)) (p + q s)`` from the jump on,
    with ``p`` the jump plus the value of a blend still under way and ``q`` that blend's rate (so
    the tracked reference stays continuous with its rate). The feedback then never sees a step;
    the feedforward (J or the model inverse on r'', d_ff on r') moves the hub along the blend.
    Like the start-up this changes no loop: the blend is a function of the reference alone (a
    bounded exogenous input), and the study's metric still measures theta_d - theta, whose jump
    the blend spreads over ``jump_T`` (a hub that followed the blend exactly would keep a mean
    |e| of ``jump_T / 2`` rad s per unit jump: 0.028 rad over the paper study's 18 s window for
    ``jump_T = 1 s``). Jumps are looked for from the second sample on (the start-up owns sample
    0) and blended before the start-up's shaping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["StartUp", "STATES", "JUMP_STATES", "JUMP_TOL", "start_up"]

#: Controller states of the start-up: the sample count, theta_d(0) and theta_d'(0) (captured at
#: the first sample, so the controller needs no advance copy of the reference).
STATES = 3
#: States of the jump blend: [seen, count since the jump, p, q, r and r' of the sample before].
JUMP_STATES = 6
#: The smallest change of r its rate does not explain that counts as a jump [rad] (module
#: docstring; 1e4 times the sine's trapezoid residual at 1 kHz); at low sample rates the
#: threshold is ``100 h^3`` instead (:attr:`StartUp.jump_tol`: the sine's residual is h^3 / 12).
JUMP_TOL = 1e-6


def _blend(t, inv, p, q):
    """(delta, delta', delta'') of ``(1 - sigma(t inv)) (p + q t)`` at ``t`` [s] (0 for t inv >= 1),
    ``inv`` = 1 / duration: the operations, in this order, of the kernel's ``op_start_shape``
    and ``op_jump_shape``."""
    s = t * inv
    on = s < 1.0
    s = np.where(on, s, 1.0)
    s2 = s * s
    sig = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
    dsig = s2 * (30.0 + s * (-60.0 + 30.0 * s))
    ddsig = s * (60.0 + s * (-180.0 + 120.0 * s))
    P = p + q * t
    one = 1.0 - sig
    d0 = one * P
    d1 = one * q - (dsig * inv) * P
    d2 = -((ddsig * inv * inv) * P) - 2.0 * ((dsig * inv) * q)
    zero = np.zeros_like(d0)
    return np.where(on, d0, zero), np.where(on, d1, zero), np.where(on, d2, zero)


@dataclass(frozen=True)
class StartUp:
    """The start-up trajectory, and with ``jump_T > 0`` the blend of the reference's jumps
    (module docstring).

    Attributes
    ----------
    T : float
        Duration of the start-up [s]; > 0.
    h : float
        Sample period [s] (t = count h).
    jump_T : float
        Duration of a jump's blend [s]; 0 (the default): jumps reach the feedback as steps.
    """

    T: float
    h: float
    jump_T: float = 0.0

    def __post_init__(self) -> None:
        for name in ("T", "h"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"startup.{name} must be > 0 and finite, got {v!r}")
        if not (math.isfinite(self.jump_T) and self.jump_T >= 0):
            raise ValueError(f"startup.jump_T must be >= 0 and finite, got {self.jump_T!r}")

    @property
    def jump_tol(self) -> float:
        """The jump threshold at this sample period [rad]: :data:`JUMP_TOL`, or ``100 h^3`` where
        that is larger (below ~46 Hz), so that a smooth reference (``|r^(3)| <= 1``, the sine's
        residual ``h^3 / 12``) is never taken for one that jumps."""
        return max(JUMP_TOL, 100.0 * self.h**3)

    @property
    def n_states(self) -> int:
        """Controller states: the jump blend's :data:`JUMP_STATES` (with ``jump_T > 0``), then the
        start-up's :data:`STATES`."""
        return STATES + (JUMP_STATES if self.jump_T > 0 else 0)

    def delta(self, t, r0, rd0):
        """(delta, delta', delta'') of the start-up at times ``t`` [s] for theta_d(0) = r0,
        theta_d'(0) = rd0: arrays of the broadcast shape; 0 for t >= T. The operations, in this
        order, are those of the kernel's ``op_start_shape``."""
        return _blend(np.asarray(t, dtype=float), 1.0 / self.T, r0, rd0)

    def _jump_step(self, z: np.ndarray, r, r_dot, r_ddot):
        """The jump blend at one sample (the kernel's ``op_jump_shape``, in its order)."""
        inv = 1.0 / self.jump_T
        half = 0.5 * self.h
        seen, count, p, q = z[:, 0], z[:, 1], z[:, 2], z[:, 3]
        pred = z[:, 4] + half * (z[:, 5] + r_dot)
        jump = np.where(seen != 0.0, r - pred, 0.0)
        new = np.abs(jump) > self.jump_tol
        c0, c1, _ = _blend(count * self.h, inv, p, q)
        p = np.where(new, c0 + jump, p)
        q = np.where(new, c1, q)
        count = np.where(new, 0.0, count)
        d0, d1, d2 = _blend(count * self.h, inv, p, q)
        shape = count.shape
        z_next = np.stack([np.ones(shape), count + 1.0, p, q, np.broadcast_to(r, shape),
                           np.broadcast_to(r_dot, shape)], axis=1)
        return r - d0, r_dot - d1, r_ddot - d2, z_next

    def step(self, z: np.ndarray, r, r_dot, r_ddot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One sample: (r, r', r'' of the tracked reference, the next states), per run.

        ``z`` (nb, :attr:`n_states`): the jump blend's states (with ``jump_T > 0``), then
        [count, theta_d(0), theta_d'(0)] of the start-up; at count 0 the reference of this sample
        is captured."""
        parts = []
        if self.jump_T > 0:
            r, r_dot, r_ddot, zj = self._jump_step(z[:, :JUMP_STATES], r, r_dot, r_ddot)
            parts.append(zj)
            z = z[:, JUMP_STATES:]
        count = z[:, 0]
        first = count == 0.0
        r0 = np.where(first, r, z[:, 1])
        rd0 = np.where(first, r_dot, z[:, 2])
        d0, d1, d2 = self.delta(count * self.h, r0, rd0)
        parts.append(np.stack([count + 1.0, r0, rd0], axis=1))
        z_next = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        return r - d0, r_dot - d1, r_ddot - d2, z_next

    def offsets(self, r, r_dot, mid: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(delta, delta', delta'') on samples 0..n-1 of one run of the reference (r, r') [rad,
        rad/s]: the start-up's and the jumps' together, what :meth:`step` subtracts (vectorised:
        equal to rounding). ``mid``: each at the middle of its sample period instead (the jumps
        still found at the samples), for the design model's quadrature."""
        r = np.asarray(r, dtype=float)
        rd = np.asarray(r_dot, dtype=float)
        n = r.size
        h = self.h
        half = 0.5 * h if mid else 0.0
        k = np.arange(n)
        # the start-up at t + h/2 as the design model evaluates the reference there (t = k h)
        d = [np.array(x, dtype=float) for x in self.delta(k * h + half, r[0], rd[0])]
        if self.jump_T <= 0 or n < 2:
            return tuple(d)
        inv = 1.0 / self.jump_T
        res = np.zeros(n)
        res[1:] = r[1:] - (r[:-1] + (0.5 * h) * (rd[:-1] + rd[1:]))
        jumps = np.flatnonzero(np.abs(res) > self.jump_tol).tolist()
        p = q = 0.0
        k0 = 0
        for i, kj in enumerate(jumps):
            c0, c1, _ = _blend(np.float64((kj - k0) * h), inv, p, q)
            p, q, k0 = float(c0) + float(res[kj]), float(c1), kj
            seg = slice(kj, jumps[i + 1] if i + 1 < len(jumps) else n)
            for di, x in zip(d, _blend((k[seg] - kj) * h + half, inv, p, q), strict=True):
                di[seg] = di[seg] + x
        return tuple(d)

    def kernel_blocks(self) -> tuple:
        """The same as blocks of the compiled simulator (:class:`design.kernels.blocks.JumpShape`
        with ``jump_T > 0``, then :class:`design.kernels.blocks.StartShape`)."""
        from design.kernels import blocks as kb

        head = (kb.JumpShape(self.jump_T, self.h, self.jump_tol),) if self.jump_T > 0 else ()
        return head + (kb.StartShape(self.T, self.h),)


def start_up(study) -> StartUp | None:
    """The linear designs' start-up (``design.start_blend_s`` of the :class:`design.params.Study`,
    with ``design.jump_blend_s`` the blend of its jumps) at the study's sample period; None when
    the start-up's duration is 0."""
    T = float(study.design.start_blend_s)
    if T <= 0:
        return None
    return StartUp(T, 1.0 / float(study.simulation.sample_rate_hz), float(study.design.jump_blend_s))
