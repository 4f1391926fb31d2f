"""Arithmetic backends of the LMI condition builders (:mod:`verify.certify.lmi.conditions`).

The same builder code runs on numpy floats (:class:`FloatOps`, the float
re-check), on cvxpy expressions (:class:`CvxOps`, posing the problem) and on
exact rationals (:class:`verify.certify.exact.ExactOps`, the proof).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

__all__ = ["FloatOps", "CvxOps"]


class FloatOps:
    """numpy backend of the condition builders."""

    @staticmethod
    def const(x) -> np.ndarray:
        return np.asarray(x, dtype=float)

    @staticmethod
    def eye(n: int) -> np.ndarray:
        return np.eye(n)

    @staticmethod
    def zeros(r: int, c: int) -> np.ndarray:
        return np.zeros((r, c))

    @staticmethod
    def bmat(rows) -> np.ndarray:
        return np.block([[np.asarray(b, dtype=float) for b in row] for row in rows])

    @staticmethod
    def inv(M) -> np.ndarray:
        return np.linalg.inv(np.asarray(M, dtype=float))


class CvxOps(FloatOps):
    """cvxpy backend: data stay numpy, decision variables are cvxpy expressions."""

    @staticmethod
    def bmat(rows):
        return cp.bmat([list(row) for row in rows])
