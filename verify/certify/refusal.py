"""Why a certificate does not hold: the failing condition and the alpha where it fails (issue 19).

A solver's status over an alpha interval ("solver_error", "infeasible") says that no
certificate was found, not why. :func:`explain` adds what can be said independently:

1. the loop itself is not asymptotically stable at some alpha of a grid (the spectral
   abscissa of ``A(alpha)``, named with the alpha of its maximum): no certificate of any
   kind can exist there;
2. otherwise the same condition is posed at single alphas (the interval's ends and its
   centre, each a degenerate polytope): one that fails there is named with its own
   reason -- no sub-interval, however small, can hold at that alpha; if every single
   alpha holds, the reason says so (then only the common storage over the interval is
   missing: a parameter-dependent or split certificate may exist).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from design import interrupts

__all__ = ["unstable_alpha", "pointwise", "explain", "SINGLE_ALPHAS"]

#: Points (fractions of the interval) where a failing condition is posed alone.
SINGLE_ALPHAS = (0.0, 1.0, 0.5)


def unstable_alpha(A_of: Callable[[float], np.ndarray], lo: float, hi: float, n: int = 41) -> str:
    """``"the loop is not asymptotically stable at alpha = ..."`` or ``""`` (a float diagnostic)."""
    from verify.certify.truncation import spectral_abscissa_scan

    try:
        worst, a, _, _ = spectral_abscissa_scan(A_of, lo, hi, n if hi > lo else 1)
    except (ValueError, np.linalg.LinAlgError):
        return ""
    if worst >= 0:
        return (f"the loop is not asymptotically stable at alpha = {a:.6g} (spectral abscissa "
                f"{worst:.3g} 1/s): no certificate can hold there")
    return ""


def pointwise(holds_at: Callable[[float], tuple[bool, str]], lo: float, hi: float,
              fractions: tuple[float, ...] = SINGLE_ALPHAS) -> str:
    """Pose the condition at single alphas; name the first that fails, or say none did."""
    seen = []
    for f in fractions:
        a = lo + f * (hi - lo)
        if a in seen:
            continue
        seen.append(a)
        try:
            ok, why = holds_at(a)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            interrupts.raise_if_signalled()  # a signal a library turned into an error
            ok, why = False, f"{type(exc).__name__}: {exc}"
        if not ok:
            return f"it fails at alpha = {a:.6g} alone ({why})"
    pts = ", ".join(f"{a:g}" for a in seen)
    return (f"it holds at each of alpha = {pts} alone: what is missing is one storage common to "
            "the whole interval")


def explain(reason: str, *, lo: float, hi: float, A_of: Callable[[float], np.ndarray] | None = None,
            holds_at: Callable[[float], tuple[bool, str]] | None = None) -> str:
    """``reason`` followed by the independent diagnosis (module docstring)."""
    parts = [reason] if reason else []
    if A_of is not None:
        why = unstable_alpha(A_of, lo, hi)
        if why:
            return "; ".join(parts + [why])
    if holds_at is not None and math.isfinite(lo) and math.isfinite(hi):
        parts.append(pointwise(holds_at, lo, hi))
    return "; ".join(parts)
