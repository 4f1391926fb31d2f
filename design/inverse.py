"""The model-inverse reference feedforward of the flexible link (issue 18).

The hub angle's response to the hub torque of a collocated flexible link is minimum phase: its
zeros are the clamped link's frequencies, so the link can be inverted with a stable filter. For
a prescribed hub motion theta = theta_d(t) the flexible rows of ``M q'' + D q' + K q = e_1
(tau + d)`` are the *zero dynamics*

    M_ff f'' + D_ff f' + K_ff f = -M_f0 theta_d''

(the link clamped to a hub that moves as the reference; f the kept modal coordinates), and the
hub row gives the torque that makes the hub follow the reference exactly,

    tau + d = M_00 theta_d'' + M_0f f''
            = (M_00 - M_0f M_ff^-1 M_f0) theta_d'' - M_0f M_ff^-1 (D_ff f' + K_ff f).

The feedforward ``tau_ff = inverse(theta_d'') - d(theta_d'; alpha_hat)`` is this filter with
the disturbance cancelled along the reference. It uses only the plant model the study states
(eq. 27, the kept modes; no alpha): at low frequency its gain is the total inertia J of the
rigid feedforward ``J theta_d''``, and at the sine's 1 rad/s it adds what the link's first
clamped mode (near 3 rad/s on the default arm) asks for beyond it, which a rigid feedforward
leaves to the feedback.

The filter runs at the sample rate on the held theta_d'' (ZOH: ``w_k+1 = Ad w_k + Bd
theta_d''_k``, ``tau_k = D theta_d''_k + C w_k``), from rest. Its poles are the clamped link's
lightly damped modes (|z| = exp(-zeta omega h) < 1): stable, but a start from rest rings for
the whole run, as the link itself would. The design model carries that ringing exactly
(:meth:`InverseFeedforward.response`). Square and step references have theta_d'' = 0, so the
filter gives them nothing (the jumps are not differentiated).

Model structure assumed (and checked): ``K`` and ``D`` have zero first row and column (no
stiffness or damping on the hub angle itself: :func:`design.plant.build_model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design.plant import FlexibleLink

__all__ = ["InverseFeedforward", "inverse_feedforward"]



@dataclass(frozen=True)
class InverseFeedforward:
    """The discrete model-inverse filter on theta_d'' (module docstring).

    Attributes
    ----------
    Ad : ndarray, (n_w, n_w)
    Bd : ndarray, (n_w,)
    C : ndarray, (n_w,)
        [N m per state].
    D : float
        Direct term, the hub's inertia seen with the link clamped [kg m^2].
    h : float
        Sample period [s].
    J_static : float
        Gain at zero frequency, ``D + C (I - Ad)^-1 Bd`` [kg m^2]: the total inertia J.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: float
    h: float

    @property
    def n_states(self) -> int:
        return int(self.Ad.shape[0])

    @property
    def J_static(self) -> float:
        if self.n_states == 0:
            return float(self.D)
        return float(self.D + self.C @ np.linalg.solve(np.eye(self.n_states) - self.Ad, self.Bd))

    def gain(self, z: complex) -> complex:
        """Transfer from theta_d'' to tau at ``z`` [kg m^2]."""
        if self.n_states == 0:
            return complex(self.D)
        return complex(self.D + self.C @ np.linalg.solve(z * np.eye(self.n_states) - self.Ad, self.Bd))

    def step(self, w: np.ndarray, ff: np.ndarray, r_ddot: float) -> tuple[np.ndarray, np.ndarray]:
        """One sample for a batch: (``ff + C w``, ``w+``) with ``w`` (nb, n_w), in the compiled
        kernel's order (:class:`design.kernels.blocks.ReferenceFilter`: sums left to right)."""
        out = np.array(ff, dtype=float, copy=True)
        for l_ in range(self.n_states):
            out = out + w[:, l_] * self.C[l_]
        nxt = np.empty_like(w)
        for i in range(self.n_states):
            acc = w[:, 0] * self.Ad[i, 0]
            for l_ in range(1, self.n_states):
                acc = acc + w[:, l_] * self.Ad[i, l_]
            nxt[:, i] = acc + r_ddot * self.Bd[i]
        return out, nxt

    def run(self, r_ddot: np.ndarray, *, final_state: bool = False):
        """tau_k for samples ``r_ddot`` (nt,) from rest [N m] (the reference implementation); with
        ``final_state``, also the filter's state after the last sample, (tau, w)."""
        r_ddot = np.asarray(r_ddot, dtype=float)
        w = np.zeros(self.n_states)
        out = np.empty_like(r_ddot)
        for k, a in enumerate(r_ddot):
            out[k] = self.D * a + self.C @ w
            w = self.Ad @ w + self.Bd * a
        return (out, w) if final_state else out

    def response(self, harmonics: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Output for the periodic input ``theta_d''_k = sum_m V_m exp(j m t_k)`` (m = -K..K, stored
        m = 0..K, V_-m = conj V_m, frequencies in rad/s, t_k = k h) from rest.

        Returns
        -------
        torque : ndarray, complex (K+1,)
            Harmonics of the periodic steady-state output.
        poles, residues : ndarray, complex (n_w,)
            The start from rest adds ``sum_i residues_i poles_i^k`` (real in sum; conjugate pairs).
        """
        V = np.asarray(harmonics, dtype=complex)
        K = V.size - 1
        n = self.n_states
        torque = np.array([self.gain(np.exp(1j * m * self.h)) * V[m] for m in range(K + 1)])
        if n == 0:
            return torque, np.zeros(0, complex), np.zeros(0, complex)
        # the steady state's filter state at k = 0 (real): sum over m = -K..K
        w0 = np.zeros(n, dtype=complex)
        for m in range(K + 1):
            Wm = np.linalg.solve(np.exp(1j * m * self.h) * np.eye(n) - self.Ad, self.Bd * V[m])
            w0 += Wm if m == 0 else 2.0 * Wm.real
        w0 = w0.real
        lam, R = np.linalg.eig(self.Ad)
        coef = np.linalg.solve(R, -w0)  # homogeneous part: Ad^k (-w0) = R diag(lam^k) coef
        return torque, lam, (self.C @ R) * coef


def inverse_feedforward(model: FlexibleLink, h: float) -> InverseFeedforward:
    """The filter of ``model`` sampled (ZOH) at ``h`` [s].

    Raises
    ------
    ValueError
        For h <= 0, or a model whose K or D couple the hub angle itself.
    """
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"the sample period h must be > 0 s, got {h!r}")
    M, D, K = (np.asarray(x, dtype=float) for x in (model.M, model.D, model.K))
    for name, X in (("K", K), ("D", D)):
        if np.any(X[0, :] != 0) or np.any(X[:, 0] != 0):
            raise ValueError(f"the model-inverse feedforward needs {name} with zero first row and column "
                             "(no stiffness or damping on the hub angle)")
    N = M.shape[0] - 1
    if N == 0:
        return InverseFeedforward(np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(M[0, 0]), float(h))
    Mff, Mf0, M0f = M[1:, 1:], M[1:, 0], M[0, 1:]
    Kf, Df = K[1:, 1:], D[1:, 1:]
    Mi_K = np.linalg.solve(Mff, Kf)
    Mi_D = np.linalg.solve(Mff, Df)
    Mi_M = np.linalg.solve(Mff, Mf0)
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-Mi_K, -Mi_D]])
    B = np.concatenate([np.zeros(N), -Mi_M])
    C = np.concatenate([-M0f @ Mi_K, -M0f @ Mi_D])
    Dd = float(M[0, 0] - M0f @ Mi_M)
    n = 2 * N
    E = scipy.linalg.expm(np.block([[A * h, B[:, None] * h], [np.zeros((1, n + 1))]]))
    return InverseFeedforward(E[:n, :n], E[:n, n], C, Dd, float(h))

