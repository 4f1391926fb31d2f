"""Sampled-data stability of the loop the simulator runs, proved over the whole alpha interval.

:func:`verify.sampled.sampled_closed_loop` gives the exact one-sample map
``s_k+1 = T(alpha) s_k`` of the simulated loop (ZOH plant, discrete derivative
filter, the controller's discrete states, its Jacobian at the origin). T is
not affine in alpha (it contains ``expm(A(alpha) h)``), so a vertex argument
does not apply. Instead the interval is covered by cells ``|alpha - alpha_k| <= r_k``,
each with its own Lyapunov matrix, and the variation of T inside a cell is
bounded by a proven Lipschitz constant:

1. at the centre, in coordinates S_k (real modal basis of T_k = T(alpha_k)),
   ``P_k`` solves ``T~' P T~ - P = -I`` (T~ = S^-1 T_k S, scaled by e^{sigma h} for a
   decay-rate margin sigma);
2. for every alpha in the cell ``T~(alpha) = T~_k + Delta`` with
   ``||Delta||_2 <= delta_k = L_k r_k + e_k`` (:meth:`LoopFamily.slope_bound`,
   plus allowances ``e_k`` for the floating-point error of T~_k and its rounding);
3. ``P - rho^2 (T~ + Delta)' P (T~ + Delta) >= [lambda_min(P - rho^2 T~'PT~) - mu] I`` with
   ``mu = rho^2 (2 delta ||P T~|| + delta^2 ||P||)``, rho = e^{sigma h}; so if
   ``P - rho^2 T~'PT~ - mu I > 0`` every T(alpha) of the cell has spectral radius
   < e^{-sigma h} (V = s'Ps decreases by the factor rho^-2 per sample).

Step 3 is checked in exact rational arithmetic (python-flint): P and T~ rounded
to 40-bit dyadic rationals (the rounding of T~ is added to delta), mu an exact
rational upper bound (Frobenius norms, square roots rounded up), positive
definiteness by exact LDL' pivots (:func:`verify.exact.is_positive_definite`).

The Lipschitz bound (:class:`LoopFamily`): ``T(alpha) = T_0 + [I; 0] E(alpha) R`` with
``E = [Phi Gamma] = [I 0] expm(M(alpha) h)``, ``M = [[A(alpha), G], [0, 0]]``,
``dM/dalpha = [[A1, 0], [0, 0]]`` (A1 = -b G e_td', rank one), and

    || d/dalpha expm(M h) || <= h ||M1~|| exp(h mu(M~)),    mu(X) = lambda_max((X + X')/2)

in coordinates S_a = diag(S_x, s) (S_x the real modal basis of the plant), from
``d expm(X) = int_0^1 expm(t X) dX expm((1 - t) X) dt`` and ``||expm(tX)|| <= exp(t mu(X))``;
mu(M~(alpha)) <= mu(M~(alpha_k)) + |alpha - alpha_k| ||M1~|| (subadditivity).

Assumptions (named in every row): the policy's Jacobian (Richardson-extrapolated
central differences, error ~1e-12) is taken as exact; the floating-point error
of the ZOH matrix exponential and the coordinate change is below
``FLOAT_ALLOWANCE * ||T~||_F``; the plant is the kept N-mode model (the omitted
modes are covered by the continuous-time truncation certificates, not by this one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
import scipy.linalg
from flint import fmpq

from design.params import SimulationParams
from design.plant import FlexibleLink
from design.simulate import Policy
from verify.exact import rational_matrix
from verify.lmi.family import _real_modal_basis
from verify.proofs import cell_mu, check_cell
from verify.sampled import policy_jacobian, sampled_closed_loop

__all__ = ["Family", "LoopFamily", "Cell", "SampledCertificate", "cover", "certify_sampled_loop",
           "cell_rationals", "lipschitz_terms", "cell_delta", "FLOAT_ALLOWANCE", "DERIVATIVE_ALLOWANCE"]

#: Relative allowance for the floating-point error of T~_k (expm, coordinate change).
FLOAT_ALLOWANCE = 1e-12
#: Relative allowance for the floating-point error of the computed dT/dalpha.
DERIVATIVE_ALLOWANCE = 1e-8
#: Fraction of the Lyapunov margin spent on the cell's perturbation.
_SPEND = 0.5
_ROUND_BITS = 40


class Family(Protocol):
    """A one-parameter family of discrete-time maps T(alpha) with a Lipschitz bound."""

    def matrix(self, alpha: float) -> np.ndarray:
        """T(alpha), float, (n, n)."""
        ...

    def coords(self, alpha: float, T: np.ndarray) -> np.ndarray:
        """Coordinates S (invertible) in which the cell at ``alpha`` is certified."""
        ...

    def derivative(self, alpha: float) -> np.ndarray:
        """dT/dalpha at ``alpha`` (float; its error is covered by ``DERIVATIVE_ALLOWANCE``)."""
        ...

    def curvature_bound(self, alpha: float, S: np.ndarray, r: float) -> float:
        """An upper bound on ``||S^-1 d^2T/dalpha^2 S||_2`` for ``|a - alpha| <= r``."""
        ...


@dataclass(frozen=True)
class Cell:
    """One certified cell [alpha - radius, alpha + radius].

    Attributes
    ----------
    alpha, radius : float
    spectral_radius : float
        rho(T(alpha)) at the centre (float).
    delta : float
        Bound on ||T~(a) - T~_k||_2 over the cell, allowances included.
    margin : float
        Float estimate of lambda_min(P - rho^2 T~'PT~) - mu (> 0 is what the exact check proves).
    exact : str
        ``"pass"`` or ``"fail: ..."``.
    lo, hi : float
        The cell's ends: consecutive cells share an end exactly (the union is the interval),
        and ``[alpha - radius, alpha + radius]`` contains ``[lo, hi]`` in exact arithmetic.
    S : ndarray or None
        The coordinates of the cell (T~ = S^-1 T S), float.
    proof : tuple or None
        ``(P, T~, delta, rho^2)`` as the exact check used them (flint rationals: P and
        T~ rounded, delta with the rounding of T~ added): what the cell's proof artefact
        holds (:func:`verify.proofs.check_cell`).
    """

    alpha: float
    radius: float
    spectral_radius: float
    delta: float
    margin: float
    exact: str
    lo: float = math.nan
    hi: float = math.nan
    S: np.ndarray | None = field(default=None, compare=False, repr=False)
    proof: tuple | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class SampledCertificate:
    """Result of :func:`cover`.

    Attributes
    ----------
    holds : bool
        Every cell was certified and its exact check passed, and the cells cover the interval.
    cells : tuple of Cell
    reason : str
        Why not, or ``""``.
    alpha_lo, alpha_hi : float
    decay_rate : float
        The certified decay-rate margin sigma [1/s] (every T(alpha) has |lambda| < e^{-sigma h}).
    max_spectral_radius : float
        Largest spectral radius at the cell centres (float diagnostic).
    plant_coords : ndarray or None
        The plant coordinates S_x of the curvature bound (:class:`LoopFamily`), for the
        proof artefact (the gate re-derives every cell's delta with them).
    """

    holds: bool
    cells: tuple[Cell, ...]
    reason: str
    alpha_lo: float
    alpha_hi: float
    decay_rate: float
    max_spectral_radius: float
    plant_coords: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return len(self.cells)


# --------------------------------------------------------------------------- exact helpers
def to_q(x: float) -> fmpq:
    n, d = float(x).as_integer_ratio()
    return fmpq(n, d)


def _rounding_error_bound(X: np.ndarray, bits: int) -> float:
    """Upper bound on ||X - round(X)||_F for :func:`verify.exact.rational_matrix` rounding."""
    m = float(np.max(np.abs(X))) if X.size else 0.0
    if m == 0.0:
        return 0.0
    q = math.floor(math.log2(m)) - bits
    return float(X.size) ** 0.5 * 2.0 ** (q - 1) * (1.0 + 1e-12)


def cell_rationals(P: np.ndarray, Tt: np.ndarray, delta: float, rho2: float) -> tuple:
    """``(P, T~, d, rho^2)`` as rationals: P, T~ rounded, d = delta + the rounding of T~."""
    Pq = rational_matrix(P, bits=_ROUND_BITS, symmetric=True)
    Tq = rational_matrix(Tt, bits=_ROUND_BITS)
    d = to_q(delta + _rounding_error_bound(Tt, _ROUND_BITS))
    r2 = to_q(rho2 * (1.0 + 1e-15))
    return Pq, Tq, d, r2


def _exact_cell(P: np.ndarray, Tt: np.ndarray, delta: float, rho2: float) -> tuple[str, float, tuple]:
    """Exact check of P > 0 and P - rho2 T'PT - mu I > 0 (:func:`verify.proofs.check_cell`).

    Returns the verdict, mu (float) and the rationals that were checked.
    """
    q = cell_rationals(P, Tt, delta, rho2)
    ok, why = check_cell(*q)
    return ("pass" if ok else f"fail: {why}"), float(cell_mu(*q)), q


def lipschitz_terms(family: Family, c: float, S: np.ndarray, Tt: np.ndarray, r_cell: float
                    ) -> tuple[float, float, float]:
    """(g1, L2, eps_fl): slope, curvature bound and float allowance of the cell at ``c``.

    ``delta(r) = g1 r + L2 r^2 / 2 + eps_fl`` bounds ``||S^-1 T(a) S - T~_k||_2`` for
    ``|a - c| <= r`` (Taylor with a proven remainder); :func:`cover` uses it, and the
    gate re-derives a proof's delta with it.
    """
    eps_fl = FLOAT_ALLOWANCE * max(1.0, float(np.linalg.norm(Tt, "fro")))
    dT = np.linalg.solve(S, family.derivative(c) @ S)
    g1 = float(np.linalg.norm(dT, 2)) * (1.0 + DERIVATIVE_ALLOWANCE) + 1e-300
    L2 = family.curvature_bound(c, S, r_cell)
    return g1, L2, eps_fl


def cell_delta(g1: float, L2: float, r_cell: float, eps_fl: float) -> float:
    """delta of a cell of radius ``r_cell`` (see :func:`lipschitz_terms`)."""
    return g1 * r_cell + 0.5 * L2 * r_cell * r_cell + eps_fl


# --------------------------------------------------------------------------- the covering
def _lyapunov(Tt: np.ndarray, rho: float) -> tuple[np.ndarray, float, float]:
    """P with (rho T)' P (rho T) - P = -I; returns P, its float margin and the allowed delta."""
    A = rho * Tt
    P = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(A.shape[0]))
    P = 0.5 * (P + P.T)
    m = float(np.linalg.eigvalsh(P - A.T @ P @ A)[0])
    nPT = float(np.linalg.norm(P @ Tt, "fro"))
    nP = float(np.linalg.norm(P, "fro"))
    # largest delta with rho^2 (2 delta nPT + delta^2 nP) <= _SPEND m
    c = _SPEND * m / (rho * rho)
    dmax = (-nPT + math.sqrt(nPT * nPT + nP * c)) / nP if nP > 0 else math.inf
    return P, m, dmax


def cover(family: Family, alpha_lo: float, alpha_hi: float, h: float, *, decay_rate: float = 0.0,
          exact: bool = True, max_cells: int = 600, r_start: float | None = None
          ) -> SampledCertificate:
    """Certify ``rho(T(alpha)) < exp(-decay_rate h)`` for every alpha in the interval.

    Parameters
    ----------
    family : Family
    alpha_lo, alpha_hi : float
        The interval (alpha_lo <= alpha_hi).
    h : float
        Sample period [s] (only scales the decay-rate margin).
    decay_rate : float
        sigma >= 0 [1/s].
    exact : bool
        Run the exact rational check of every cell (False: float only, for exploration).
    max_cells : int
        Give up (holds = False, with the reason) beyond this many cells.
    r_start : float, optional
        First cell radius (default 1/200 of the interval).

    Returns
    -------
    SampledCertificate
        Never raises for an uncertifiable family: ``holds = False`` and ``reason``.
    """
    lo, hi = float(alpha_lo), float(alpha_hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"alpha interval must be finite with lo <= hi, found [{alpha_lo}, {alpha_hi}]")
    if not (decay_rate >= 0 and math.isfinite(decay_rate)):
        raise ValueError(f"decay_rate must be >= 0 and finite, found {decay_rate!r}")
    rho = math.exp(decay_rate * h)
    width = hi - lo
    r = r_start if r_start is not None else max(width / 200.0, 1e-12)
    r_min = max(width, 1.0) * 1e-9
    cells: list[Cell] = []
    a = lo
    worst = 0.0

    def result(ok: bool, why: str) -> SampledCertificate:
        return SampledCertificate(ok, tuple(cells), why, lo, hi, decay_rate, worst)

    while True:
        # the cell is [a, b] with float ends; the next cell starts at exactly b, so the
        # union is the interval in exact arithmetic, and the radius used for the bound
        # is rounded up so that [c - r, c + r] contains [a, b] exactly
        b = hi if a + 2.0 * r >= hi else a + 2.0 * r
        c = a + 0.5 * (b - a)
        r_cell = math.nextafter(max(c - a, b - c), math.inf) if b > a else 0.0
        T = family.matrix(c)
        sr = float(np.max(np.abs(np.linalg.eigvals(T)))) if T.size else 0.0
        worst = max(worst, sr)
        if not sr * rho < 1.0:
            return result(False, f"at alpha = {c:.10g} the sampled loop has spectral radius "
                                 f"{sr:.12g} (growth rate {math.log(sr) / h if sr > 0 else -math.inf:.4g} "
                                 f"1/s) >= exp(-{decay_rate:g} h): not stable with the required margin")
        S = family.coords(c, T)
        Tt = np.linalg.solve(S, T @ S)
        P, m, dmax = _lyapunov(Tt, rho)
        g1, L2, eps_fl = lipschitz_terms(family, c, S, Tt, r_cell)
        room = dmax - eps_fl - _rounding_error_bound(Tt, _ROUND_BITS)
        if room <= 0 or not math.isfinite(L2):
            return result(False, f"at alpha = {c:.10g} the Lyapunov margin ({m:.3g}) leaves no room "
                                 f"for the floating-point allowance: not certified there")
        # delta(r) = g1 r + L2 r^2 / 2 (Taylor with a proven remainder) must fit in the room
        r_ok = (2.0 * room / (g1 + math.sqrt(g1 * g1 + 2.0 * L2 * room))) if L2 > 0 else room / g1
        if r_ok >= r_cell or b == a:
            delta = cell_delta(g1, L2, r_cell, eps_fl)
            if exact:
                verdict, mu, q = _exact_cell(P, Tt, delta, rho * rho)
            else:
                verdict, mu, q = "not run", math.nan, None
            margin = m - (mu if math.isfinite(mu) else 0.0)
            cells.append(Cell(c, r_cell, sr, delta, margin, verdict, a, b, S, q))
            if exact and verdict != "pass":
                return result(False, f"cell alpha in [{a:.10g}, {b:.10g}]: exact check {verdict}")
            if b >= hi:
                return result(True, "")
            a = b
            if len(cells) >= max_cells:
                return result(False, f"gave up after {max_cells} cells at alpha = {a:.10g} (the "
                                     "margin is too small for the Lipschitz bound)")
            r = min(1.5 * r, max(r_ok, r)) if r > 0 else width / 200.0
        else:
            r = max(min(r_ok, 0.5 * r), 0.0)
            if r < r_min:
                return result(False, f"near alpha = {c:.10g} no cell of radius >= {r_min:.2g} can be "
                                     f"certified (Lyapunov margin {m:.3g}, |dT/dalpha| {g1:.3g}, "
                                     f"spectral radius {sr:.15g})")


# --------------------------------------------------------------------------- the simulated loop
class LoopFamily:
    """The sampled loop of a controller on a plant, as a :class:`Family`.

    Parameters
    ----------
    model : FlexibleLink
    ctrl : Policy
    sim : SimulationParams
        Sample rate and derivative filter (the simulator's).
    """

    def __init__(self, model: FlexibleLink, ctrl: Policy, sim: SimulationParams):
        self.model, self.ctrl, self.sim = model, ctrl, sim
        self.J = policy_jacobian(ctrl)
        self.h = 1.0 / float(sim.sample_rate_hz)
        n = model.n_states
        # T[:n] = [Phi Gamma] R: read R off the map at two alphas (it does not depend on alpha)
        T0 = sampled_closed_loop(model, ctrl, model.disturbance.alpha_min, sim, jacobian=self.J)
        self.N = T0.shape[0]
        from verify.sampled import plant_zoh
        Phi, Gam = plant_zoh(model, model.disturbance.alpha_min, self.h)
        j = int(np.argmax(np.abs(Gam)))
        tau_row = (T0[:n] - np.hstack([Phi, np.zeros((n, self.N - n))]))[j] / Gam[j]
        sel = np.zeros((n, self.N))
        sel[:, :n] = np.eye(n)
        self.R = np.vstack([sel, tau_row])
        b = model.disturbance.b
        A1 = np.zeros((n, n))
        A1[:, model.theta_dot_index] = -b * model.G
        self.M1 = scipy.linalg.block_diag(A1, 0.0)
        self.n = n
        # Plant coordinates of the curvature bound: the real modal basis of A at the alpha end
        # where the hub's rate coefficient c - b alpha is largest in magnitude. A(alpha) varies
        # only in its hub-rate column, so this one basis keeps every A(alpha) nearly block
        # diagonal (log-norm near its spectral abscissa), also at alpha = c/b where the rigid
        # poles merge and A itself has no modal basis.
        d = model.disturbance
        a_ref = max((d.alpha_min, d.alpha_max), key=lambda a: abs(d.c - d.b * a))
        Sx = _real_modal_basis(model.A(a_ref))
        self.Sx = Sx if Sx is not None and np.linalg.cond(Sx) < 1e8 else np.eye(n)
        self._last_S: np.ndarray | None = None

    def matrix(self, alpha: float) -> np.ndarray:
        return sampled_closed_loop(self.model, self.ctrl, float(alpha), self.sim, jacobian=self.J)

    def coords(self, alpha: float, T: np.ndarray) -> np.ndarray:
        """Real modal basis of T; near a defective T (merging eigenvalues) the last good one."""
        S = _real_modal_basis(T)
        if S is None or np.linalg.cond(S) > 1e4:
            S = self._last_S if self._last_S is not None else np.eye(T.shape[0])
        self._last_S = S
        return S

    def _M(self, alpha: float) -> np.ndarray:
        A, G = self.model.A(float(alpha)), self.model.G
        n = self.n
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = A
        M[:n, n] = G
        return M

    def derivative(self, alpha: float) -> np.ndarray:
        n, h = self.n, self.h
        dE = scipy.linalg.expm_frechet(self._M(alpha) * h, self.M1 * h, compute_expm=False)
        dT = np.zeros((self.N, self.N))
        dT[:n] = dE[:n] @ self.R
        return dT

    def curvature_bound(self, alpha: float, S: np.ndarray, r: float) -> float:
        """``||S^-1 T'' S|| <= F1 (h ||M1~||)^2 exp(h mu(M~)) F2`` over the cell.

        d^2/dalpha^2 expm(X) = 2 int_{simplex} expm(s1 X) X' expm(s2 X) X' expm(s3 X), the
        simplex has volume 1/2, and ||expm(sX)|| <= exp(s mu(X)); in the coordinates
        S_a = diag(S_x, s) (the scale s chosen to make the product smallest).
        """
        n, h, Sx = self.n, self.h, self.Sx
        left = np.linalg.inv(S)[:, :n]  # S^-1 [I; 0]
        M = self._M(alpha)
        best = math.inf
        for sc in np.logspace(-3, 6, 28):
            Sa = scipy.linalg.block_diag(Sx, sc)
            Sai = np.linalg.inv(Sa)
            n1 = float(np.linalg.norm(Sai @ self.M1 @ Sa, 2))
            Mt = Sai @ M @ Sa
            mu = float(np.linalg.eigvalsh(0.5 * (Mt + Mt.T))[-1])
            expo = h * (mu + r * n1)
            if expo > 600:
                continue
            F1 = float(np.linalg.norm(left @ Sa[:n], 2))  # S^-1 [I;0] [I 0] S_a
            F2 = float(np.linalg.norm(Sai @ self.R @ S, 2))
            best = min(best, F1 * (h * n1) ** 2 * math.exp(expo) * F2)
        return best * (1.0 + 1e-9)


def certify_sampled_loop(model: FlexibleLink, ctrl: Policy, sim: SimulationParams, *,
                         decay_rate: float = 0.0, exact: bool = True) -> SampledCertificate:
    """Sampled-data robust stability of the simulated loop over the model's alpha interval.

    Refuses (``holds = False`` with the reason) when the highest kept mode is above
    the Nyquist frequency pi f_s: the sampled model cannot represent it.
    """
    d = model.disturbance
    fs = float(sim.sample_rate_hz)
    w_top = float(model.omega_modes[-1]) if model.n_modes else 0.0
    if w_top >= math.pi * fs:
        return SampledCertificate(False, (), f"the highest kept mode ({w_top:.4g} rad/s) is above the "
                                  f"Nyquist frequency pi f_s = {math.pi * fs:.4g} rad/s (raise "
                                  "simulation.sample_rate_hz or keep fewer modes)",
                                  d.alpha_min, d.alpha_max, decay_rate, math.nan)
    fam = LoopFamily(model, ctrl, sim)
    sc = cover(fam, d.alpha_min, d.alpha_max, fam.h, decay_rate=decay_rate, exact=exact)
    return replace(sc, plant_coords=fam.Sx)
