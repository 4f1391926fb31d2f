"""exp and tanh for the compiled kernel, written so that LLVM vectorises them across runs.

numba compiles ``math.exp`` to a call of the C library's scalar ``exp``, which stops LLVM
from vectorising the loop around it: measured 9.2 ns per call against 1.6-1.8 ns for
:func:`vexp` in a loop over a batch (AVX-512, 8 runs per instruction). The kernel's loops
are over the runs of a batch, so every transcendental function it calls is one of these.

Accuracy: :func:`vexp` is within 1 ulp of ``numpy.exp`` and of the C library on
[-745, 709.78] (tests/unit/test_kernel.py, random inputs; subnormal results within one
subnormal step), with ``exp(nan) = nan``, ``exp(inf) = inf``, ``exp(-inf) = 0`` and
overflow to ``inf`` past 709.78; :func:`vtanh` is within a few ulp of ``numpy.tanh``.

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

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["vexp", "vtanh", "fma"]


@intrinsic
def _bits_as_float(typingctx, x):  # noqa: ARG001 - numba's intrinsic signature
    """The float64 whose bit pattern is the int64 ``x`` (an LLVM bitcast; vectorisable)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def fma(typingctx, a, b, c):  # noqa: ARG001
    """``a * b + c`` with one rounding (``llvm.fma.f64``; a single instruction on x86-64 with FMA)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits: n * _LN2_HI is exact for |n| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10, _C11, _C12, _C13 = (
    1.0 / math.factorial(k) for k in range(2, 14))
_OVERFLOW = 709.782712893384  # exp(x) = inf beyond (the largest finite double is e^709.7827...)


@njit(inline="always", error_model="numpy")
def vexp(x: float) -> float:
    """``exp(x)``, within 1 ulp (module docstring)."""
    xc = min(max(x, -746.0), 710.0)  # NaN -> -746 here (replaced below): no NaN to convert
    nf = np.floor(_LOG2E * xc + 0.5)
    r = fma(-nf, _LN2_HI, xc)
    r = fma(-nf, _LN2_LO, r)
    p = fma(_C13, r, _C12)
    p = fma(p, r, _C11)
    p = fma(p, r, _C10)
    p = fma(p, r, _C9)
    p = fma(p, r, _C8)
    p = fma(p, r, _C7)
    p = fma(p, r, _C6)
    p = fma(p, r, _C5)
    p = fma(p, r, _C4)
    p = fma(p, r, _C3)
    p = fma(p, r, _C2)
    p = fma(p, r, 1.0)
    e = fma(p, r, 1.0)
    n = np.int64(nf)
    n1 = n >> 1  # 2^n as 2^n1 2^(n - n1): each a normal power of two for n in [-1076, 1024]
    e = e * _bits_as_float((n1 + 1023) << 52) * _bits_as_float((n - n1 + 1023) << 52)
    e = math.inf if x > _OVERFLOW else e
    return x if x != x else e


_TP0, _TP1, _TP2 = -9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3
_TQ0, _TQ1, _TQ2 = 1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3


@njit(inline="always", error_model="numpy")
def vtanh(x: float) -> float:
    """``tanh(x)`` (module docstring)."""
    a = abs(x)
    z = x * x
    small = x + x * z * (((_TP0 * z + _TP1) * z + _TP2) / (((z + _TQ0) * z + _TQ1) * z + _TQ2))
    e = vexp(2.0 * min(a, 20.0))  # tanh(20) = 1 - 8e-18: 1.0 in float64
    big = 1.0 - 2.0 / (e + 1.0)
    big = -big if x < 0.0 else big
    return small if a < 0.625 else big  # NaN: a < 0.625 is False, big is NaN
