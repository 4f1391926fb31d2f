"""The sector of the paper's exponential disturbance term and the invariant region of a regional certificate."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["exp_term_sector", "invariant_level"]


def exp_term_sector(b: float, r: float, alpha_lo: float, alpha_hi: float) -> tuple[float, float]:
    """Sector [k1, k2] of phi(v) = b (exp(-alpha v) - 1 + alpha v) on |v| <= r, all alpha.

    phi is d minus its linearisation at v = 0 (eq. 4 vs eq. 18). For fixed
    v, phi(v)/v is convex in alpha for v > 0 and concave for v < 0, and
    (exp(-u) - 1 + u)/u is increasing in u, so the extremes are at v = +-r and
    the alpha endpoints (and alpha = 0, where phi = 0):

        k2 = max_{alpha in {lo, hi}} b (exp(-alpha r) - 1 + alpha r) / r   (>= 0)
        k1 = min_{alpha in {lo, hi}} -b (exp(alpha r) - 1 - alpha r) / r  (<= 0)

    With b = 0.2, alpha in [-1, 1], r = 1: k2 = -k1 = 0.2 (e - 2) = 0.14366.
    """
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"region half-width r must be positive and finite, found {r!r}")
    vals_hi = [b * (math.exp(-a * r) - 1 + a * r) / r for a in (alpha_lo, alpha_hi)]
    vals_lo = [-b * (math.exp(a * r) - 1 - a * r) / r for a in (alpha_lo, alpha_hi)]
    return min(0.0, *vals_lo), max(0.0, *vals_hi)


def invariant_level(P: np.ndarray, c_row: np.ndarray, r: float) -> float:
    """Largest level l with {z : z'Pz <= l} inside {|c_row z| <= r}: l = r^2 / (c P^-1 c')."""
    c = np.asarray(c_row, dtype=float).reshape(1, -1)
    return float(r**2 / (c @ np.linalg.solve(P, c.T))[0, 0])
