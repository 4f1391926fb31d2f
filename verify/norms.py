"""System norms that do not lie: a stability-checked H-infinity norm and the L-infinity norm.

``control.norm(G, 'inf')`` computes the **L-infinity** norm
``sup_w sigma_max(G(jw))`` whatever the poles: it returns 1.0 for
``1/(s - 1)`` and a finite number for the paper's eq. 30 plant
``s / (s^2 + 0.2 alpha - 0.02)``, which is never asymptotically stable.
The H-infinity norm is the L-infinity norm *of a stable system* (the norm
in the Hardy space of functions analytic in Re s > 0); for an unstable
system it is infinite. :func:`hinf_norm` therefore checks the poles first.

Stability is decided on a minimal realisation (``control.minreal``, slycot
``tb01pd``), so an uncontrollable or unobservable mode does not count: the
H-infinity norm is a property of the transfer function. A pole ``p`` counts
as asymptotically stable when

    Re p < -stab_tol * max(1, |p|),     stab_tol = 1e-9 by default,

i.e. a relative tolerance for fast poles and an absolute one (1e-9 1/s) for
slow ones. Internal stability of a particular realisation (hidden modes
included) is what :mod:`verify.lmi` certifies.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import control
import numpy as np

__all__ = [
    "SystemDimensionError",
    "NotAsymptoticallyStableError",
    "STAB_TOL",
    "NORM_RTOL",
    "as_statespace",
    "check_matrices",
    "minimal_poles",
    "StabilityReport",
    "stability_report",
    "is_asymptotically_stable",
    "hinf_norm",
    "linf_norm",
]

#: Default relative tolerance of the pole test (see module docstring).
STAB_TOL = 1e-9
#: Default relative accuracy requested from ``control.norm``.
NORM_RTOL = 1e-10
_METHODS = ("slycot", "scipy")


class SystemDimensionError(ValueError):
    """A system matrix is not square, has inconsistent dimensions or is not finite."""


class NotAsymptoticallyStableError(ValueError):
    """The system has a pole with Re p >= -tol: its H-infinity norm is infinite.

    Attributes
    ----------
    pole : complex
        The least stable pole of the minimal realisation.
    """

    def __init__(self, message: str, pole: complex):
        super().__init__(message)
        self.pole = pole


def check_matrices(A, B, C, D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(A, B, C, D)`` as float arrays after checking shapes and finiteness.

    Parameters
    ----------
    A : array_like, (n, n)
    B : array_like, (n, m)
    C : array_like, (p, n)
    D : array_like, (p, m)

    Raises
    ------
    SystemDimensionError
        With *expected X, found Y* if a shape is wrong or an entry is NaN/inf.
    """
    mats = {}
    for name, M in zip("ABCD", (A, B, C, D), strict=True):
        try:
            arr = np.asarray(M, dtype=float)
        except (TypeError, ValueError) as exc:
            raise SystemDimensionError(f"{name} is not a real matrix: {exc}") from exc
        if arr.ndim != 2:
            raise SystemDimensionError(f"{name} must be 2-D, found shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise SystemDimensionError(f"{name} has non-finite entries (NaN or inf)")
        mats[name] = arr
    A, B, C, D = (mats[k] for k in "ABCD")
    n = A.shape[0]
    if A.shape != (n, n):
        raise SystemDimensionError(f"A must be square, found shape {A.shape}")
    m, p = B.shape[1], C.shape[0]
    if B.shape[0] != n:
        raise SystemDimensionError(f"B must have {n} rows (A is {n}x{n}), found shape {B.shape}")
    if C.shape[1] != n:
        raise SystemDimensionError(f"C must have {n} columns (A is {n}x{n}), found shape {C.shape}")
    if D.shape != (p, m):
        raise SystemDimensionError(f"D must have shape ({p}, {m}), found {D.shape}")
    return A, B, C, D


def as_statespace(sys) -> control.StateSpace:
    """Validate ``sys`` and return it as a continuous-time ``control.StateSpace``.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time LTI system.

    Raises
    ------
    TypeError
        If ``sys`` is not an LTI system of python-control.
    ValueError
        If ``sys`` is discrete-time.
    SystemDimensionError
        If its matrices are inconsistent or not finite.
    """
    if isinstance(sys, control.TransferFunction):
        for arr in list(np.ravel(sys.num_array)) + list(np.ravel(sys.den_array)):
            if not np.all(np.isfinite(np.asarray(arr, dtype=float))):
                raise SystemDimensionError("transfer function has non-finite coefficients")
        sys = control.ss(sys)
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"expected control.StateSpace or TransferFunction, found {type(sys).__name__}")
    if not sys.isctime(strict=True):
        raise ValueError(f"expected a continuous-time system (dt = 0), found dt = {sys.dt!r}")
    check_matrices(sys.A, sys.B, sys.C, sys.D)
    return sys


def _minimal(sys: control.StateSpace) -> control.StateSpace:
    if sys.nstates == 0:
        return sys
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return control.minreal(sys, verbose=False)


def minimal_poles(sys) -> np.ndarray:
    """Poles of a minimal realisation of ``sys`` (slycot ``tb01pd``, default rank tolerance).

    Returns
    -------
    ndarray of complex, (n_min,)
    """
    mini = _minimal(as_statespace(sys))
    if mini.nstates == 0:
        return np.zeros(0, dtype=complex)
    return np.linalg.eigvals(mini.A)


@dataclass(frozen=True)
class StabilityReport:
    """Outcome of the pole test.

    Attributes
    ----------
    stable : bool
        Every pole of the minimal realisation satisfies Re p < -stab_tol max(1, |p|).
    worst_pole : complex or None
        The pole with the largest ``Re p / max(1, |p|)`` (None for a static gain).
    n_minimal : int
        Order of the minimal realisation.
    """

    stable: bool
    worst_pole: complex | None
    n_minimal: int


def stability_report(sys, *, stab_tol: float = STAB_TOL) -> StabilityReport:
    """Decide asymptotic stability of ``sys`` on a minimal realisation.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
    stab_tol : float
        Relative tolerance of the pole test (module docstring), > 0.
    """
    if not (isinstance(stab_tol, (int, float)) and math.isfinite(stab_tol) and stab_tol > 0):
        raise ValueError(f"stab_tol must be a positive finite number, found {stab_tol!r}")
    p = minimal_poles(sys)
    if p.size == 0:
        return StabilityReport(True, None, 0)
    score = p.real / np.maximum(1.0, np.abs(p))
    k = int(np.argmax(score))
    return StabilityReport(bool(score[k] < -stab_tol), complex(p[k]), int(p.size))


def is_asymptotically_stable(sys, *, stab_tol: float = STAB_TOL) -> bool:
    """True if every pole of a minimal realisation has Re p < -stab_tol max(1, |p|)."""
    return stability_report(sys, stab_tol=stab_tol).stable


def _check_method(method: str) -> str:
    if method not in _METHODS:
        raise ValueError(f"method must be one of {', '.join(map(repr, _METHODS))}, found {method!r}")
    return method


def hinf_norm(
    sys,
    *,
    method: str = "slycot",
    rtol: float = NORM_RTOL,
    stab_tol: float = STAB_TOL,
    on_unstable: str = "raise",
) -> float:
    """H-infinity norm of an asymptotically stable continuous-time system.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
    method : {"slycot", "scipy"}
        Passed to ``control.norm`` (slycot ``ab13dd`` or python-control's
        Hamiltonian bisection); pinned, never python-control's default choice.
    rtol : float
        Relative accuracy requested from ``control.norm``.
    stab_tol : float
        Tolerance of the pole test (module docstring).
    on_unstable : {"raise", "inf"}
        What to do when a pole of the minimal realisation has Re p >= -tol.

    Returns
    -------
    float
        ``sup_w sigma_max(G(jw))``, or ``math.inf`` for an unstable system with
        ``on_unstable="inf"``.

    Raises
    ------
    NotAsymptoticallyStableError
        If the system is not asymptotically stable and ``on_unstable="raise"``;
        ``control.norm`` would return the L-infinity norm instead.
    SystemDimensionError, TypeError, ValueError
        For an invalid system or argument.

    Examples
    --------
    >>> import control
    >>> round(hinf_norm(control.tf([1], [1, 4])), 6)
    0.25
    >>> hinf_norm(control.tf([1], [1, -1]), on_unstable="inf")
    inf
    """
    _check_method(method)
    if on_unstable not in ("raise", "inf"):
        raise ValueError(f"on_unstable must be 'raise' or 'inf', found {on_unstable!r}")
    ss = as_statespace(sys)
    rep = stability_report(ss, stab_tol=stab_tol)
    if not rep.stable:
        if on_unstable == "inf":
            return math.inf
        raise NotAsymptoticallyStableError(
            f"system is not asymptotically stable: pole {rep.worst_pole:.6g} has "
            f"Re p >= -{stab_tol:g} max(1, |p|); its H-infinity norm is infinite "
            "(control.norm would return the L-infinity norm)",
            rep.worst_pole,
        )
    mini = _minimal(ss)
    if mini.nstates == 0:
        return float(np.linalg.norm(mini.D, 2)) if mini.D.size else 0.0
    return float(control.norm(mini, "inf", tol=rtol, method=method, print_warning=False))


def linf_norm(sys, *, method: str = "slycot", rtol: float = NORM_RTOL,
              axis_tol: float = STAB_TOL) -> float:
    """L-infinity norm ``sup_w sigma_max(G(jw))`` of a continuous-time system.

    Unlike :func:`hinf_norm` this accepts unstable systems (it is what
    ``control.norm(G, 'inf')`` computes). A pole of the minimal realisation
    with ``|Re p| <= axis_tol max(1, |p|)`` lies on the imaginary axis and
    makes the norm infinite.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
    method : {"slycot", "scipy"}
    rtol : float
        Relative accuracy requested from ``control.norm``.
    axis_tol : float
        Relative tolerance of the imaginary-axis test.

    Examples
    --------
    >>> import control
    >>> round(linf_norm(control.tf([1], [1, -1])), 6)
    1.0
    """
    _check_method(method)
    ss = as_statespace(sys)
    mini = _minimal(ss)
    if mini.nstates == 0:
        return float(np.linalg.norm(mini.D, 2)) if mini.D.size else 0.0
    p = np.linalg.eigvals(mini.A)
    if np.any(np.abs(p.real) <= axis_tol * np.maximum(1.0, np.abs(p))):
        return math.inf
    return float(control.norm(mini, "inf", tol=rtol, method=method, print_warning=False))
