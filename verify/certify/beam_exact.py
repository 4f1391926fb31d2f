"""Exact natural frequencies of the Euler-Bernoulli link, from its characteristic equations.

These are the references the finite-element model is measured against
(``modes_convergence.csv``). With beta^4 = rho omega^2 / EI and x = beta L:

* clamped at the hub, tip mass m (mu = m / (rho L)):
  ``1 + cos x cosh x + mu x (cos x sinh x - sin x cosh x) = 0``;
* hub free to rotate with inertia I_h (pinned), tip mass m: the 4x4 boundary
  determinant of y = A sin + B cos + C exp(beta (x - L)) + D exp(-beta x) with
  y(0) = 0, EI y''(0) = -I_h omega^2 y'(0), y''(L) = 0, EI y'''(L) = -m omega^2 y(L).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from design.params import PlantParams

__all__ = ["clamped_exact", "pinned_exact"]


def _roots(f, k: int, x_max: float | None = None, n_grid: int | None = None) -> np.ndarray:
    # consecutive roots are about pi apart (x_k ~ (k - 1/2) pi): search up to (k + 2) pi
    # with ~300 grid points per root spacing (roots are ~pi apart, never closer than ~1)
    x_max = max(60.0, (k + 2) * np.pi) if x_max is None else x_max
    n_grid = int(100 * x_max) if n_grid is None else n_grid
    x = np.linspace(1e-3, x_max, n_grid)
    v = f(x)
    out = []
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]:
        r = brentq(f, x[i], x[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
        # a sign change across a pole of tan-like functions is not a root: at a root |f|
        # is tiny against its values at the bracket ends, at a pole it is not
        if abs(f(r)) < 1e-6 * max(1.0, abs(v[i]), abs(v[i + 1])):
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
    """First ``k`` flexible natural frequencies with the hub free (inertia I_h) [rad/s].

    The boundary determinant is written in the basis sin, cos, exp(beta (x - L)),
    exp(-beta x), whose boundary values are all O(1) or exponentially small: the
    sinh/cosh basis loses every digit of the determinant beyond beta L ~ 18 (the two
    tip rows become parallel to working precision). Rows are divided by 1 + q and
    1 + mu (q = I_h beta^3 / rho, mu = m beta / rho) to stay O(1).
    """
    L = p.L

    def det(x: float) -> float:
        b = x / L
        q = p.I_h * b**3 / p.rho  # I_h omega^2 / (EI beta)
        mu = p.m * b / p.rho  # m omega^2 / (EI beta^3)
        s, c, ex = np.sin(x), np.cos(x), np.exp(-x)
        rows = np.array(
            [
                [0.0, 1.0, ex, 1.0],  # y(0) = 0
                # (EI y''(0) + I_h omega^2 y'(0)) / (EI beta^2) = 0
                [q / (1 + q), -1.0 / (1 + q), ex, (1 - q) / (1 + q)],
                [-s, -c, 1.0, ex],  # y''(L) / beta^2 = 0
                # (EI y'''(L) + m omega^2 y(L)) / (EI beta^3) = 0
                [(-c + mu * s) / (1 + mu), (s + mu * c) / (1 + mu), 1.0, ex * (mu - 1) / (1 + mu)],
            ]
        )
        return float(np.linalg.det(rows))

    f = np.vectorize(det)
    return _omega(p, _roots(f, k))
