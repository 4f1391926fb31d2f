"""Fuzzy disturbance estimator (eq. 11), neuro-fuzzy weighting (eq. 20-22) and
optimised rule consequents (paper Section III, IV, V eq. 29, 31; Table 2, 3).

The estimator
-------------
Singleton fuzzifier, Gaussian input sets, product inference and the centre-
average defuzzifier (eq. 11) make a zero-order Sugeno system::

    d_hat(x) = sum_l y_l mu_l(x) / sum_l mu_l(x),
    mu_l(x) = exp(-(x - c_l)^2 / (2 sigma_l^2)),   x = clip(theta_dot, x_min, x_max).

It is evaluated with the largest log-membership subtracted first (the
max-shift of a log-sum-exp), so the largest shifted membership is exactly 1 and
the denominator lies in [1, n]: no 0/0, no underflow, for any finite input and
any width. Inputs are *clamped* to the universe: outside it the estimate is
frozen at its boundary value. (Without the clamp the max-shift would still be
finite, but the estimate would be "nearest rule" at any distance, whatever the
widths; clamping says the same thing by construction.) NaN in gives NaN out: the
hot path does no validation.

One implementation, two uses
----------------------------
The math is written once, against a tiny array namespace (:data:`_NP` for numpy,
:data:`_ROWS` for numpy in the rules-first layout of a batch, :data:`_CA` for casadi
SX/MX), in :func:`_log_memberships`, :func:`_memberships`, :func:`_centre_average`,
:func:`_eq21` and :func:`_nf_gains`. The numpy paths are what the simulator calls
(the rules-first one for a batch, and :class:`FusedFuzzy`, which evaluates the
memberships once for the estimate and both weights); the casadi path is a
``casadi.Function`` built once from the same functions, and it is the one IPOPT
optimises. Every path is the same formula; the tests compare them on random inputs.

Table 2 (the rule table) is missing from the published text
------------------------------------------------------------
Our reconstruction, the default of ``FuzzyParams.rules``, is::

    theta_dot:  NB  NM  NS  Z   PS  PM  PB
    d_hat:      B   B   M   M   M   S   S        (S, M, B = 0.3, 0.5, 0.7 N m)

Why: (i) Section III estimates "the disturbance of (4)", and eq. 4 gives
alpha in [0, 1]; there dd/dtheta_dot = c - alpha b exp(-alpha theta_dot) < 0
for alpha > c/b = 0.1, so the disturbance *falls* as theta_dot rises and a
monotone decreasing table is the intuitive one. (ii) At alpha = 1 the range of
d over theta_dot in [-1, 1] is [0.294, 0.724] N m, the output universe
[0.3, 0.7] of eq. 29 to within 0.03: the output sets were evidently placed to
span d, so NB must map to the top set and PB to the bottom one. (iii) Seven
input terms onto three output terms with odd symmetry about Z leaves 1-5-1,
2-3-2 and 3-1-3; 2-3-2 (Z and its neighbours onto the middle set) is the
conventional "intuitive" partition. Other readings are one parameter away;
e.g. rounding d(alpha = 1) at the input centres to the nearest output centre
gives B M M (M|S) S S S, which is neither symmetric nor obviously better.

"Membership function variance 0.02"
-----------------------------------
Read as sigma^2 (default, ``variance_reading="sigma2"``): sigma = 0.1414 rad/s
for centres 1/3 rad/s apart, so neighbouring sets cross at mu = exp(-1/1.44)
= 0.4994, the textbook 0.5-overlap design. Read as sigma (``"sigma"``):
sigma = 0.02 rad/s and neighbours cross at mu = exp(-34.7) = 8.3e-16, so the
"fuzzy" estimator is a nearest-centre staircase; with the max-shift it still
evaluates without 0/0 (the naive formula underflows to 0/0 for sets a few
times narrower).

Neuro-fuzzy weighting (eq. 20-22, Table 3)
-------------------------------------------
omega_sf and omega_if are centre averages over the same kind of Gaussian sets
on theta_dot with two output sets S = omega_min, B = omega_max (eq. 31: N = 2
over [0, 20]); f = (1 - exp(-omega d_hat)) / (1 + exp(-omega d_hat)) is
computed as tanh(omega d_hat / 2), the same function without overflow.
Eq. 22 writes omega_sf = omega_if, which would force k_s = k_i; Table 3 gives
them opposite rules (omega_sf: B B B S B B B, omega_if: S S S B S S S). We
implement Table 3 (a config with ``rules_i == rules_s`` gives eq. 22 as printed).
The paper uses k_s = f_s, k_i = f_i unnormalised (``normalise=False``); the
normalised variant divides by f_s + f_i so that k_s + k_i = 1.

Optimised consequents
---------------------
:func:`optimal_estimator` chooses the rule consequents y (and optionally the
widths) by casadi + IPOPT on the grid theta_dot x alpha of ``FuzzyParams``:
(a) mean-square error, (b) worst-case |d - d_hat| through an epigraph
variable t (min t s.t. -t <= d_ij - d_hat_i <= t). With fixed widths d_hat is
linear in y, so each optimum is confirmed by a second method on the full grid:
a linear least-squares solve (numpy) for (a), a linear program
(``scipy.optimize.linprog``/HiGHS) for (b); with free widths the second
method re-solves the consequents at IPOPT's widths. The minimax optimum is not
unique, so ties are broken by a second IPOPT solve (least MSE among the
minimax-optimal consequents, widths fixed). :func:`lower_bounds` gives what no
estimator of theta_dot alone can beat on the same grid; with the paper's
numbers the worst-case bound b sinh(1) = 0.2350 N m (alpha in [-1, 1]) is
reached, and the RMS bound to within 1e-4 relative.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike

from design import interrupts
from design.params import DisturbanceParams, FuzzyParams, WeightingParams

__all__ = [
    "FuzzyEstimator",
    "FusedFuzzy",
    "NeuroFuzzyWeights",
    "OptimisationResult",
    "OBJECTIVES",
    "disturbance_grid",
    "design_grid",
    "error_metrics",
    "input_centres",
    "input_sigma",
    "intuitive_estimator",
    "lower_bounds",
    "optimal_estimator",
    "paper_weights",
    "rule_labels",
    "sup_abs_error",
]

#: Objectives of :func:`optimal_estimator`.
OBJECTIVES = ("mse", "minimax")

_IPOPT_OPTS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-11,
    "ipopt.bound_relax_factor": 0.0,
    "ipopt.max_iter": 1000,
    "print_time": False,
    "error_on_fail": False,
}


# --------------------------------------------------------------------------- namespaces
# Namespace twins (the same few operations, each for its array library; the duplicate
# checker sees their alike shapes): the math below is written once against them. Operations ending in "_" may
# overwrite their first argument, which the math passes only when it is a temporary of its
# own; numpy then computes in place (the same values as allocating, fewer allocations in the
# simulator's per-sample path), casadi builds the same expression either way.
class _NP:
    """numpy: rules on the last axis, inputs of any shape."""

    tanh = staticmethod(np.tanh)
    where = staticmethod(np.where)

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        # minimum(maximum()) is cheaper than np.clip on small arrays; NaN propagates.
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def rules(x: Any) -> Any:
        return x[..., None]

    @staticmethod
    def sub(a: Any, b: Any) -> Any:
        return np.subtract(a, b)

    @staticmethod
    def sub_(a: Any, b: Any) -> Any:
        return np.subtract(a, b, out=a)

    @staticmethod
    def square_(a: Any) -> Any:
        return np.multiply(a, a, out=a)

    @staticmethod
    def mul_(a: Any, b: Any) -> Any:
        return np.multiply(a, b, out=a)

    @staticmethod
    def exp_(a: Any) -> Any:
        return np.exp(a, out=a)

    @staticmethod
    def rmax(z: Any) -> Any:
        return z.max(axis=-1, keepdims=True)

    @staticmethod
    def rsum(w: Any) -> Any:
        return w.sum(axis=-1)

    @staticmethod
    def dot(w: Any, y: Any) -> Any:
        return w @ y


class _ROWS(_NP):
    """numpy, rules first: a 1-D batch ``u`` (nb,) against ``centres`` as an (n, 1) column
    (:func:`_rows_constants`), so every array is (n, nb) and every ufunc's inner loop runs over
    the batch instead of over the n rules (~2x faster at n = 7, nb = 201: the simulator's
    per-sample call). The reductions are over axis 0; ``dot`` copies ``w`` into (nb, n) C order
    first, because BLAS's matrix-vector product rounds differently in the other layout."""

    @staticmethod
    def rules(x: Any) -> Any:
        return x

    @staticmethod
    def rmax(z: Any) -> Any:
        return np.maximum.reduce(z, axis=0)

    @staticmethod
    def rsum(w: Any) -> Any:
        return np.add.reduce(w, axis=0)

    @staticmethod
    def dot(w: Any, y: Any) -> Any:
        wc = np.empty(w.shape[::-1])
        np.copyto(wc.T, w)
        return wc @ y


class _CA:
    """casadi: a scalar input, rules along a column vector."""

    tanh = staticmethod(ca.tanh)
    where = staticmethod(ca.if_else)
    exp_ = staticmethod(ca.exp)

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        return ca.fmin(ca.fmax(x, lo), hi)

    @staticmethod
    def rules(x: Any) -> Any:
        return x

    @staticmethod
    def sub(a: Any, b: Any) -> Any:
        return a - b

    sub_ = sub

    @staticmethod
    def square_(a: Any) -> Any:
        return a**2

    @staticmethod
    def mul_(a: Any, b: Any) -> Any:
        return a * b

    rmax = staticmethod(ca.mmax)
    rsum = staticmethod(ca.sum1)

    @staticmethod
    def dot(w: Any, y: Any) -> Any:
        return ca.dot(w, y)


# --------------------------------------------------------------------------- the math, once
def _neg_half_precision(sigmas: Any) -> Any:
    """-1 / (2 sigma^2) [s^2/rad^2], elementwise (numpy or casadi)."""
    return -0.5 / sigmas**2


def _log_memberships(ns: Any, u: Any, centres: Any, nhp: Any) -> Any:
    """log mu_l(u) = -(u - c_l)^2 / (2 sigma_l^2) of the Gaussian sets (eq. 11)."""
    return ns.mul_(ns.square_(ns.sub(ns.rules(u), centres)), nhp)


def _scalar(x: float) -> np.ndarray:
    """``x`` as a read-only 0-d float64 array: in a ufunc call the same arithmetic as the
    Python float, ~0.15 us faster (no scalar conversion; measured, numpy 2.4)."""
    a = np.array(float(x))
    a.setflags(write=False)
    return a


def _rows_constants(centres: np.ndarray, nhp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centres as an (n, 1) column, nhp as a column or, when all widths are equal, a 0-d
    array): the constants of the :class:`_ROWS` layout."""
    c = np.array(centres, dtype=float)[:, None]
    c.setflags(write=False)
    if np.all(nhp == nhp[0]):
        return c, _scalar(nhp[0])
    col = np.array(nhp, dtype=float)[:, None]
    col.setflags(write=False)
    return c, col


def _memberships(ns: Any, x: Any, lo: Any, hi: Any, centres: Any, nhp: Any, *,
                 shift: bool = True) -> Any:
    """mu_l(clip(x)) of eq. 11; with ``shift``, divided by their largest one (max-shift: the
    largest is exactly 1, so a centre average never divides 0 by 0)."""
    z = _log_memberships(ns, ns.clip(x, lo, hi), centres, nhp)
    if shift:
        z = ns.sub_(z, ns.rmax(z))
    return ns.exp_(z)


def _shifted_memberships(ns: Any, x: Any, lo: Any, hi: Any, centres: Any, nhp: Any) -> Any:
    """Memberships of clip(x) divided by their largest one (max-shift): max = 1."""
    return _memberships(ns, x, lo, hi, centres, nhp, shift=True)


def _centre_average(ns: Any, x: Any, lo: Any, hi: Any, centres: Any, nhp: Any, y: Any) -> Any:
    """Centre-average defuzzifier with product inference, eq. 11 / eq. 22."""
    w = _shifted_memberships(ns, x, lo, hi, centres, nhp)
    return ns.dot(w, y) / ns.rsum(w)


def _eq21(ns: Any, om_s: Any, om_i: Any, d_hat: Any, normalise: bool) -> tuple[Any, Any]:
    """(k_s, k_i) from the weights omega_sf, omega_if of eq. 22 and d_hat (eq. 20-21)."""
    f_s = ns.tanh(0.5 * om_s * d_hat)                # eq. 21: (1 - e^-z)/(1 + e^-z) = tanh(z/2)
    f_i = ns.tanh(0.5 * om_i * d_hat)
    if not normalise:
        return f_s, f_i
    tot = f_s + f_i
    ok = tot != 0
    # f_s + f_i = 0 only at omega d_hat = 0; there the ratio's limit is omega_s/(omega_s+omega_i)
    k_s = ns.where(ok, f_s, om_s) / ns.where(ok, tot, om_s + om_i)
    return k_s, 1.0 - k_s


def _nf_gains(
    ns: Any, x: Any, d_hat: Any, lo: Any, hi: Any, centres: Any, nhp: Any,
    p_s: Any, p_i: Any, normalise: bool,
) -> tuple[Any, Any]:
    """(k_s, k_i) of eq. 20-22 with Table 3's rules; see :class:`NeuroFuzzyWeights`."""
    w = _shifted_memberships(ns, x, lo, hi, centres, nhp)
    den = ns.rsum(w)
    om_s = ns.dot(w, p_s) / den                      # eq. 22, omega_sf
    om_i = ns.dot(w, p_i) / den                      # eq. 22, omega_if (Table 3 rules)
    return _eq21(ns, om_s, om_i, d_hat, normalise)


@functools.cache
def _symbolic_eq11(n: int) -> ca.Function:
    """eq11(theta_dot, centres, sigmas, consequents, x_min, x_max) -> d_hat, built once per n."""
    x = ca.SX.sym("theta_dot")
    c = ca.SX.sym("centres", n)
    s = ca.SX.sym("sigmas", n)
    y = ca.SX.sym("consequents", n)
    lo = ca.SX.sym("x_min")
    hi = ca.SX.sym("x_max")
    d_hat = _centre_average(_CA, x, lo, hi, c, _neg_half_precision(s), y)
    return ca.Function(
        "eq11", [x, c, s, y, lo, hi], [d_hat],
        ["theta_dot", "centres", "sigmas", "consequents", "x_min", "x_max"], ["d_hat"],
    )


# --------------------------------------------------------------------------- validation
def _vector(name: str, value: ArrayLike, n: int | None = None) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty: the rule table needs at least one rule")
    if n is not None and a.size != n:
        raise ValueError(f"{name} must have shape ({n},) like centres, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    a.setflags(write=False)
    return a


def _universe(x_min: float, x_max: float) -> tuple[float, float]:
    lo, hi = float(x_min), float(x_max)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"universe must be finite with x_min < x_max, got [{x_min}, {x_max}]")
    return lo, hi


def _sigmas(name: str, value: ArrayLike, n: int) -> np.ndarray:
    s = _vector(name, value, n)
    if np.any(s <= 0):
        raise ValueError(f"{name} must be > 0 rad/s, got {s.tolist()}")
    return s


# --------------------------------------------------------------------------- estimator
@dataclass(frozen=True, eq=False)
class FuzzyEstimator:
    """Zero-order Sugeno / centre-average disturbance estimator (eq. 11).

    Attributes
    ----------
    centres : ndarray, (n,)
        Centres c_l of the Gaussian input sets [rad/s].
    sigmas : ndarray, (n,)
        Their standard deviations sigma_l > 0 [rad/s].
    consequents : ndarray, (n,)
        Rule output centres y^l [N m].
    x_min, x_max : float
        Input universe [rad/s]; inputs are clamped to it.

    Raises
    ------
    ValueError
        On an empty rule table, mismatched lengths, non-positive widths,
        non-finite entries or an empty universe.

    Examples
    --------
    >>> est = FuzzyEstimator([-1.0, 1.0], [0.5, 0.5], [0.6, 0.2], -1.0, 1.0)
    >>> float(est(0.0))  # midway: the mean of the two consequents
    0.4
    >>> float(est(5.0)) == float(est(1.0))  # clamped
    True
    """

    centres: np.ndarray
    sigmas: np.ndarray
    consequents: np.ndarray
    x_min: float
    x_max: float
    _nhp: np.ndarray = field(init=False, repr=False)
    _fn: list = field(init=False, repr=False)
    _rows: tuple = field(init=False, repr=False)
    _bounds: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = _vector("centres", self.centres)
        n = c.size
        s = _sigmas("sigmas", self.sigmas, n)
        y = _vector("consequents", self.consequents, n)
        lo, hi = _universe(self.x_min, self.x_max)
        nhp = _neg_half_precision(s)
        nhp.setflags(write=False)
        for k, v in (("centres", c), ("sigmas", s), ("consequents", y), ("x_min", lo),
                     ("x_max", hi), ("_nhp", nhp), ("_fn", []), ("_rows", _rows_constants(c, nhp)),
                     ("_bounds", (_scalar(lo), _scalar(hi)))):
            object.__setattr__(self, k, v)

    @property
    def n_rules(self) -> int:
        """Number of rules n."""
        return self.centres.size

    def __call__(self, theta_dot: ArrayLike) -> np.ndarray:
        """d_hat(theta_dot) [N m], same shape as ``theta_dot`` [rad/s] (eq. 11).

        No validation (hot path): NaN in gives NaN out.
        """
        x = np.asarray(theta_dot, dtype=float)
        if x.ndim != 1:
            return _centre_average(_NP, x, self.x_min, self.x_max, self.centres, self._nhp,
                                   self.consequents)
        # a batch (the simulator's call): the same formula in the rules-first layout
        return _centre_average(_ROWS, x, *self._bounds, *self._rows, self.consequents)

    def memberships(self, theta_dot: ArrayLike, *, normalised: bool = False) -> np.ndarray:
        """Memberships mu_l(clip(theta_dot)), shape ``theta_dot.shape + (n,)``.

        With ``normalised=True`` the fuzzy basis functions mu_l / sum_k mu_k,
        which sum to 1 (computed with the max-shift, so never 0/0).
        """
        x = np.asarray(theta_dot, dtype=float)
        w = _memberships(_NP, x, self.x_min, self.x_max, self.centres, self._nhp, shift=normalised)
        return w / w.sum(axis=-1, keepdims=True) if normalised else w

    def casadi_function(self) -> ca.Function:
        """The same eq. 11 as a ``casadi.Function`` ``d_hat(theta_dot)`` of a scalar.

        Built once per estimator from the shared symbolic eq. 11; use
        ``.map(N)`` for a row of N inputs.
        """
        if not self._fn:
            x = ca.SX.sym("theta_dot")
            out = _symbolic_eq11(self.n_rules)(
                x, ca.DM(self.centres), ca.DM(self.sigmas), ca.DM(self.consequents),
                self.x_min, self.x_max,
            )
            self._fn.append(ca.Function("d_hat", [x], [out], ["theta_dot"], ["d_hat"]))
        return self._fn[0]

    def with_(self, **changes: Any) -> FuzzyEstimator:
        """Copy with some of ``centres, sigmas, consequents, x_min, x_max`` replaced."""
        return replace(self, **changes)


def rule_labels(n: int) -> tuple[str, ...]:
    """Linguistic labels of n input sets: NB..PB for 7, else A1..An."""
    if n == 7:
        return ("NB", "NM", "NS", "Z", "PS", "PM", "PB")
    return tuple(f"A{i + 1}" for i in range(n))


def input_centres(lo: float, hi: float, n: int) -> np.ndarray:
    """n centres evenly spread over [lo, hi] (one at the middle if n = 1) [rad/s]."""
    if n == 1:
        return np.array([0.5 * (lo + hi)])
    return np.linspace(lo, hi, n)


def input_sigma(variance: float, reading: str) -> float:
    """Standard deviation [rad/s] from the paper's "variance" under ``reading``.

    ``"sigma2"``: the number is sigma^2; ``"sigma"``: the number is sigma.
    """
    if reading == "sigma2":
        return float(np.sqrt(variance))
    if reading == "sigma":
        return float(variance)
    raise ValueError(f"variance_reading must be 'sigma2' or 'sigma', got {reading!r}")


def intuitive_estimator(fuzzy: FuzzyParams) -> FuzzyEstimator:
    """The paper's intuitive design: eq. 29 with the reconstructed Table 2.

    Input centres evenly over [theta_dot_min, theta_dot_max], equal widths from
    ``fuzzy.variance`` read as ``fuzzy.variance_reading``; the consequent of
    rule l is output centre ``rules[l]`` of ``n_out`` evenly spread over
    [d_min, d_max].
    """
    n = fuzzy.n_sets
    out = np.linspace(fuzzy.d_min, fuzzy.d_max, fuzzy.n_out) if fuzzy.n_out > 1 else np.array(
        [0.5 * (fuzzy.d_min + fuzzy.d_max)])
    return FuzzyEstimator(
        centres=input_centres(fuzzy.theta_dot_min, fuzzy.theta_dot_max, n),
        sigmas=np.full(n, input_sigma(fuzzy.variance, fuzzy.variance_reading)),
        consequents=out[list(fuzzy.rules)],
        x_min=fuzzy.theta_dot_min,
        x_max=fuzzy.theta_dot_max,
    )


# --------------------------------------------------------------------------- disturbance and errors
def disturbance_grid(disturbance: DisturbanceParams, theta_dot: ArrayLike,
                     alpha: ArrayLike) -> np.ndarray:
    """d(theta_dot_i, alpha_j) [N m] of eq. 4/28 (:meth:`DisturbanceParams.torque`), (n_td, n_alpha)."""
    td = np.asarray(theta_dot, dtype=float)
    al = np.asarray(alpha, dtype=float)
    return disturbance.torque(td[:, None], al[None, :])


def design_grid(fuzzy: FuzzyParams, alpha_min: float, alpha_max: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Uniform grid (theta_dot [rad/s], alpha [s/rad]) with endpoints, sizes from ``fuzzy``."""
    return (np.linspace(fuzzy.theta_dot_min, fuzzy.theta_dot_max, fuzzy.grid_theta_dot),
            np.linspace(alpha_min, alpha_max, fuzzy.grid_alpha))


def error_metrics(estimator: Callable[[np.ndarray], np.ndarray], d: np.ndarray,
                  theta_dot: np.ndarray) -> tuple[float, float]:
    """(RMS, max) of d_ij - d_hat(theta_dot_i) over a grid, uniform weights [N m]."""
    e = d - np.asarray(estimator(theta_dot))[:, None]
    return float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))


def lower_bounds(d: np.ndarray) -> tuple[float, float]:
    """(RMS, max) error that no estimator of theta_dot alone can beat on a grid.

    For each theta_dot_i any such estimator outputs one number g_i for all
    alpha_j. The worst case over j is smallest for g_i = the midpoint of
    [min_j d_ij, max_j d_ij], giving (max_j - min_j) / 2; the mean square over
    j is smallest for g_i = mean_j d_ij, giving the variance over j. Hence

        max error >= max_i (max_j d_ij - min_j d_ij) / 2,
        RMS error >= sqrt(mean_i var_j d_ij)           (uniform weights).

    Parameters
    ----------
    d : ndarray, (n_td, n_alpha)
        Disturbance on the grid [N m].
    """
    d = np.asarray(d, dtype=float)
    half_range = 0.5 * (d.max(axis=1) - d.min(axis=1))
    return float(np.sqrt(np.mean(d.var(axis=1)))), float(half_range.max())


def sup_abs_error(estimator: FuzzyEstimator, disturbance: DisturbanceParams,
                  alpha_min: float, alpha_max: float, *, n: int = 4001) -> float:
    """sup |d - d_hat| over theta_dot in the universe and alpha in [alpha_min, alpha_max].

    This is the smallest k that eq. 17 (k > |d - d_hat|) can take on the
    universe. For fixed theta_dot, d is monotone in alpha
    (dd/dalpha = -b theta_dot exp(-alpha theta_dot) has one sign), so the sup
    over alpha is at an endpoint; over theta_dot it is found on ``n`` points
    and refined by bounded Brent around the best one. Outside the universe the
    estimate is clamped while d grows exponentially, so the sup over all
    theta_dot is infinite: eq. 17 can hold only on a bounded speed range.
    """
    lo, hi = estimator.x_min, estimator.x_max
    al = np.array([alpha_min, alpha_max], dtype=float)

    def err(td: np.ndarray) -> np.ndarray:
        td = np.atleast_1d(td)
        return np.abs(disturbance_grid(disturbance, td, al) - estimator(td)[:, None]).max(axis=1)

    td = np.linspace(lo, hi, n)
    e = err(td)
    k = int(np.argmax(e))
    a, b = td[max(k - 1, 0)], td[min(k + 1, n - 1)]
    res = scipy.optimize.minimize_scalar(lambda t: -float(err(np.array([t]))[0]),
                                         bounds=(a, b), method="bounded",
                                         options={"xatol": 1e-12})
    return float(max(e[k], -res.fun))


# --------------------------------------------------------------------------- optimisation
@dataclass(frozen=True, eq=False)
class OptimisationResult:
    """Outcome of :func:`optimal_estimator`.

    Attributes
    ----------
    estimator : FuzzyEstimator
        The optimised estimator (IPOPT's last iterate if it failed; the
        starting design if casadi raised).
    status : str
        IPOPT's ``return_status`` of the main solve (or ``"exception: ..."``).
    success : bool
        IPOPT's success flag of the main solve.
    objective : float
        The objective at ``estimator``, evaluated by the numpy path on the
        grid: mean-square error [N^2 m^2] or max |d - d_hat| [N m].
    cross_check : float
        The same objective's optimum over the consequents with the widths of
        ``estimator`` fixed, by a second method on the full grid: numpy least
        squares (mse) or scipy linprog/HiGHS (minimax). NaN if that failed.
    cross_check_status : str
        ``"ok"`` or why ``cross_check`` is NaN.
    solver_objective : float
        IPOPT's own final objective of the main solve (t for minimax).
    tie_break_status : str
        minimax only: IPOPT status of the tie-break (least MSE among the
        minimax-optimal estimators), ``"rejected: ..."`` if its result was
        not kept; ``"n/a"`` for mse.
    kind : str
        ``"mse"`` or ``"minimax"``.
    widths : bool
        Whether the widths were optimised too.
    """

    estimator: FuzzyEstimator
    status: str
    success: bool
    objective: float
    cross_check: float
    cross_check_status: str
    solver_objective: float
    tie_break_status: str
    kind: str
    widths: bool


def _basis(est: FuzzyEstimator, theta_dot: np.ndarray) -> np.ndarray:
    """Fuzzy basis matrix Phi_il = mu_l / sum_k mu_k, (n_td, n): d_hat = Phi y."""
    return est.memberships(theta_dot, normalised=True)


def _second_method(kind: str, phi: np.ndarray, d: np.ndarray) -> tuple[float, np.ndarray, str]:
    """Optimum over the consequents for a fixed basis on the full grid (LS or LP)."""
    A = np.tile(phi, (d.shape[1], 1))      # rows alpha-major, like d.T.ravel()
    b = d.T.ravel()
    n = phi.shape[1]
    if kind == "mse":
        y, *_ = np.linalg.lstsq(A, b, rcond=None)
        return float(np.mean((A @ y - b) ** 2)), y, "ok"
    ones = np.ones((A.shape[0], 1))
    c = np.zeros(n + 1)
    c[-1] = 1.0
    res = interrupts.call(scipy.optimize.linprog, c, A_ub=np.block([[A, -ones], [-A, -ones]]),
                                 b_ub=np.concatenate([b, -b]),
                                 bounds=[(None, None)] * n + [(0, None)], method="highs")
    if res.status != 0:
        return float("nan"), np.full(n, np.nan), f"linprog: {res.message}"
    return float(res.fun), res.x[:n], "ok"


def _metrics(est: FuzzyEstimator, d: np.ndarray, td: np.ndarray) -> tuple[float, float]:
    """(MSE, max |e|) on the grid, numpy path."""
    rms, mx = error_metrics(est, d, td)
    return rms**2, mx


#: The tie-break may worsen the minimax optimum by at most this much [N m].
_CAP_TOL = 1e-9


@functools.lru_cache(maxsize=32)
def optimal_estimator(fuzzy: FuzzyParams, disturbance: DisturbanceParams,
                      objective: str = "minimax", widths: bool = False) -> OptimisationResult:
    """Rule consequents (and optionally widths) optimised by casadi + IPOPT.

    The centres stay those of :func:`intuitive_estimator`. On the grid
    ``design_grid(fuzzy, disturbance.alpha_min, disturbance.alpha_max)``
    minimise over y [N m] (and sigma in ``fuzzy.sigma_bounds`` [rad/s]):

    * ``"mse"``: mean_ij (d_ij - d_hat(theta_dot_i))^2;
    * ``"minimax"``: t subject to -t <= d_ij - d_hat(theta_dot_i) <= t, imposed
      through the per-theta_dot envelope max_j d_ij, min_j d_ij (the same
      constraint set on the grid; the LP cross-check uses every point).
      The minimax optimum is typically not unique (with the paper's numbers
      the worst case is fixed at theta_dot = +-1 alone), so a second IPOPT
      solve breaks the tie: least MSE over the consequents, widths fixed,
      subject to max error <= the optimum + 1e-9 N m.

    d_hat is the shared symbolic eq. 11 (:func:`_symbolic_eq11`), the function
    the numpy path evaluates. The start is the intuitive design; with
    ``widths=True`` it is the fixed-width optimum, so IPOPT starts from the
    best fixed-width answer. Deterministic and cached.

    Parameters
    ----------
    fuzzy, disturbance : FuzzyParams, DisturbanceParams
    objective : {"mse", "minimax"}
    widths : bool
        Also optimise the n input widths.

    Returns
    -------
    OptimisationResult
        Never raises on solver failure: the status says what happened.

    Raises
    ------
    ValueError
        For an unknown ``objective``.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    start = (optimal_estimator(fuzzy, disturbance, objective, False).estimator if widths
             else intuitive_estimator(fuzzy))
    td, al = design_grid(fuzzy, disturbance.alpha_min, disturbance.alpha_max)
    d = disturbance_grid(disturbance, td, al)
    est, status, success, f_solver = _guarded(objective, widths, start, fuzzy, td, d, None)
    tie = "n/a"
    if objective == "minimax" and success:
        # Cap a hair above the optimum: {max error <= optimum} has no interior,
        # which interior-point methods handle badly. The widths stay fixed: the
        # tie-break is then a convex QP; with free widths it is degenerate and
        # nonconvex, and IPOPT stalls in it.
        cap = _metrics(est, d, td)[1] + _CAP_TOL
        est2, tie, ok2, _ = _guarded("mse", False, est, fuzzy, td, d, cap)
        if ok2 and _metrics(est2, d, td)[1] <= cap:
            est = est2
        else:
            tie = f"rejected: {tie}"
    check, _, check_status = _second_method(objective, _basis(est, td), d)
    mse, mx = _metrics(est, d, td)
    return OptimisationResult(
        estimator=est, status=status, success=success,
        objective=mse if objective == "mse" else mx, cross_check=check,
        cross_check_status=check_status, solver_objective=f_solver, tie_break_status=tie,
        kind=objective, widths=widths,
    )


def _guarded(kind: str, widths: bool, start: FuzzyEstimator, fuzzy: FuzzyParams,
             td: np.ndarray, d: np.ndarray, cap: float | None
             ) -> tuple[FuzzyEstimator, str, bool, float]:
    """:func:`_ipopt`, with casadi errors and non-finite iterates turned into a status."""
    try:
        y, s, status, success, f = _ipopt(kind, widths, start, fuzzy, td, d, cap)
        return start.with_(consequents=y, sigmas=s), status, success, f
    except (RuntimeError, ValueError) as exc:
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return start, "exception: " + str(exc).strip().splitlines()[-1][:200], False, np.nan


def _ipopt(kind: str, widths: bool, start: FuzzyEstimator, fuzzy: FuzzyParams,
           td: np.ndarray, d: np.ndarray, cap: float | None
           ) -> tuple[np.ndarray, np.ndarray, str, bool, float]:
    """One IPOPT solve: ``"mse"`` (subject to max error <= ``cap`` if given) or ``"minimax"``.

    Returns consequents, widths, return_status, success and the final objective.
    """
    n = start.n_rules
    y = ca.SX.sym("y", n)
    s = ca.SX.sym("sigma", n) if widths else ca.DM(start.sigmas)
    eq11 = _symbolic_eq11(n).map(td.size)
    d_hat = eq11(ca.DM(td).T, ca.DM(start.centres), s, y, start.x_min, start.x_max).T  # (n_td, 1)
    x, x0 = [y], [start.consequents]
    lbx, ubx = [np.full(n, -np.inf)], [np.full(n, np.inf)]
    if widths:
        x.append(s)
        x0.append(start.sigmas)
        lbx.append(np.full(n, fuzzy.sigma_bounds[0]))
        ubx.append(np.full(n, fuzzy.sigma_bounds[1]))
    upper = ca.DM(d.max(axis=1)) - d_hat        # d_ij - d_hat_i <= upper_i for every j
    lower = d_hat - ca.DM(d.min(axis=1))        # d_hat_i - d_ij <= lower_i for every j
    if kind == "mse":
        f = ca.sumsqr(ca.DM(d) - ca.repmat(d_hat, 1, d.shape[1])) / d.size
        g = ca.vertcat(upper, lower) if cap is not None else ca.SX(0, 1)
        ubg = [cap] * g.numel() if cap is not None else []
    else:
        t = ca.SX.sym("t")
        x.append(t)
        x0.append([np.max(np.abs(d - start(td)[:, None]))])
        lbx.append([0.0])
        ubx.append([np.inf])
        f = t
        g = ca.vertcat(upper - t, lower - t)
        ubg = [0.0] * g.numel()
    solver = interrupts.IpoptSolver("fuzzy_" + kind, {"x": ca.vertcat(*x), "f": f, "g": g},
                                    _IPOPT_OPTS)
    sol = solver(x0=np.concatenate([np.ravel(v) for v in x0]),
                 lbx=np.concatenate([np.ravel(v) for v in lbx]),
                 ubx=np.concatenate([np.ravel(v) for v in ubx]),
                 lbg=[-np.inf] * len(ubg), ubg=ubg)
    stats = solver.stats()
    z = np.asarray(sol["x"]).ravel()
    sig = z[n:2 * n] if widths else start.sigmas
    return z[:n], sig, str(stats["return_status"]), bool(stats["success"]), float(sol["f"])


# --------------------------------------------------------------------------- weighting
@dataclass(frozen=True, eq=False)
class NeuroFuzzyWeights:
    """Neuro-fuzzy controller weights k_s, k_i (eq. 20-22, Table 3).

    omega_sf(theta_dot), omega_if(theta_dot) are centre averages (eq. 22)
    over Gaussian sets on clip(theta_dot) with consequents ``omega_s``,
    ``omega_i`` (Table 3's two opposite rows); then
    f = (1 - exp(-omega d_hat)) / (1 + exp(-omega d_hat)) = tanh(omega d_hat / 2)
    (eq. 21) and k_s = f_s, k_i = f_i (paper), or, with ``normalise``,
    k_s = f_s / (f_s + f_i), k_i = 1 - k_s (at omega d_hat = 0, the limit
    omega_sf / (omega_sf + omega_if)).

    Attributes
    ----------
    centres, sigmas : ndarray, (n,)
        Input sets on theta_dot [rad/s].
    omega_s, omega_i : ndarray, (n,)
        Rule consequents p^l for omega_sf and omega_if [1/(N m)].
    x_min, x_max : float
        Input universe [rad/s]; theta_dot is clamped to it.
    normalise : bool
        False: the paper's unnormalised k_s = f_s, k_i = f_i.
    """

    centres: np.ndarray
    sigmas: np.ndarray
    omega_s: np.ndarray
    omega_i: np.ndarray
    x_min: float
    x_max: float
    normalise: bool = False
    _nhp: np.ndarray = field(init=False, repr=False)
    _fn: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = _vector("centres", self.centres)
        n = c.size
        s = _sigmas("sigmas", self.sigmas, n)
        ps = _vector("omega_s", self.omega_s, n)
        pi = _vector("omega_i", self.omega_i, n)
        lo, hi = _universe(self.x_min, self.x_max)
        if not isinstance(self.normalise, bool):
            raise ValueError(f"normalise must be a bool, got {self.normalise!r}")
        nhp = _neg_half_precision(s)
        nhp.setflags(write=False)
        for k, v in (("centres", c), ("sigmas", s), ("omega_s", ps), ("omega_i", pi),
                     ("x_min", lo), ("x_max", hi), ("_nhp", nhp), ("_fn", [])):
            object.__setattr__(self, k, v)

    def __call__(self, theta_dot: ArrayLike, d_hat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(k_s, k_i) at theta_dot [rad/s] and d_hat [N m] (broadcast together)."""
        return _nf_gains(_NP, np.asarray(theta_dot, dtype=float), np.asarray(d_hat, dtype=float),
                         self.x_min, self.x_max, self.centres, self._nhp, self.omega_s,
                         self.omega_i, self.normalise)

    def omegas(self, theta_dot: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(omega_sf, omega_if) of eq. 22 with Table 3's rules."""
        x = np.asarray(theta_dot, dtype=float)
        return tuple(_centre_average(_NP, x, self.x_min, self.x_max, self.centres, self._nhp, p)
                     for p in (self.omega_s, self.omega_i))

    def casadi_function(self) -> ca.Function:
        """The same math as ``casadi.Function`` (theta_dot, d_hat) -> (k_s, k_i), scalars."""
        if not self._fn:
            x, dh = ca.SX.sym("theta_dot"), ca.SX.sym("d_hat")
            ks, ki = _nf_gains(_CA, x, dh, self.x_min, self.x_max, ca.DM(self.centres),
                               ca.DM(self._nhp), ca.DM(self.omega_s), ca.DM(self.omega_i),
                               self.normalise)
            self._fn.append(ca.Function("nf_weights", [x, dh], [ks, ki],
                                        ["theta_dot", "d_hat"], ["k_s", "k_i"]))
        return self._fn[0]


def paper_weights(weighting: WeightingParams, fuzzy: FuzzyParams) -> NeuroFuzzyWeights:
    """Eq. 31 and Table 3: sets on fuzzy's theta_dot universe, S = omega_min, B = omega_max.

    One Gaussian set per letter of ``weighting.rules_s`` (7: NB..PB), evenly
    spread over [fuzzy.theta_dot_min, fuzzy.theta_dot_max], width from
    ``weighting.variance`` read as ``weighting.variance_reading``; the two
    output sets (eq. 31, N = 2) have centres omega_min and omega_max.
    Honours ``weighting.normalise``.
    """
    n = len(weighting.rules_s)
    level = {"S": weighting.omega_min, "B": weighting.omega_max}
    return NeuroFuzzyWeights(
        centres=input_centres(fuzzy.theta_dot_min, fuzzy.theta_dot_max, n),
        sigmas=np.full(n, input_sigma(weighting.variance, weighting.variance_reading)),
        omega_s=np.array([level[r] for r in weighting.rules_s]),
        omega_i=np.array([level[r] for r in weighting.rules_i]),
        x_min=fuzzy.theta_dot_min,
        x_max=fuzzy.theta_dot_max,
        normalise=weighting.normalise,
    )


# --------------------------------------------------------------------------- both at once
@dataclass(frozen=True, eq=False)
class FusedFuzzy:
    """d_hat (eq. 11) and (k_s, k_i) (eq. 20-22) from one membership evaluation.

    Valid when the estimator and the weighting use the same input sets (centres,
    widths, universe), as in the paper (eq. 29, 31). The memberships are those of
    :func:`_memberships` (the one eq. 11), evaluated once in the rules-first layout; one
    product with ``[y, p_s, p_i, 1]`` gives the three centre averages (eq. 11, 22) and their
    common denominator, and :func:`_eq21` the weights, as in :class:`NeuroFuzzyWeights`. The
    memberships are used unshifted (the centre average is invariant to a common factor) only
    if :meth:`build` proves that the largest membership on the universe never falls below
    1e-200 (no 0/0); otherwise the max-shifted ones are. Hot path: no validation.
    tests/unit/test_fuzzy.py checks it against :class:`FuzzyEstimator` and
    :class:`NeuroFuzzyWeights` (the generic layout) on random rule tables and inputs.
    """

    estimator: FuzzyEstimator
    P: np.ndarray  # (n, 4): consequents of d_hat, omega_sf, omega_if, and ones
    normalise: bool
    shift_free: bool

    @staticmethod
    def build(est: FuzzyEstimator, wts: NeuroFuzzyWeights) -> FusedFuzzy | None:
        """The fused evaluator, or None if the two systems' input sets differ."""
        same = (est.centres.shape == wts.centres.shape and np.array_equal(est.centres, wts.centres)
                and np.array_equal(est.sigmas, wts.sigmas) and est.x_min == wts.x_min
                and est.x_max == wts.x_max)
        if not same:
            return None
        P = np.column_stack([est.consequents, wts.omega_s, wts.omega_i, np.ones(est.n_rules)])
        # worst point of the universe for the largest membership: the ends and the
        # midpoints of adjacent centres (max_l mu_l is piecewise unimodal between them)
        c = np.sort(est.centres)
        pts = np.concatenate([[est.x_min, est.x_max], 0.5 * (c[1:] + c[:-1])])
        pts = np.clip(pts, est.x_min, est.x_max)
        pts = np.concatenate([pts, np.linspace(est.x_min, est.x_max, 2001)])
        log_max = np.max(_log_memberships(_NP, pts, est.centres, est._nhp), axis=1)
        shift_free = bool(np.min(log_max) > math.log(1e-200))
        return FusedFuzzy(est, P, wts.normalise, shift_free)

    def __call__(self, theta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(d_hat [N m], k_s, k_i) at theta_dot [rad/s] (1-D), each of theta_dot's shape."""
        est = self.estimator
        w = _memberships(_ROWS, theta_dot, *est._bounds, *est._rows, shift=not self.shift_free)
        # (w.T @ P) equals the (nb, n) @ P of the generic layout bit for bit (the same BLAS
        # matrix product; measured), written as (4, nb) rows
        v = np.empty((4, w.shape[1]))
        np.matmul(w.T, self.P, out=v.T)
        v = np.divide(v[:3], v[3], v[:3])  # d_hat (eq. 11), omega_sf, omega_if (eq. 22)
        return (v[0], *_eq21(_NP, v[1], v[2], v[0], self.normalise))
