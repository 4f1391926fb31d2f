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
included) is what :mod:`verify.certify.lmi` certifies.

Two methods compute the peak ``sup_w sigma_max(G(jw))``: ``"slycot"``
(SLICOT ``ab13dd`` through ``control.norm``) and ``"scipy"``, our own
Bruinsma-Steinbuch iteration (:func:`peak_gain`). python-control's own
``method="scipy"`` is not used: it decides "eigenvalue on the imaginary axis"
with ``np.isclose(Re, 0)``, an absolute 1e-8, and so stops early on a lightly
damped resonance (4.9985e6 instead of 5e6 for 1/(s^2 + 2e-7 s + 1)); it
returns a bisection midpoint below the peak; and it builds ``gamma^2 I - D'D``
with the wrong identity for a non-square system.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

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
    "SupNorm",
    "sup_hinf_norm",
    "linf_norm",
    "peak_gain",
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
    # python-control gives a static gain dt = None ("timebase unspecified"): its
    # norm is sigma_max(D) in either timebase, so it is accepted as it is.
    if sys.dt is None and sys.nstates > 0:
        raise ValueError(
            f"expected a continuous-time system (dt = 0), found dt = None (timebase unspecified) for a "
            f"system with {sys.nstates} state(s); its norm differs between continuous and discrete time: "
            "build it with dt=0"
        )
    if sys.dt is not None and not sys.isctime(strict=True):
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


#: Iterations of the Bruinsma-Steinbuch loop; it converges quadratically, in a
#: handful, and stops earlier once the Hamiltonian test finds no larger gain.
_BS_MAX_ITER = 60
#: |Re lambda| <= _AXIS_TOL max(1, |lambda|) counts as "on the imaginary axis" in
#: the Hamiltonian test. Generous on purpose: a false "on the axis" only adds a
#: frequency at which the gain is evaluated (a lower bound, never wrong), while a
#: missed crossing would stop the iteration below the peak.
_AXIS_TOL = 1e-6


def _gain(A, B, C, D, w: float) -> float:
    """sigma_max(C (jw I - A)^-1 B + D) at one frequency w [rad/s]."""
    n = A.shape[0]
    G = C @ scipy.linalg.solve(1j * w * np.eye(n) - A, B) + D
    return float(np.linalg.norm(G, 2))


def _crossings(A, B, C, D, gamma: float) -> np.ndarray:
    """Frequencies w >= 0 where sigma(G(jw)) may equal ``gamma`` (> sigma_max(D)).

    They are the imaginary eigenvalues jw of the Hamiltonian matrix
    (Boyd, Balakrishnan & Kabamba 1989; Bruinsma & Steinbuch 1990)::

        H = [[A + B R^-1 D'C,           B R^-1 B'          ],
             [-C'(I_p + D R^-1 D')C,   -(A + B R^-1 D'C)'   ]],  R = gamma^2 I_m - D'D,

    with ``I_m`` of the input and ``I_p`` of the output dimension.
    """
    p, m = D.shape
    Rinv = np.linalg.inv(gamma**2 * np.eye(m) - D.T @ D)
    Ah = A + B @ Rinv @ D.T @ C
    H = np.block([[Ah, B @ Rinv @ B.T], [-C.T @ (np.eye(p) + D @ Rinv @ D.T) @ C, -Ah.T]])
    ev = np.linalg.eigvals(H)
    on_axis = np.abs(ev.real) <= _AXIS_TOL * np.maximum(1.0, np.abs(ev))
    return np.unique(np.abs(ev[on_axis].imag))


def peak_gain(A, B, C, D, *, rtol: float = NORM_RTOL) -> tuple[float, float]:
    """Peak gain ``sup_w sigma_max(G(jw))`` of ``G(s) = C (sI - A)^-1 B + D`` and where it is.

    The Bruinsma-Steinbuch iteration: start from the gain at w = 0, at
    infinity and at every pole's natural frequency ``|p|`` and damped
    frequency ``|Im p|`` (a lightly damped resonance peaks within its
    half-power band there); at ``gamma = (1 + 2 rtol) gamma_lb`` find the
    frequencies where ``sigma(G(jw)) = gamma`` from the Hamiltonian's
    imaginary eigenvalues, evaluate the gain between each consecutive pair and
    take the largest as the new ``gamma_lb``; stop when none exceeds it. Then
    refine the best frequency with a bounded 1-D maximiser over the half-power
    band of the nearest pole, so that a resonance narrower than the
    Hamiltonian can resolve (damping ratio 1e-7) still has its peak found.

    Parameters
    ----------
    A : ndarray, (n, n)
        No eigenvalue on the imaginary axis (else the peak is infinite).
    B : ndarray, (n, m)
    C : ndarray, (p, n)
    D : ndarray, (p, m)
        Any ``p``, ``m``: non-square systems are fine.
    rtol : float
        Relative accuracy of the peak.

    Returns
    -------
    gain : float
        The largest gain found, a lower bound on the peak within ``rtol``
        (up to the rounding of one frequency-response evaluation).
    w_peak : float
        The frequency where it is reached [rad/s] (``inf`` for the gain of D).

    Examples
    --------
    1/(s^2 + 0.2 s + 1) peaks at 1/(2 zeta sqrt(1 - zeta^2)) = 5.025189 at
    sqrt(1 - 2 zeta^2) = 0.98995 rad/s (zeta = 0.1):

    >>> g, w = peak_gain([[0, 1], [-1, -0.2]], [[0], [1]], [[1, 0]], [[0]])
    >>> round(g, 6), round(w, 5)
    (5.025189, 0.98995)
    """
    A, B, C, D = check_matrices(A, B, C, D)
    if not (isinstance(rtol, (int, float)) and 1e-15 <= rtol <= 1e-2):
        raise ValueError(f"rtol must be in [1e-15, 1e-2], found {rtol!r}")
    if D.size == 0:  # no input or no output: G is an empty matrix
        return 0.0, math.inf
    if A.shape[0] == 0:  # a static gain
        return float(np.linalg.norm(D, 2)), math.inf
    poles = np.linalg.eigvals(A)
    cand = np.unique(np.concatenate(([0.0], np.abs(poles), np.abs(poles.imag))))
    best_g, best_w = float(np.linalg.norm(D, 2)), math.inf
    for w in cand:
        g = _gain(A, B, C, D, float(w))
        if g > best_g:
            best_g, best_w = g, float(w)
    if best_g == 0.0:  # G = 0 at every candidate: look where the poles are
        for w in np.geomspace(max(1e-6, np.min(np.abs(poles))), max(1.0, np.max(np.abs(poles))), 64):
            g = _gain(A, B, C, D, float(w))
            if g > best_g:
                best_g, best_w = g, float(w)
        if best_g == 0.0:
            return 0.0, 0.0
    for _ in range(_BS_MAX_ITER):
        ws = _crossings(A, B, C, D, (1.0 + 2.0 * rtol) * best_g)
        if ws.size == 0:
            break
        edges = np.concatenate(([0.0], ws))
        mids = 0.5 * (edges[:-1] + edges[1:])
        gains = [_gain(A, B, C, D, float(w)) for w in mids]
        k = int(np.argmax(gains))
        if not gains[k] > best_g:  # the crossings were rounding: no larger gain to find
            break
        best_g, best_w = gains[k], float(mids[k])
    if math.isfinite(best_w) and best_w > 0:
        best_g, best_w = _refine(A, B, C, D, poles, best_g, best_w)
    return best_g, best_w


def _refine(A, B, C, D, poles, g0: float, w0: float) -> tuple[float, float]:
    """Maximise the gain over the half-power band of the pole nearest to ``w0``."""
    k = int(np.argmin(np.abs(np.abs(poles) - w0)))
    half = max(abs(poles[k].real), 1e-12 * w0)  # a resonance's half-power half-width [rad/s]
    lo, hi = max(0.0, w0 - 2.0 * half), w0 + 2.0 * half
    res = minimize_scalar(lambda w: -_gain(A, B, C, D, w), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-6 * half})
    if res.success and -res.fun > g0:
        return float(-res.fun), float(res.x)
    return g0, w0


def _peak(mini: control.StateSpace, method: str, rtol: float) -> float:
    if method == "slycot":
        return float(control.norm(mini, "inf", tol=rtol, method="slycot", print_warning=False))
    return peak_gain(mini.A, mini.B, mini.C, mini.D, rtol=rtol)[0]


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
        ``"slycot"``: ``control.norm`` with SLICOT ``ab13dd``; ``"scipy"``:
        :func:`peak_gain`, our Bruinsma-Steinbuch iteration (module docstring).
    rtol : float
        Relative accuracy of the peak.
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
    return _peak(mini, method, rtol)


@dataclass(frozen=True)
class SupNorm:
    """Result of :func:`sup_hinf_norm`.

    Attributes
    ----------
    value : float
        The largest H-infinity norm over the grid (inf if a member is not asymptotically stable).
    alpha : float
        Where it is attained (the first grid point of the maximum).
    unstable : tuple of float
        The grid points whose member is not asymptotically stable.
    """

    value: float
    alpha: float
    unstable: tuple[float, ...]


def sup_hinf_norm(family: Callable[[float], Any], alphas: Sequence[float], **kwargs: Any) -> SupNorm:
    """sup over ``alphas`` of :func:`hinf_norm` of ``family(alpha)`` (inf where not stable).

    The one place the study takes a norm's supremum over alpha: the gain-bound table, the
    certificates stage (the bounded-real bisection's start) and :func:`verify.api.certify`.
    ``kwargs`` go to :func:`hinf_norm` (``on_unstable`` is ``"inf"``).

    Examples
    --------
    >>> import control
    >>> sup_hinf_norm(lambda a: control.tf([1], [1, 2 + a]), [0.0, 1.0, 2.0])
    SupNorm(value=0.5, alpha=0.0, unstable=())
    """
    grid = [float(a) for a in alphas]
    if not grid:
        raise ValueError("alphas must not be empty")
    worst, arg, unstable = 0.0, grid[0], []
    for a in grid:
        h = hinf_norm(family(a), on_unstable="inf", **kwargs)
        if math.isinf(h):
            unstable.append(a)
        if h > worst:
            worst, arg = h, a
    return SupNorm(worst, arg, tuple(unstable))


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
        As for :func:`hinf_norm`.
    rtol : float
        Relative accuracy of the peak.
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
    return _peak(mini, method, rtol)
