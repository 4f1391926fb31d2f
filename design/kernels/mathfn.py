"""exp and tanh of the compiled kernel (``vexp``, ``vtanh`` in kernel.c): their constants.

The C library's scalar ``exp`` is a call the compiler cannot vectorise; the kernel's loops are
over the runs of a batch, so every transcendental function it calls is written out in
kernel.c, with the constants defined here (:data:`C_CONSTANTS`, compiled in as hexadecimal
floats by :mod:`design.kernels.build`: one owner, exact).

Accuracy: ``vexp`` is within 1 ulp of ``numpy.exp`` and of the C library on
[-745, 709.78] (tests/unit/test_kernel.py, random inputs; subnormal results within one
subnormal step), with ``exp(nan) = nan``, ``exp(inf) = inf``, ``exp(-inf) = 0`` and
overflow to ``inf`` past 709.78; ``vtanh`` is within a few ulp of ``numpy.tanh``.

Method: ``x = n ln 2 + r`` with ``|r| <= ln 2 / 2`` (Cody-Waite, two-part ln 2), the degree-13
Taylor polynomial of ``exp(r)`` by Horner's rule with fused multiply-adds (truncation
error below 5e-18 relative), and ``2^n`` applied as two exact powers of two built from
their bits, so subnormal results are formed by one rounding. ``tanh``: Cephes' rational
approximation ``x + x^3 P(x^2) / Q(x^2)`` for ``|x| < 0.625`` and ``1 - 2 / (exp(2|x|) + 1)``
beyond (S. L. Moshier, Cephes Math Library, tanh.c), both evaluated and one selected, so
the loop has no branch.
"""

from __future__ import annotations

import math

__all__ = ["C_CONSTANTS"]

_C = {f"EXP_C{k}": 1.0 / math.factorial(k) for k in range(2, 14)}

#: Name -> value of every constant of kernel.c's exp and tanh.
C_CONSTANTS = {
    "EXP_LOG2E": 1.4426950408889634,
    "EXP_LN2_HI": 6.93147180369123816490e-01,  # ln 2 to 32 bits: n * hi is exact for |n| < 2^20
    "EXP_LN2_LO": 1.90821492927058770002e-10,
    **_C,
    "EXP_OVERFLOW": 709.782712893384,  # exp(x) = inf beyond (the largest finite double is e^709.7827...)
    # Cephes tanh.c: x + x^3 P(x^2) / Q(x^2) for |x| < 0.625
    "TANH_P0": -9.64399179425052238628e-1, "TANH_P1": -9.92877231001918586564e1,
    "TANH_P2": -1.61468768441708447952e3,
    "TANH_Q0": 1.12811678491632931402e2, "TANH_Q1": 2.23548839060100448583e3,
    "TANH_Q2": 4.84406305325125486048e3,
}
