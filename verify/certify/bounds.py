"""Printed numbers never overstate a proof: bounds rounded outward to the printed digits.

Every bound a certificate text or table prints goes through :func:`up` (an
upper bound: gamma, an L2 gain, the shortage nu*, a sector's upper end, a
Lipschitz radius) or :func:`down` (a lower bound: rho, a margin, an invariant
level, a sector's lower end, a decay rate). Each returns a :class:`Printed`:
the text, formatted like ``f"{x:.{digits}g}"``, and its exact rational value,
which is on the safe side of ``x`` (``up(x).value >= x``, ``down(x).value <= x``,
exactly). The proof re-checks (:mod:`verify.certify.proofs`) substitute that exact value
into the certificate, so what is printed is what was proved.

The text is written from the decimal digits (as ``%.{digits}g`` would print the
value) and :func:`parse` gives back the exact decimal.

Examples
--------
>>> up(0.0193892653066996, 8).text, down(0.0193892653066996, 8).text
('0.019389266', '0.019389265')
>>> down(-0.1436563656918, 6).text, up(0.1436563656918, 6).text
('-0.143657', '0.143657')
>>> up(0.5, 6).text, parse("0.5")
('0.5', Fraction(1, 2))
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction
from typing import Any

__all__ = ["Printed", "up", "down", "parse", "as_fraction", "float_above", "float_below",
           "qsr_l2_gain"]

_NUMBER = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?$")


@dataclass(frozen=True)
class Printed:
    """A printed bound and the exact rational it stands for.

    Attributes
    ----------
    text : str
        As printed (``"0.019389266"``, ``"inf"``, ``"none"``).
    value : Fraction or None
        Its exact value; None for ``"inf"``, ``"nan"`` and ``"none"``.
    """

    text: str
    value: Fraction | None

    def __str__(self) -> str:
        return self.text

    def __format__(self, spec: str) -> str:
        return format(self.text, spec)


def as_fraction(x: Any) -> Fraction:
    """The exact rational value of a finite float, int, Fraction or flint fmpq.

    Raises
    ------
    ValueError
        For NaN or infinity.
    """
    if isinstance(x, Fraction):
        return x
    if isinstance(x, int) and not isinstance(x, bool):
        return Fraction(x)
    if hasattr(x, "p") and hasattr(x, "q") and not isinstance(x, float):  # flint.fmpq
        return Fraction(int(x.p), int(x.q))
    xf = float(x)
    if not math.isfinite(xf):
        raise ValueError(f"cannot take the exact value of non-finite {x!r}")
    return Fraction(xf)


def _round(x: Fraction, digits: int, upward: bool) -> Fraction:
    """The ``digits``-significant-digit decimal on the given side of ``x`` (nearest such)."""
    if x == 0:
        return Fraction(0)
    e = math.floor(math.log10(abs(float(x)))) if abs(float(x)) > 0 else -400
    # log10 of the float may be off by one near powers of ten: fix the exponent exactly
    while abs(x) >= Fraction(10) ** (e + 1):
        e += 1
    while abs(x) < Fraction(10) ** e:
        e -= 1
    unit = Fraction(10) ** (e - digits + 1)
    k = x / unit
    n = math.ceil(k) if upward else math.floor(k)
    return n * unit


def _text(v: Fraction, digits: int) -> str:
    """``v`` (a decimal with at most ``digits`` significant digits) as ``%.{digits}g`` prints it.

    Written from the decimal digits themselves (not through a float, which subnormals
    would round): fixed notation for decimal exponents -4 <= E < digits, else
    ``d.ddde+XX``; trailing zeros dropped.
    """
    if v == 0:
        return "0"
    sign = "-" if v < 0 else ""
    a = abs(v)
    k = 0
    while a.denominator != 1:
        a *= 10
        k -= 1
    n = a.numerator
    while n % 10 == 0:
        n //= 10
        k += 1
    m = str(n)
    if len(m) > digits:  # pragma: no cover - _round never gives more
        raise ValueError(f"{v} has more than {digits} significant digits")
    E = len(m) - 1 + k
    if -4 <= E < digits:
        if k >= 0:
            body = m + "0" * k
        elif -k < len(m):
            body = m[:k] + "." + m[k:]
        else:
            body = "0." + "0" * (-k - len(m)) + m
        return sign + body
    mant = m[0] + ("." + m[1:] if len(m) > 1 else "")
    return f"{sign}{mant}e{'-' if E < 0 else '+'}{abs(E):02d}"


def _bound(x: Any, digits: int, upward: bool) -> Printed:
    if not (isinstance(digits, int) and 1 <= digits <= 15):
        raise ValueError(f"digits must be an int in [1, 15], got {digits!r}")
    if x is None:
        return Printed("none", None)
    if isinstance(x, float) and math.isnan(x):
        return Printed("nan", None)
    if isinstance(x, float) and math.isinf(x):
        return Printed("inf" if x > 0 else "-inf", None)
    v = _round(as_fraction(x), digits, upward)
    return Printed(_text(v, digits), v)


def up(x: Any, digits: int = 6) -> Printed:
    """The smallest ``digits``-significant-digit decimal >= ``x``, printed and exact.

    Parameters
    ----------
    x : float, int, Fraction, fmpq or None
        NaN, +-inf and None print as ``"nan"``, ``"inf"``/``"-inf"``, ``"none"``.
    digits : int
        Significant digits, 1..15.
    """
    return _bound(x, digits, True)


def down(x: Any, digits: int = 6) -> Printed:
    """The largest ``digits``-significant-digit decimal <= ``x``, printed and exact (see :func:`up`)."""
    return _bound(x, digits, False)


def parse(text: str) -> Fraction:
    """The exact value of a printed decimal (``"0.019389266"``, ``"-1.5e-07"``).

    Raises
    ------
    ValueError
        If ``text`` is not a finite decimal number.
    """
    t = str(text).strip()
    if not _NUMBER.match(t):
        raise ValueError(f"expected a decimal number, found {text!r}")
    return Fraction(Decimal(t))


def float_above(q: Fraction) -> float:
    """The smallest binary64 float >= ``q``."""
    f = float(q)
    if Fraction(f) < q:
        f = math.nextafter(f, math.inf)
    return f


def float_below(q: Fraction) -> float:
    """The largest binary64 float <= ``q``."""
    f = float(q)
    if Fraction(f) > q:
        f = math.nextafter(f, -math.inf)
    return f


def qsr_l2_gain(rho: Fraction, nu: Fraction, digits: int = 6) -> Printed:
    """Upper bound on the L2 gain (1 + sqrt(1 + 4 rho nu)) / (2 rho) of a QSR certificate, printed up.

    Evaluated in ball arithmetic from the exact (printed) rho and nu, so the
    printed gain is >= the gain that the proved rho implies. ``inf`` for rho <= 0.
    """
    from flint import arb, ctx, fmpq

    rho, nu = Fraction(rho), Fraction(nu)
    if rho <= 0:
        return up(float("inf"), digits)
    old = ctx.prec
    ctx.prec = 128
    try:
        R, N = arb(fmpq(rho.numerator, rho.denominator)), arb(fmpq(nu.numerator, nu.denominator))
        g = (1 + (1 + 4 * R * N).sqrt()) / (2 * R)
        m, e = g.upper().man_exp()
    finally:
        ctx.prec = old
    return up(Fraction(int(m)) * Fraction(2) ** int(e), digits)
