"""Stand-in for the hybrid "paper" controller, with a similar per-sample numpy cost.

Used by bench/bench_simulate.py until ``design.controllers.make_controller``
exists. It is *not* the paper's controller: a PD/sliding-surface law, three
7-set Gaussian fuzzy systems (a disturbance estimate and two weights, each
evaluated separately, as a straightforward implementation would) and tanh
weights. Numbers follow eq. 12-22 and 29-31 loosely; only its cost matters.
"""

from __future__ import annotations

import numpy as np

__all__ = ["StandInHybrid"]


class StandInHybrid:
    """PD + 3 fuzzy evaluations + tanh; memoryless (``n_states = 0``)."""

    n_states = 0

    def __init__(self, lam: float = 20.0, k: float = 0.4, K: float = 0.22) -> None:
        self.lam, self.k, self.K = lam, k, K
        self.centres = np.linspace(-1.0, 1.0, 7)
        self.inv2var = 1.0 / (2 * 0.02)
        ones = np.ones(7)
        self.p_d = np.stack([[0.7, 0.7, 0.5, 0.5, 0.5, 0.3, 0.3], ones], axis=1)
        self.p_s = np.stack([[20.0, 20, 20, 0, 20, 20, 20], ones], axis=1)
        self.p_i = np.stack([[0.0, 0, 0, 20, 0, 0, 0], ones], axis=1)

    def initial_state(self, nb: int) -> np.ndarray:
        return np.zeros((nb, 0))

    def _fuzzy(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Centre-average defuzzified output of one 7-set Gaussian system."""
        d = np.minimum(np.maximum(x, -1.0), 1.0)[:, None] - self.centres
        d *= d
        d *= -self.inv2var
        mu = np.exp(d, out=d)
        num_den = mu @ p  # (nb, 2): sum mu p, sum mu
        return num_den[:, 0] / num_den[:, 1]

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        e = ref.r - theta_m
        e_dot = ref.r_dot - theta_dot_m
        S = e_dot + self.lam * e
        d_hat = self._fuzzy(theta_dot_m, self.p_d)
        w_s = self._fuzzy(theta_dot_m, self.p_s)
        w_i = self._fuzzy(theta_dot_m, self.p_i)
        f_s = np.tanh(0.5 * w_s * d_hat)
        f_i = np.tanh(0.5 * w_i * d_hat)
        tau_s = S - self.k * np.minimum(np.maximum(S, -1.0), 1.0)
        return f_s * tau_s + f_i * (self.K * e), z
