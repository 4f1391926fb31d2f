"""Matrices affine in alpha on an interval, given by their values at its two ends (written once).

The linearised loop depends on alpha only through the rate coefficient c - b alpha of the
disturbance (eq. 18), so every matrix of it is affine in alpha: the closed-loop builder
(:func:`design.controllers.closed_loop_affine`), the LMI polytopes (:mod:`verify.certify.lmi.family`),
the guardian map (:mod:`verify.certify.robust`) and the norms over alpha (:mod:`verify.certify.gain_bound`)
all interpolate between the ends here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["interpolate", "coefficients"]


def interpolate(m_lo: Any, m_hi: Any | None, alpha: float, alpha_lo: float, alpha_hi: float) -> np.ndarray:
    """M(alpha) = (1 - s) M(alpha_lo) + s M(alpha_hi), s = (alpha - alpha_lo) / (alpha_hi - alpha_lo).

    ``m_hi = None`` (a constant matrix) or a degenerate interval gives a copy of ``m_lo``.

    Examples
    --------
    >>> interpolate(np.array([0.0, 2.0]), np.array([4.0, 2.0]), 0.5, -1.0, 1.0)
    array([3., 2.])
    """
    if m_hi is None or alpha_hi == alpha_lo:
        return np.array(m_lo, dtype=float, copy=True)
    s = (alpha - alpha_lo) / (alpha_hi - alpha_lo)
    return (1 - s) * m_lo + s * m_hi


def coefficients(m_lo: Any, m_hi: Any, alpha_lo: float, alpha_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M0, M1)`` with ``M(alpha) = M0 + alpha M1`` through the two end values.

    Examples
    --------
    >>> coefficients(np.array([0.0]), np.array([4.0]), -1.0, 1.0)
    (array([2.]), array([2.]))
    """
    m1 = (m_hi - m_lo) / (alpha_hi - alpha_lo)
    return m_lo - alpha_lo * m1, m1
