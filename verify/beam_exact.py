"""Exact natural frequencies of the Euler-Bernoulli link, from its characteristic equations.

These are the references the finite-element model is measured against
(``modes_convergence.csv``). With beta^4 = rho omega^2 / EI and x = beta L:

* clamped at the hub, tip mass m (mu = m / (rho L)):
  ``1 + cos x cosh x + mu x (cos x sinh x - sin x cosh x) = 0``;
* hub free to rotate with inertia I_h (pinned), tip mass m: the 4x4 boundary
  determinant of y = A sin + B cos + C sinh + D cosh (beta x) with
  y(0) = 0, EI y''(0) = -I_h omega^2 y'(0), y''(L) = 0, EI y'''(L) = -m omega^2 y(L).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from design.params import PlantParams

__all__ = ["clamped_exact", "pinned_exact"]


def _roots(f, k: int, x_max: float = 60.0, n_grid: int = 60000) -> np.ndarray:
    x = np.linspace(1e-3, x_max, n_grid)
    v = f(x)
    out = []
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]:
        r = brentq(f, x[i], x[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
        # a sign change across a pole of tan-like functions is not a root
        if abs(f(r)) < 1e-6:
            out.append(r)
        if len(out) == k:
            break
    if len(out) < k:
        raise RuntimeError(f"found only {len(out)} of {k} roots below x = {x_max}")
    return np.array(out)


def _omega(p: PlantParams, x: np.ndarray) -> np.ndarray:
    return x**2 / p.L**2 * np.sqrt(p.EI / p.rho)


def clamped_exact(p: PlantParams, k: int = 5) -> np.ndarray:
    """First ``k`` clamped-hub natural frequencies [rad/s]."""
    mu = p.m / (p.rho * p.L)

    def f(x):  # divided by cosh x to keep it O(1)
        c, s = np.cos(x), np.sin(x)
        return 1 / np.cosh(x) + c + mu * x * (c * np.tanh(x) - s)

    return _omega(p, _roots(f, k))


def pinned_exact(p: PlantParams, k: int = 5) -> np.ndarray:
    """First ``k`` flexible natural frequencies with the hub free (inertia I_h) [rad/s]."""
    L, EI = p.L, p.EI

    def det(x: float) -> float:
        b = x / L
        w2 = EI * b**4 / p.rho
        s, c, sh, ch = np.sin(x), np.cos(x), np.sinh(x), np.cosh(x)
        # columns: A sin, B cos, C sinh, D cosh; rows scaled to O(1) by 1/cosh x
        rows = np.array(
            [
                [0.0, 1.0, 0.0, 1.0],  # y(0) = 0
                # EI y''(0) + I_h w^2 y'(0) = 0, divided by EI b^2
                [p.I_h * w2 / (EI * b), -1.0, p.I_h * w2 / (EI * b), 1.0],
                [-s / ch, -c / ch, sh / ch, 1.0],  # y''(L) = 0
                # EI y'''(L) + m w^2 y(L) = 0, divided by EI b^3 cosh x
                [
                    (-c + p.m * w2 / (EI * b**3) * s) / ch,
                    (s + p.m * w2 / (EI * b**3) * c) / ch,
                    (ch + p.m * w2 / (EI * b**3) * sh) / ch,
                    (sh + p.m * w2 / (EI * b**3) * ch) / ch,
                ],
            ]
        )
        return float(np.linalg.det(rows))

    f = np.vectorize(det)
    return _omega(p, _roots(f, k))
