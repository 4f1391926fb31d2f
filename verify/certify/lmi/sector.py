"""The sector of the paper's exponential disturbance term and the invariant region of a regional certificate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from verify.certify import bounds

__all__ = ["exp_term_sector", "exp_term_sector_exact", "invariant_level", "Sector", "printed_sector"]

#: Working precision of the interval evaluation of the sector [bits].
_PREC = 128


def _check_region(r: float) -> None:
    if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
        raise ValueError(f"region half-width r must be positive and finite, found {r!r}")


def _arb_endpoint(x, upper: bool) -> Fraction:
    """An exact rational endpoint of the arb ball ``x`` (its upper or lower end)."""
    m, e = (x.upper() if upper else x.lower()).man_exp()
    m, e = int(m), int(e)
    return Fraction(m) * (Fraction(2) ** e)


def exp_term_sector_exact(b: float, r: float, alpha_lo: float, alpha_hi: float
                          ) -> tuple[Fraction, Fraction]:
    """Rigorous rational bounds (k1, k2) with k1 <= the sector's lower end and k2 >= its upper end.

    The sector of :func:`exp_term_sector`, each candidate evaluated in ball
    (interval) arithmetic (python-flint ``arb``, 128-bit midpoints) from the exact
    binary values of ``b``, ``r`` and the alpha ends; ``k2`` is the upper end of
    the largest ball, ``k1`` the lower end of the smallest, so
    ``k1 <= min phi(v)/v`` and ``k2 >= max phi(v)/v`` hold exactly.
    """
    from flint import arb, ctx

    _check_region(r)
    old = ctx.prec
    ctx.prec = _PREC
    try:
        B, R = arb(float(b)), arb(float(r))
        hi = [Fraction(0)]
        lo = [Fraction(0)]
        for a in (float(alpha_lo), float(alpha_hi)):
            A = arb(a)
            hi.append(_arb_endpoint(B * ((-A * R).exp() - 1 + A * R) / R, True))
            lo.append(_arb_endpoint(-B * ((A * R).exp() - 1 - A * R) / R, False))
    finally:
        ctx.prec = old
    return min(lo), max(hi)


def exp_term_sector(b: float, r: float, alpha_lo: float, alpha_hi: float) -> tuple[float, float]:
    """Sector [k1, k2] of phi(v) = b (exp(-alpha v) - 1 + alpha v) on |v| <= r, all alpha.

    phi is d minus its linearisation at v = 0 (eq. 4 vs eq. 18). For fixed
    v, phi(v)/v is convex in alpha for v > 0 and concave for v < 0, and
    (exp(-u) - 1 + u)/u is increasing in u, so the extremes are at v = +-r and
    the alpha endpoints (and alpha = 0, where phi = 0):

        k2 = max_{alpha in {lo, hi}} b (exp(-alpha r) - 1 + alpha r) / r   (>= 0)
        k1 = min_{alpha in {lo, hi}} -b (exp(alpha r) - 1 - alpha r) / r  (<= 0)

    With b = 0.2, alpha in [-1, 1], r = 1: k2 = -k1 = 0.2 (e - 2) = 0.14366.

    Returns floats rounded *outward*: ``k1`` the largest float <= the rigorous
    lower bound of :func:`exp_term_sector_exact`, ``k2`` the smallest float >= its
    upper bound, so [k1, k2] contains the true sector exactly (a float evaluation
    can land one rounding inside it).
    """
    from verify.certify.bounds import float_above, float_below

    lo, hi = exp_term_sector_exact(b, r, alpha_lo, alpha_hi)
    return float_below(lo), float_above(hi)


def invariant_level(P: np.ndarray, c_row: np.ndarray, r: float) -> float:
    """Largest level l with {z : z'Pz <= l} inside {|c_row z| <= r}: l = r^2 / (c P^-1 c')."""
    c = np.asarray(c_row, dtype=float).reshape(1, -1)
    return float(r**2 / (c @ np.linalg.solve(P, c.T))[0, 0])


@dataclass(frozen=True)
class Sector:
    """A sector as posed to the LMI and as printed.

    ``k1_printed <= k1`` and ``k2 <= k2_printed`` exactly: the printed sector (what a
    text claims the certificate covers) contains the posed one (floats, e.g.
    :func:`exp_term_sector`'s rigorous ends). The LMI is solved on the posed floats;
    the exact check substitutes the printed ends (:attr:`printed_exact`), so it proves
    the printed claim.
    """

    k1_printed: bounds.Printed
    k2_printed: bounds.Printed
    k1: float
    k2: float

    @property
    def posed_exact(self) -> dict[str, Fraction]:
        """The exact product and sum of the posed (float) ends."""
        return {"k1k2": Fraction(self.k1) * Fraction(self.k2),
                "k1pk2": Fraction(self.k1) + Fraction(self.k2)}

    @property
    def printed_exact(self) -> dict[str, Fraction]:
        """The exact product and sum of the printed ends (what the proof substitutes)."""
        p1, p2 = self.k1_printed.value, self.k2_printed.value
        return {"k1k2": p1 * p2, "k1pk2": p1 + p2}


def printed_sector(k1: float, k2: float, digits: int = 6) -> Sector:
    """The sector [k1, k2] (posed as given) with its ends printed outward to ``digits``."""
    return Sector(bounds.down(k1, digits), bounds.up(k2, digits), float(k1), float(k2))
