"""Sampled-data stability of the loop the simulator runs, proved over the whole alpha interval.

Two certificates share the covering below:

* ``sampled_robust_stability``: the simulator's loop -- the kept N-mode model
  (:class:`design.plant.FlexibleLink`, its float matrices F, G taken exactly), ZOH torque
  at f_s, the discrete derivative filter, the controller's one-sample map
  (:func:`verify.certify.linearise.exact_linearisation`);
* ``sampled_truncation_robust_stability``: the same sampled controller on the FE link with
  *every* one of its modes (:mod:`verify.certify.fe_modes`): the modes up to ``KEEP_FACTOR`` times
  the Nyquist frequency kept exactly (modal coordinates, frequencies and participations
  as enclosed balls), the rest -- the tail -- bounded per cell by a small-gain argument in
  discrete time whose constants are proven (:class:`TailLoopFamily`).

The covering
------------
The one-sample map ``s_k+1 = T(alpha) s_k`` is ``T = T_0 + [I; 0] E(alpha) R`` with
``E = [I 0] expm(M(alpha) h)``, ``M = [[A(alpha), G], [0, 0]]``, ``A(alpha) = A0 + alpha A1``
(only E depends on alpha). The interval is covered by consecutive cells [a, b]:

1. in coordinates S (real modal basis of the float T at the cell's centre c), ``P`` solves
   ``rho^2 T~' P T~ - P = -I`` (float; rho = e^{sigma h} for a decay-rate margin sigma);
2. the maps at the cell's ends are enclosed in ball arithmetic (:mod:`verify.certify.balls`; arb's
   matrix exponential), in the coordinates S, and rounded to 40-bit dyadic rationals T_a,
   T_b. For every alpha of the cell, ``||S^-1 T(alpha) S - T_q(t)|| <= delta`` with
   ``T_q(t) = (1 - t) T_a + t T_b`` and ``delta = max_end ||T_end - T~(end)||_F +
   L2 (b - a)^2 / 8`` (the interpolation error of a C^2 map), ``L2 >= sup ||S^-1 T'' S||``:
   ``d^2 expm(X) = 2 int_{simplex} expm(s1 X) X1 expm(s2 X) X1 expm(s3 X)`` (X1 = h dM/dalpha),
   the simplex has volume 1/2 and ``||expm(s X~)|| <= exp(s mu(X~))`` in coordinates
   S_a = diag(S_x, s) (mu the log-norm, proved by a ball LDL' of ``t I - (X~ + X~')/2``, and
   ``mu(X~(alpha)) <= mu(X~(c)) + |alpha - c| ||X~1||``);
3. a vertex check: ``P - rho^2 (T_q + D)' P (T_q + D) >= [lambda_min(P - rho^2 T_q'PT_q) - mu] I``
   with ``mu = rho^2 (2 delta ||P T_q|| + delta^2 ||P||)`` for every ``||D|| <= delta``;
   ``P - rho^2 T_q(t)' P T_q(t)`` is concave in t and ``||P T_q(t)||`` convex, so the
   inequality at both ends (with the larger ``||P T_end||``) holds on the whole cell. Checked
   in exact rational arithmetic at both ends (:func:`verify.certify.proofs.check_cell`, the spectral
   norms bounded by rationals the check proves), at the cell's printed margin. So every
   T(alpha) of the cell has spectral radius < e^{-sigma h}. Only the curvature of T enters
   delta, not its slope: a cell may be as wide as the Lyapunov decrease at its ends allows.

No float is trusted: a float is a guess (the Lyapunov matrix, the coordinates, the radius
of a cell) whose consequence is proved. What the proof is about is the ideal real
arithmetic of the model and the controller with their parameters (the simulator's
rounding, one ulp per operation, is not in it).

The tail (every mode)
---------------------
Modes i > K of the FE link (``q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = theta_i
(u + k_alpha theta_dot)``, k_alpha = c - b alpha, theta = sum theta_i q_i) in the norm
``||y||_W^2 = sum_i y_i' [[1, zeta_i], [zeta_i, 1]] y_i``, ``y_i = (q_i', omega_i q_i)``, in
which each free mode decays *exactly* at e^{-zeta_i omega_i t} (A_i' W + W A_i = -2 zeta_i
omega_i W). Known of the tail, proven (:mod:`verify.certify.fe_modes`): S_R = sum theta_i^2,
omega_m = min omega_i, sigma_m = min zeta_i omega_i, zeta_max. The full one-sample map is

    [s; y]_k+1 = [[T_ss, T_sy], [T_ys, T_yy]] [s; y]_k,

T_ss the kept loop's T plus the intra-sample coupling through the tail (bounded by
Duhamel's formula: ``||expm((A0 + X) h) - expm(A0 h)|| <= h ||X|| e^{(mu0 + ||X||) h}``, X the
rank-two hub-rate coupling of kept and tail modes, and its ZOH input integral), added to
delta. With ``a^2 = 1 - margin / lambda_max(P)`` (``||T_ss||_P <= a`` from step 3),
``b >= ||T_sy||`` (tail -> kept, W to P: the tail's hub angle in the measurement, the
coupling), ``c >= ||T_ys||`` (kept -> tail: the held torque's ZOH integral into the tail,
the coupling) and ``d >= ||T_yy||_W`` (``e^{-sigma_m h}`` plus the rest), the full map is a
contraction in a weighted norm if ``a < 1, d < 1, (1 - a)(1 - d) > b c`` (the 2x2
comparison matrix has spectral radius < 1): checked exactly per cell.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import scipy.linalg
from flint import arb, arb_mat, fmpq

from design.params import SimulationParams
from design.plant import FlexibleLink
from design.sensor import derivative_filter_coefficients
from design.simulate import check_policy_timing
from verify.certify import balls
from verify.certify.balls import ball, bmat, frob_upper, lam_max_upper, norm2_upper, prec, upper_f, upper_q
from verify.certify.exact import is_positive_definite, rational_matrix, to_fmpq
from verify.certify.fe_modes import FEModes, fe_modes
from verify.certify.linearise import DiscreteLinear, exact_linearisation
from verify.certify.lmi.family import _real_modal_basis
from verify.certify.proofs import check_cell, lower_candidates, norm_bounds_ok, tail_condition

__all__ = ["Family", "LoopPlant", "link_plant", "modal_plant", "SampledLoop", "LoopFamily",
           "TailLoopFamily", "TailFacts", "tail_facts", "facts_cover", "tail_constants", "Cell",
           "SampledCertificate", "cover", "certify_sampled_loop", "certify_sampled_truncation",
           "tail_condition", "kept_modes_for", "KEEP_FACTOR", "ROUND_BITS", "MARGIN_DIGITS", "SLACK"]

#: Fraction of the Lyapunov margin spent on the cell's perturbation.
_SPEND = 0.5
#: Bits of the dyadic rounding of T~ and P.
ROUND_BITS = 40
#: Modes of the FE link up to this multiple of the Nyquist frequency pi f_s are kept exactly.
KEEP_FACTOR = 2.0
#: Scale of the rigid angle in the kept modes' energy coordinates [1/s] (its block
#: [[0, s], [0, k theta_0^2]] then has log-norm about s / 2).
RIGID_SCALE = 0.1
#: Digits of a cell's proved margin (rounded down).
MARGIN_DIGITS = 3
#: Working precision [bits] of the one-sample map's block exponential.
EXP_PREC = 64
#: Relative slack of a cell's delta and of the tail's constants over what the stage needs:
#: the gate re-derives them from the study rebuilt on its own machine (another BLAS kernel
#: moves the model's last bits) and requires the artefact's to be at least as large.
SLACK = fmpq(1, 2**20)  # dyadic: a decimal factor would blow up the exact LDL's rationals


# --------------------------------------------------------------------------- the plant
@dataclass(frozen=True, eq=False)
class LoopPlant:
    """The plant as the sampled loop sees it: ``x' = (A0 + alpha A1) x + G u``.

    Attributes
    ----------
    A0, A1 : arb_mat, (n, n)
    G : arb_mat, (n, 1)
    c_th, c_td : arb_mat, (1, n)
        Rows of the hub angle and the hub rate.
    Sx : ndarray, (n, n)
        Plant coordinates of the bounds (float, taken exactly; invertible).
    what : str
    """

    A0: arb_mat
    A1: arb_mat
    G: arb_mat
    c_th: arb_mat
    c_td: arb_mat
    Sx: np.ndarray
    what: str

    @property
    def n(self) -> int:
        """States."""
        return self.A0.nrows()


def _plant_coords(A_of, d) -> np.ndarray:
    # the real modal basis of A at the alpha end where the hub's rate coefficient c - b alpha
    # is largest in magnitude: A(alpha) varies only in its hub-rate column, so this one basis
    # keeps every A(alpha) nearly block diagonal (log-norm near its spectral abscissa), also at
    # alpha = c/b where the rigid poles merge and A itself has no modal basis
    a_ref = max((d.alpha_min, d.alpha_max), key=lambda a: abs(d.c - d.b * a))
    Sx = _real_modal_basis(A_of(a_ref))
    n = A_of(a_ref).shape[0]
    return Sx if Sx is not None and np.linalg.cond(Sx) < 1e8 else np.eye(n)


def link_plant(model: FlexibleLink) -> LoopPlant:
    """The simulator's kept-mode model: ``A(alpha) = F + G (c - b alpha) e_td'`` exactly."""
    d = model.disturbance
    n, tdi = model.n_states, model.theta_dot_index
    with prec():
        F, G = bmat(model.F), bmat(model.G[:, None])
        e = arb_mat(1, n)
        e[0, tdi] = 1
        A0 = F + G * e * ball(d.c)
        A1 = G * e * (-ball(d.b))
        c_th = arb_mat(1, n)
        c_th[0, 0] = 1
    return LoopPlant(A0, A1, G, c_th, e, _plant_coords(model.A, d),
                     f"the kept N = {model.n_modes} mode model (its float matrices, exactly)")


def modal_plant(modes: FEModes, n_kept: int, disturbance) -> LoopPlant:
    """Modes 0..K of the FE link in modal coordinates ``[q_0..q_K, q_0'..q_K']`` (balls)."""
    d = disturbance
    m = n_kept + 1
    n = 2 * m
    with prec():
        th = [modes.theta(i) for i in range(m)]
        A0 = arb_mat(n, n)
        A1 = arb_mat(n, n)
        G = arb_mat(n, 1)
        c_th, c_td = arb_mat(1, n), arb_mat(1, n)
        for i in range(m):
            A0[i, m + i] = 1
            A0[m + i, i] = -modes.omega2[i]
            A0[m + i, m + i] = -2 * modes.zeta_omega(i) if i else arb(0)
            G[m + i, 0] = th[i]
            c_th[0, i] = th[i]
            c_td[0, m + i] = th[i]
        coup = G * c_td
        A0 = A0 + coup * ball(d.c)
        A1 = coup * (-ball(d.b))
    # energy coordinates (omega_i q_i, q_i'), the rigid angle scaled by RIGID_SCALE: every
    # oscillator block is skew (log-norm 0) but for its damping and the hub-rate coupling
    sx = [1.0 / RIGID_SCALE] + [1.0 / float(modes.omega(i).mid()) for i in range(1, m)] + [1.0] * m
    return LoopPlant(A0, A1, G, c_th, c_td, np.diag(sx),
                     f"FE modes 0..{n_kept} of the {modes.n_elements}-element link (enclosed)")


# --------------------------------------------------------------------------- the loop
def _blockdiag(*ms: arb_mat) -> arb_mat:
    n = sum(m.nrows() for m in ms)
    c = sum(m.ncols() for m in ms)
    out = arb_mat(n, c)
    r0 = c0 = 0
    for m in ms:
        for i in range(m.nrows()):
            for j in range(m.ncols()):
                out[r0 + i, c0 + j] = m[i, j]
        r0 += m.nrows()
        c0 += m.ncols()
    return out


def _sub(M: arb_mat, r0: int, r1: int, c0: int, c1: int) -> arb_mat:
    out = arb_mat(r1 - r0, c1 - c0)
    for i in range(r0, r1):
        for j in range(c0, c1):
            out[i - r0, j - c0] = M[i, j]
    return out


class Family(Protocol):
    """A one-parameter family of discrete-time maps with rigorous cell bounds."""

    def matrix(self, alpha: float) -> np.ndarray:
        """T(alpha), float (a heuristic: eigenvalues, coordinates, Lyapunov matrix)."""
        ...

    def coords(self, alpha: float, T: np.ndarray) -> np.ndarray:
        """Invertible coordinates S in which the cell at ``alpha`` is certified."""
        ...

    def cell_ends(self, a: float, b: float, S: np.ndarray, r: float, scale: float | None = None
                  ) -> tuple[arb_mat, arb_mat, arb]:
        """(ball matrices enclosing S^-1 T(a) S and S^-1 T(b) S, L2 >= sup ||S^-1 T'' S|| over
        [c - r, c + r] with c = (a + b) / 2), in ball arithmetic."""
        ...


class SampledLoop:
    """The one-sample map of a sampled loop (module docstring): ``T = T_0 + [I; 0] E R``.

    Parameters
    ----------
    plant : LoopPlant
    lin : DiscreteLinear
        The controller's one-sample map.
    sim : SimulationParams
        Sample rate and derivative filter (the simulator's).
    """

    #: Condition number up to which a cell's modal coordinates are taken as they are (above it,
    #: the best scoring of them, the previous cell's and the identity: :meth:`coords`).
    COND_MAX = 1e4

    def __init__(self, plant: LoopPlant, lin: DiscreteLinear, sim: SimulationParams):
        self.plant, self.lin, self.sim = plant, lin, sim
        self.last_scale = 1.0
        self.h = 1.0 / float(sim.sample_rate_hz)
        n, nz = plant.n, lin.n_z
        tau_f = float(sim.derivative_tau)
        self.filt = tau_f > 0
        nf = 2 if self.filt else 0
        N = n + nf + nz
        self.n, self.nf, self.nz, self.N = n, nf, nz, N
        with prec():
            th = arb_mat(1, N)
            td = arb_mat(1, N)
            for j in range(n):
                th[0, j] = plant.c_th[0, j]
            if self.filt:
                fa, fb = derivative_filter_coefficients(self.h, tau_f)  # the simulator's floats
                self.fa, self.fb = ball(fa), ball(fb)
                for j in range(n):
                    td[0, j] = self.fb * plant.c_th[0, j]
                td[0, n] = -self.fb
                td[0, n + 1] = self.fa
            else:
                self.fa = self.fb = arb(0)
                for j in range(n):
                    td[0, j] = plant.c_td[0, j]
            zsel = arb_mat(nz, N)
            for i in range(nz):
                zsel[i, n + nf + i] = 1
            D, C = lin.D, lin.C
            tau = th * D[0, 0] + td * D[0, 1] + (C * zsel if nz else arb_mat(1, N))
            self.th_row, self.td_row, self.tau_row = th, td, tau
            # R: [x; tau] over s
            R = arb_mat(n + 1, N)
            for i in range(n):
                R[i, i] = 1
            for j in range(N):
                R[n, j] = tau[0, j]
            T0 = arb_mat(N, N)
            if self.filt:
                for j in range(N):
                    T0[n, j] = th[0, j]
                    T0[n + 1, j] = td[0, j]
            if nz:
                Z = lin.B * _vstack(th, td) + lin.A * zsel
                for i in range(nz):
                    for j in range(N):
                        T0[n + nf + i, j] = Z[i, j]
            self.R, self.T0 = R, T0
            M1 = arb_mat(n + 1, n + 1)
            for i in range(n):
                for j in range(n):
                    M1[i, j] = plant.A1[i, j]
            self.M1 = M1
            self._Rf, self._T0f = balls.mid(R), balls.mid(T0)
            self._A0f, self._A1f = balls.mid(plant.A0), balls.mid(plant.A1)
            self._Gf = balls.mid(plant.G)
            self._Sxi = bmat(plant.Sx).inv()
        self._last_S: np.ndarray | None = None

    def with_plant_coords(self, Sx: np.ndarray) -> None:
        """Use the plant coordinates ``Sx`` (any invertible matrix gives valid bounds: the gate
        re-derives a proof's cells with the coordinates the proof used)."""
        self.plant = replace(self.plant, Sx=np.asarray(Sx, dtype=float))
        with prec():
            self._Sxi = bmat(self.plant.Sx).inv()

    # the generator over one sample
    def _M(self, alpha: float) -> arb_mat:
        n, p = self.n, self.plant
        M = arb_mat(n + 1, n + 1)
        A = p.A0 + p.A1 * ball(alpha)
        for i in range(n):
            for j in range(n):
                M[i, j] = A[i, j]
            M[i, n] = p.G[i, 0]
        return M

    def _embed(self, En: arb_mat) -> arb_mat:
        """T_0 + [I; 0] En R for the top n rows En of an (n+1)-square matrix."""
        top = En * self.R
        T = arb_mat(self.T0)
        for i in range(self.n):
            for j in range(self.N):
                T[i, j] = top[i, j]
        return T

    def matrix(self, alpha: float) -> np.ndarray:
        n = self.n
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self._A0f + float(alpha) * self._A1f
        M[:n, n] = self._Gf[:, 0]
        E = scipy.linalg.expm(M * self.h)
        T = self._T0f.copy()
        T[:n] = E[:n] @ self._Rf
        return T

    def enclose(self, alpha: float) -> arb_mat:
        """T(alpha) as a ball matrix (the exponential at :data:`EXP_PREC` bits)."""
        with prec(EXP_PREC):
            E = (self._M(alpha) * ball(self.h)).exp()
            return self._embed(_sub(E, 0, self.n, 0, self.n + 1))

    def coords(self, alpha: float, T: np.ndarray) -> np.ndarray:
        """Real modal basis of T; when it is ill-conditioned (merging eigenvalues), whichever of
        it, the previous cell's basis and the identity lets the widest cell be proved
        (:func:`_coords_score`, a float heuristic: any invertible basis gives a valid proof).

        A slow pole next to a faster real one (a discrete integrator beside the rigid arm's pole)
        makes the modal basis ill-conditioned (cond ~1e6) while T in any near-orthogonal basis
        is so far from normal that its Lyapunov matrix has norm ~1e14: the modal basis, for all
        its condition number, is then the one that leaves room for a cell.
        """
        S = _real_modal_basis(T)
        if S is None or np.linalg.cond(S) > self.COND_MAX:
            cands = [X for X in (S, self._last_S, np.eye(T.shape[0])) if X is not None]
            spend = float(getattr(self, "SPEND", _SPEND))
            S = max(cands, key=lambda X: _coords_score(T, X, spend))
        self._last_S = S
        return S

    def _scale_search(self, alpha: float, S: np.ndarray, r: float) -> float:
        """The scale s of S_a = diag(S_x, s) that makes the curvature bound smallest (floats)."""
        n, h, Sx = self.n, self.h, self.plant.Sx
        left = np.linalg.inv(S)[:, :n]
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self._A0f + alpha * self._A1f
        M[:n, n] = self._Gf[:, 0]
        M1 = np.zeros((n + 1, n + 1))
        M1[:n, :n] = self._A1f
        best, best_s = math.inf, 1.0
        for sc in np.logspace(-3, 6, 10):
            Sa = scipy.linalg.block_diag(Sx, sc)
            Sai = np.linalg.inv(Sa)
            n1 = float(np.linalg.norm(Sai @ M1 @ Sa, 2))
            Mt = Sai @ M @ Sa
            mu = float(np.linalg.eigvalsh(0.5 * (Mt + Mt.T))[-1])
            expo = h * (mu + r * n1)
            if expo > 600:
                continue
            F1 = float(np.linalg.norm(left @ Sa[:n], 2))
            F2 = float(np.linalg.norm(Sai @ self._Rf @ S, 2))
            v = F1 * (h * n1) ** 2 * math.exp(expo) * F2
            if v < best:
                best, best_s = v, float(sc)
        return best_s

    def derivative_bounds(self, alpha: float, S: np.ndarray, r: float, Si: arb_mat | None = None,
                          scale: float | None = None) -> tuple[arb, arb]:
        """(L2, L3): upper bounds of ``||S^-1 T^(2) S||`` and ``||S^-1 T^(3) S||`` over |a - alpha| <= r.

        ``d^k/dalpha^k expm(X) = k! int_{simplex_k} expm(s_0 X) X1 ... X1 expm(s_k X)``, the
        k-simplex has volume 1/k!, and ``||expm(s X~)|| <= exp(s mu(X~))`` in the coordinates
        S_a = diag(S_x, scale): ``||S^-1 T^(k) S|| <= F1 ||X~1||^k exp(mu(X~) + r ||X~1||) F2``
        with ``mu(X~(a)) <= mu(X~(alpha)) + |a - alpha| ||X~1||`` (log-norm subadditivity).
        """
        n, h = self.n, self.h
        sc = self._scale_search(alpha, S, r) if scale is None else float(scale)
        self.last_scale = sc
        with prec():
            Sb = bmat(S)
            Si = Sb.inv() if Si is None else Si
            Sa = _blockdiag(bmat(self.plant.Sx), arb_mat(1, 1, [ball(sc)]))
            Sai = _blockdiag(self._Sxi, arb_mat(1, 1, [1 / ball(sc)]))
            X = Sai * (self._M(alpha) * ball(h)) * Sa
            X1 = Sai * (self.M1 * ball(h)) * Sa
            mu = lam_max_upper(balls.sym(X))
            n1 = norm2_upper(X1)
            F1 = norm2_upper(_sub(Si, 0, self.N, 0, n) * _sub(Sa, 0, n, 0, n + 1))
            F2 = norm2_upper(Sai * self.R * Sb)
            base = F1 * (mu + ball(r) * n1).exp() * F2
            return (base * n1 * n1).upper(), (base * n1 * n1 * n1).upper()

    def curvature_bound(self, alpha: float, S: np.ndarray, r: float, Si: arb_mat | None = None,
                        scale: float | None = None) -> arb:
        """``sup ||S^-1 T^(2) S||`` over the cell (:meth:`derivative_bounds`)."""
        return self.derivative_bounds(alpha, S, r, Si, scale)[0]

    def _enclosed(self, alpha: float) -> arb_mat:
        """:meth:`enclose`, remembering the last few (consecutive cells share an end)."""
        cache = self.__dict__.setdefault("_ends", {})
        key = float(alpha)
        if key not in cache:
            if len(cache) > 6:
                cache.pop(next(iter(cache)))
            cache[key] = self.enclose(alpha)
        return cache[key]

    def cell_ends(self, a: float, b: float, S: np.ndarray, r: float, scale: float | None = None
                  ) -> tuple[arb_mat, arb_mat, arb]:
        """(S^-1 T(a) S, S^-1 T(b) S, L2) in ball arithmetic, L2 >= sup ||S^-1 T'' S|| over
        [c - r, c + r], c = (a + b) / 2 (:meth:`derivative_bounds`): what a cell's vertex
        check needs (:func:`cover`)."""
        c = a + 0.5 * (b - a)
        with prec():
            Sb = bmat(S)
            Si = Sb.inv()
            Ta, Tb = self._enclosed(a), self._enclosed(b)
            L2, _ = self.derivative_bounds(c, S, r, Si, scale)
            return Si * Ta * Sb, Si * Tb * Sb, L2


def _vstack(a: arb_mat, b: arb_mat) -> arb_mat:
    out = arb_mat(a.nrows() + b.nrows(), a.ncols())
    for i in range(a.nrows()):
        for j in range(a.ncols()):
            out[i, j] = a[i, j]
    for i in range(b.nrows()):
        for j in range(b.ncols()):
            out[a.nrows() + i, j] = b[i, j]
    return out


def LoopFamily(model: FlexibleLink, ctrl, sim: SimulationParams) -> SampledLoop:
    """The simulator's sampled loop of ``ctrl`` on the kept-mode ``model`` (a :class:`Family`)."""
    check_policy_timing(ctrl, sim)
    return SampledLoop(link_plant(model), exact_linearisation(ctrl), sim)


# --------------------------------------------------------------------------- the tail
@dataclass(frozen=True)
class TailFacts:
    """What is proven of the FE link's modes beyond the kept K (exact rationals, on the safe side).

    Attributes
    ----------
    n_kept : int
        K, the kept flexible modes.
    n_modes : int
        Flexible modes of the FE link.
    s_r : fmpq
        >= sum_{i > K} theta_i^2 [1/(kg m^2)].
    omega_m : fmpq
        <= min_{i > K} omega_i [rad/s] (0 if there is no tail).
    sigma_m : fmpq
        <= min_{i > K} zeta_i omega_i [1/s].
    zeta_max : fmpq
        >= max_{i > K} zeta_i (< 1).
    """

    n_kept: int
    n_modes: int
    s_r: fmpq
    omega_m: fmpq
    sigma_m: fmpq
    zeta_max: fmpq

    def as_dict(self) -> dict:
        from verify.certify.proofs import q_text

        return {"n_kept": str(self.n_kept), "n_modes": str(self.n_modes), "s_r": q_text(self.s_r),
                "omega_m": q_text(self.omega_m), "sigma_m": q_text(self.sigma_m),
                "zeta_max": q_text(self.zeta_max)}


def tail_facts(modes: FEModes, n_kept: int, *, slack: bool = True) -> TailFacts:
    """The proven facts of the tail i > K (:class:`TailFacts`); with ``slack`` moved by
    :data:`SLACK` to the safe side (what a proof uses; the gate checks the rebuilt, exact
    ones lie inside)."""
    with prec():
        tail = range(n_kept + 1, modes.n)
        if not len(tail):
            return TailFacts(n_kept, modes.n - 1, fmpq(0), fmpq(0), fmpq(0), fmpq(0))
        s_r = upper_q(modes.tail_sum(n_kept))
        om = balls.lower_q(modes.omega(n_kept + 1))  # the enclosures are ordered (fe_modes)
        sig = min(balls.lower_q(modes.zeta_omega(i)) for i in tail)
        zm = max(upper_q(modes.zeta(i)) for i in tail)
    if slack:  # on the safe side of a rebuild on another machine (SLACK)
        s_r, om, sig = s_r * (1 + SLACK), om * (1 - SLACK), sig * (1 - SLACK)
        zm = min(zm * (1 + SLACK), fmpq(1) - (1 - zm) / 2)
    return TailFacts(n_kept, modes.n - 1, s_r, max(om, fmpq(0)), max(sig, fmpq(0)), zm)


def facts_cover(given: TailFacts, proven: TailFacts) -> bool:
    """Are the facts ``given`` (a proof's) on the safe side of the ``proven`` ones?"""
    return (given.n_kept == proven.n_kept and given.n_modes == proven.n_modes
            and given.s_r >= proven.s_r and given.omega_m <= proven.omega_m
            and given.sigma_m <= proven.sigma_m and proven.zeta_max <= given.zeta_max < 1)


def tail_constants(t: dict, P) -> tuple[fmpq, fmpq, fmpq]:
    """(b, c, d) as rationals from the ball bounds of :meth:`TailLoopFamily.tail_terms` and the
    cell's Lyapunov matrix P (rational), in the P-norm of the kept loop:

    ``b >= ||P^1/2 S^-1 m_s|| |theta_R| + ||P^1/2 S^-1 [I;0] S_x|| (||Delta_KR|| + ...)``,
    ``c >= ||Gamma_R|| ||tau S P^-1/2|| + ||Delta_RK|| ||S_x^-1 [I 0] S P^-1/2||``, d as bounded.
    """
    with prec():
        Pa = arb_mat(P)
        Pi = Pa.inv()

        def pnorm(v: arb_mat, M: arb_mat) -> arb:  # sqrt of v' M v (a column) or lam_max(v' M v)
            G = v.transpose() * M * v
            if G.nrows() == 1:
                g = G[0, 0]
                return g.upper().sqrt() if g.upper() > 0 else arb(0)
            lam = lam_max_upper(G)
            return lam.sqrt() if lam > 0 else arb(0)

        b = pnorm(t["ms"], Pa) * t["cthR"] + pnorm(t["Zin"], Pa) * t["kr"]
        if t["ms2"] is not None:
            b = b + pnorm(t["ms2"], Pa) * t["cR"]
        c = t["GR"] * pnorm(t["tauS"].transpose(), Pi) + t["dRK"] * pnorm(t["Yout"].transpose(), Pi)
        return upper_q(b.upper()), upper_q(c.upper()), upper_q(t["d"])


def _lam_max_q(P) -> fmpq:
    """A rational >= lambda_max(P), proved by an exact LDL' of ``lam I - P``."""
    from flint import fmpq_mat

    n = P.nrows()
    Pf = np.array([[float(P[i, j]) for j in range(n)] for i in range(n)])
    hi = to_fmpq(float(np.linalg.eigvalsh(0.5 * (Pf + Pf.T))[-1]) * (1 + 1e-6) + 1e-300)
    for _ in range(60):
        M = fmpq_mat(n, n)
        for i in range(n):
            M[i, i] = hi
        if is_positive_definite(M - P)[0]:
            return hi
        hi = hi * 2
    raise ArithmeticError("no upper bound of lambda_max(P) proved")


class TailLoopFamily(SampledLoop):
    """The sampled loop on the FE link with every mode: modes 0..K kept, the tail bounded.

    Its modal basis spans the kept modes' frequencies (angles ~ rates / omega_K), hence a
    looser condition-number limit on the cells' coordinates.

    Parameters
    ----------
    modes : FEModes
    n_kept : int
        K.
    disturbance : DisturbanceParams
    lin, sim
        As for :class:`SampledLoop`.
    """

    COND_MAX = 1e6
    #: The margin the tail's small gain needs is small: more of it goes to the cell's delta.
    SPEND = 0.75

    def __init__(self, modes: FEModes, n_kept: int, disturbance, lin: DiscreteLinear,
                 sim: SimulationParams, facts: TailFacts | None = None):
        super().__init__(modal_plant(modes, n_kept, disturbance), lin, sim)
        self.modes, self.n_kept, self.disturbance = modes, int(n_kept), disturbance
        self.facts = tail_facts(modes, n_kept) if facts is None else facts
        with prec():
            n, N = self.n, self.N
            # the column of s_k+1 a measurement offset on theta_m (and on theta_dot_m) adds
            D, B = self.lin.D, self.lin.B
            ms = arb_mat(N, 1)
            ms2 = arb_mat(N, 1)
            g = self.plant.G
            ang = D[0, 0] + D[0, 1] * self.fb  # tau per rad of theta_m (the filter differentiates it)
            for i in range(n):
                ms[i, 0] = g[i, 0] * ang
                ms2[i, 0] = g[i, 0] * D[0, 1]
            if self.filt:
                ms[n, 0] = 1
                ms[n + 1, 0] = self.fb
            for i in range(self.nz):
                ms[n + self.nf + i, 0] = B[i, 0] + B[i, 1] * self.fb
                ms2[n + self.nf + i, 0] = B[i, 1]
            self.ms, self.ms2 = ms, (ms2 if not self.filt else None)
            self.tau_th = ang
            self.tau_td = arb(0) if self.filt else D[0, 1]

    def tail_terms(self, alpha: float, S: np.ndarray, r: float) -> dict:
        """Rigorous (ball) bounds of the tail blocks for the cell |a - alpha| <= r (docstring)."""
        key = (float(alpha), float(r), S.tobytes())
        if getattr(self, "_tail_key", None) == key:
            return self._tail_val
        out = self._tail_terms_new(alpha, S, r)
        self._tail_key, self._tail_val = key, out
        return out

    def _tail_terms_new(self, alpha: float, S: np.ndarray, r: float) -> dict:
        f = self.facts
        h = ball(self.h)
        d = self.disturbance
        n, N = self.n, self.N
        Sb = bmat(S)
        Si = Sb.inv()
        Sx, Sxi = bmat(self.plant.Sx), self._Sxi
        SR = arb(f.s_r)
        zm = arb(f.zeta_max)
        om = arb(f.omega_m)
        sig = arb(f.sigma_m)
        kbar = (abs(ball(d.c) - ball(d.b) * ball(alpha)) + ball(d.b) * ball(r)).upper()
        gK = norm2_upper(Sxi * self.plant.G)
        cK = norm2_upper(self.plant.c_td * Sx)
        if f.s_r == 0:
            gR = cR = cthR = arb(0)
        else:
            gR = (SR * (1 + zm)).sqrt()
            cR = (SR / (1 - zm)).sqrt()
            cthR = cR / om
        # the coupling X = k [[0, g_K c_R], [g_R c_K, g_R c_R]] of the block-diagonal A0 = diag(A_K, A_R)
        xKR, xRK, xRR = ((kbar * u * v).upper() for u, v in ((gK, cR), (gR, cK), (gR, cR)))
        Xn = (xKR + xRK + xRR).upper()
        A = self.plant.A0 + self.plant.A1 * ball(alpha)
        muK = (lam_max_upper(balls.sym(Sxi * A * Sx))
               + ball(r) * norm2_upper(Sxi * self.plant.A1 * Sx)).upper()
        mu0 = -sig if muK < -sig else muK  # the block-diagonal generator's log-norm, from above
        x = (mu0 + Xn).upper()
        G = (x * h).exp() if x > 0 else arb(1)  # >= every exp factor of Duhamel's formula on [0, h]
        # Delta(t) = expm(A t) - expm(A0 t) = int_0^t expm(A0 (t - s)) X expm(A s) ds, block by block:
        # ||Delta|| <= t Xn G; ||Delta_KK|| <= xKR Xn t^2/2 G; ||Delta_KR|| <= xKR t G;
        # ||Delta_RK|| <= t G (xRK + xRR Xn t / 2); ||Delta_RR|| <= t Xn G; the ZOH input integrals
        # (Gamma - Gamma0) = int_0^h Delta(t) g dt likewise
        h2, h3 = h * h / 2, h * h * h / 6
        dKK = xKR * Xn * h2 * G
        dKR = xKR * h * G
        dRK = h * G * (xRK + xRR * Xn * h / 2)
        dRR = h * Xn * G
        dGK = (gK * xKR * Xn * h3 + gR * xKR * h2) * G
        dGR = (gK * (xRK * h2 + xRR * Xn * h3) + gR * Xn * h2) * G
        kappa = ((1 + zm) / (1 - zm)).sqrt()
        if f.s_r == 0:
            GR0 = arb(0)
        else:
            lim = 2 * kappa * (1 + 2 * zm) / om
            GR0 = SR.sqrt() * (h if h < lim else lim)
        GR = GR0 + dGR
        Zin = _sub(Si, 0, N, 0, n) * Sx  # S^-1 [I; 0] S_x
        Yout = Sxi * _sub(Sb, 0, n, 0, N)  # S_x^-1 [I 0] S
        Fx_in, Fx_out = norm2_upper(Zin), norm2_upper(Yout)
        tauS = self.tau_row * Sb
        tth, ttd = abs(self.tau_th), abs(self.tau_td)
        meas = tth * cthR + ttd * cR  # |tau| per unit tail W-norm through the measurement
        delta_ss = Fx_in * (dKK * Fx_out + dGK * frob_upper(tauS))
        dd = (-sig * h).exp() + dRR + GR * meas
        out = {"delta_ss": delta_ss.upper(), "d": dd.upper(), "Zin": Zin, "Yout": Yout,
               "ms": Si * self.ms, "ms2": (Si * self.ms2) if self.ms2 is not None else None,
               "cthR": cthR, "cR": cR, "kr": (dKR + dGK * meas).upper(), "tauS": tauS, "GR": GR,
               "dRK": dRK}
        if getattr(self, "debug", False):
            out.update(Xn=Xn, dKK=dKK, dKR=dKR, dGK=dGK, dGR=dGR, gK=gK, cK=cK, gR=gR, muK=muK, GR0=GR0,
                       Fx_in=Fx_in, Fx_out=Fx_out)
        return out

    def extra_delta(self, alpha: float, S: np.ndarray, r: float) -> arb:
        """The tail's share of the cell's delta (the intra-sample coupling of the kept block)."""
        with prec():
            return self.tail_terms(alpha, S, r)["delta_ss"]

    def tail_check(self, alpha: float, S: np.ndarray, r: float, P, margin: fmpq
                   ) -> tuple[bool, dict, str]:
        """The cell's small-gain condition with its proven constants (exact rationals).

        Returns (passed, the rationals of the artefact, the reason if not).
        """
        from verify.certify.proofs import q_text

        with prec():
            t = self.tail_terms(alpha, S, r)
            lam_hi = _lam_max_q(P)
            a2 = 1 - margin / lam_hi
            b, c, dq = tail_constants(t, P)
            b, c, dq = (v * (1 + SLACK) for v in (b, c, dq))
        ok, why = tail_condition(a2, b, c, dq)
        data = {"lam_max": q_text(lam_hi), "b": q_text(b), "c": q_text(c), "d": q_text(dq)}
        return ok, data, why


# --------------------------------------------------------------------------- the covering
@dataclass(frozen=True)
class Cell:
    """One certified cell [lo, hi] inside [alpha - radius, alpha + radius].

    Attributes
    ----------
    alpha, radius : float
    spectral_radius : float
        rho(T(alpha)) at the centre (float diagnostic).
    delta : float
        delta of the cell (the proof's rational, rounded up to a float).
    margin : float
        The proved margin (every ``P - rho^2 (T + D)'P(T + D) > margin I``; 0 if none).
    exact : str
        ``"pass"`` or ``"fail: ..."``.
    lo, hi : float
    S : ndarray or None
        Coordinates of the cell.
    proof : tuple or None
        ``(P, (T_a, T_b), delta, rho^2, margin, norms)`` as rationals (what the artefact holds:
        the rounded maps at the cell's ends; norms the proven spectral-norm bounds of P T_end
        and P, or None for Frobenius norms).
    tail : dict or None
        The tail's small-gain constants (:class:`TailLoopFamily`), rationals as text.
    scale : float
        The scale of the curvature bound's coordinates diag(S_x, scale).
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
    tail: dict | None = field(default=None, compare=False, repr=False)
    scale: float = 1.0


@dataclass(frozen=True)
class SampledCertificate:
    """Result of :func:`cover`.

    Attributes
    ----------
    holds : bool
        Every cell was certified exactly and the cells cover the interval.
    cells : tuple of Cell
    reason : str
        Why not (naming the failing condition and the alpha), or ``""``.
    alpha_lo, alpha_hi : float
    decay_rate : float
        The certified decay-rate margin sigma [1/s].
    max_spectral_radius : float
        Largest spectral radius at the cell centres (float diagnostic).
    source : str
        How the controller's map was obtained (:class:`verify.certify.linearise.DiscreteLinear`).
    tail : TailFacts or None
        For the every-mode certificate.
    plant : str
        What the kept plant is.
    plant_coords : ndarray or None
        The plant coordinates S_x of the bounds (the proof artefact's, for the gate).
    """

    holds: bool
    cells: tuple[Cell, ...]
    reason: str
    alpha_lo: float
    alpha_hi: float
    decay_rate: float
    max_spectral_radius: float
    source: str = ""
    tail: TailFacts | None = None
    plant: str = ""
    plant_coords: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return len(self.cells)


def _lyapunov(Tt: np.ndarray, rho: float, spend: float = _SPEND) -> tuple[np.ndarray, float, float]:
    """P with (rho T)' P (rho T) - P = -I; returns P, its float margin and the allowed delta
    (the fraction ``spend`` of the margin, with the spectral norms of PT and P)."""
    A = rho * Tt
    P = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(A.shape[0]))
    P = 0.5 * (P + P.T)
    m = float(np.linalg.eigvalsh(P - A.T @ P @ A)[0])
    nPT = float(np.linalg.norm(P @ Tt, 2))
    nP = float(np.linalg.norm(P, 2))
    # largest delta with rho^2 (2 delta nPT + delta^2 nP) <= spend m
    c = spend * m / (rho * rho)
    dmax = (-nPT + math.sqrt(nPT * nPT + nP * c)) / nP if nP > 0 else math.inf
    return P, m, dmax


def _coords_score(T: np.ndarray, S: np.ndarray, spend: float = _SPEND) -> float:
    """How wide a cell the coordinates S let :func:`cover` prove (floats; larger is better).

    A cell's perturbation budget is the largest delta the Lyapunov margin of ``S^-1 T S``
    absorbs; the curvature bound it must cover grows with the condition number of S (the
    bounds carry ``||S^-1||`` and ``||S||``). So the score is budget over condition number."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an ill-conditioned Lyapunov solve scores low, by design
        try:
            Tt = np.linalg.solve(S, T @ S)
            P, m, dmax = _lyapunov(Tt, 1.0, spend)
        except (np.linalg.LinAlgError, ValueError):
            return -math.inf
    score = dmax / float(np.linalg.cond(S))
    return score if math.isfinite(score) and m > 0 else -math.inf


def _norms(Pq, Tq) -> tuple[fmpq, fmpq]:
    """Candidate bounds (n_PT, n_P) of the spectral norms: the float norms raised by 1e-6 and a
    hair, as short dyadics (:func:`verify.certify.proofs.norm_bounds_ok` proves them)."""
    P = balls.mid(arb_mat(Pq))
    T = balls.mid(arb_mat(Tq))
    out = []
    for X in (P @ T, P):
        v = float(np.linalg.norm(X, 2)) * (1 + 1e-6) + 1e-300
        e = math.floor(math.log2(v)) - 30
        out.append(fmpq(math.ceil(v / 2.0**e)) * (fmpq(2) ** e if e >= 0 else fmpq(1, 2 ** (-e))))
    return out[0], out[1]


def _proved_margin(Pq, Tqs, dq, r2, m_float: float, norms=None) -> tuple[fmpq | None, str]:
    """The largest printed margin (3 digits) at which the cell's exact check passes at every
    matrix of ``Tqs`` (its ends)."""
    last = ""
    for cand in lower_candidates(m_float, MARGIN_DIGITS):
        ok, why = True, ""
        for Tq in Tqs:
            ok, why = check_cell(Pq, Tq, dq, r2, cand.value, norms)
            if not ok:
                break
        if ok:
            return to_fmpq(cand.value), ""
        last = why
    return None, last


def _endpoint_margins(P: np.ndarray, E: list[np.ndarray], rho: float) -> tuple[float, float, float]:
    """(min over E of lambda_min(P - rho^2 E'PE), max ||P E||_2, ||P||_2), floats."""
    lam = min(float(np.linalg.eigvalsh(P - rho * rho * (X.T @ P @ X))[0]) for X in E)
    return lam, max(float(np.linalg.norm(P @ X, 2)) for X in E), float(np.linalg.norm(P, 2))


def cover(family: Family, alpha_lo: float, alpha_hi: float, h: float, *, decay_rate: float = 0.0,
          max_cells: int = 600, r_start: float | None = None) -> SampledCertificate:
    """Certify ``rho(T(alpha)) < exp(-decay_rate h)`` for every alpha in the interval.

    Each cell [a, b] is proved by a *vertex* check (the module docstring's step 3 at its two
    ends): with ``T_q(t) = (1 - t) T_a + t T_b`` the interpolation of the cell's rounded end
    maps and ``||T(alpha) - T_q(t)|| <= delta = max_end ||T_end - T~(end)|| + L2 (b - a)^2 / 8``
    (the interpolation error of a C^2 map), ``P - rho^2 T_q(t)' P T_q(t)`` is concave in t, so
    its bound at both ends, with ``mu`` from the larger of ``||P T_a||, ||P T_b||`` (convex in
    t), bounds it on the whole cell: two exact checks per cell, and the first-order variation
    of T over the cell costs nothing -- only its curvature does.

    Parameters
    ----------
    family : Family
        With ``extra_delta`` and ``tail_check`` (:class:`TailLoopFamily`) the tail's share
        of delta is added to each cell and its small-gain condition checked too.
    alpha_lo, alpha_hi : float
        The interval (alpha_lo <= alpha_hi).
    h : float
        Sample period [s] (scales the decay-rate margin).
    decay_rate : float
        sigma >= 0 [1/s].
    max_cells : int
        Give up (holds = False, with the reason) beyond this many cells.
    r_start : float, optional
        First cell radius (default 1/20 of the interval).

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
    with prec():
        r2 = upper_q((2 * ball(decay_rate) * ball(h)).exp()) if decay_rate > 0 else fmpq(1)
    width = hi - lo
    r = r_start if r_start is not None else max(width / 20.0, 1e-12)
    r_min = max(width, 1.0) * 1e-9
    cells: list[Cell] = []
    a = lo
    worst = 0.0
    spend = float(getattr(family, "SPEND", _SPEND))

    def result(ok: bool, why: str) -> SampledCertificate:
        return SampledCertificate(ok, tuple(cells), why, lo, hi, decay_rate, worst)

    while True:
        # the cell is [a, b] with float ends; the next cell starts at exactly b, so the
        # union is the interval in exact arithmetic, and the radius used for the bound
        # is rounded up so that [c - r, c + r] contains [a, b] exactly
        b = hi if a + 2.0 * r >= hi else a + 2.0 * r
        c = a + 0.5 * (b - a)
        r_cell = math.nextafter(max(c - a, b - c), math.inf) if b > a else 0.0
        kind, got, sr = _try_cell(family, a, b, c, r_cell, h, decay_rate, rho, r2, spend)
        worst = max(worst, sr)
        if kind == "unstable":
            return result(False, got)
        if kind in ("wide", "unproved") and b > a and r > r_min:
            r = 0.5 * r
            continue
        if kind == "wide":
            return result(False, got)
        cells.append(got)
        if got.exact != "pass":
            return result(False, f"cell alpha in [{a:.10g}, {b:.10g}]: {got.exact[6:]}")
        if b >= hi:
            return result(True, "")
        a = b
        if len(cells) >= max_cells:
            return result(False, f"gave up after {max_cells} cells at alpha = {a:.10g} (the "
                                 "margin is too small for the curvature bound)")
        r = 2.0 * r


def _try_cell(family: Family, a: float, b: float, c: float, r_cell: float, h: float, decay_rate: float,
              rho: float, r2, spend: float) -> tuple[str, Any, float]:
    """One attempt at the cell [a, b] (centre c, radius r_cell) of :func:`cover`: (what, result, the
    spectral radius at c). what is ``"unstable"`` (result: the reason), ``"wide"`` (the ends'
    Lyapunov decrease does not cover the perturbation bound; result: the reason), ``"unproved"``
    (the exact check failed: result, the failing :class:`Cell`) or ``"cell"`` (a proved cell, or
    one whose tail check failed)."""
    extra = getattr(family, "extra_delta", None)
    tail_check = getattr(family, "tail_check", None)
    T = family.matrix(c)
    sr = float(np.max(np.abs(np.linalg.eigvals(T)))) if T.size else 0.0
    if not sr * rho < 1.0:
        return "unstable", (f"at alpha = {c:.10g} the sampled loop has spectral radius "
                            f"{sr:.12g} (growth rate {math.log(sr) / h if sr > 0 else -math.inf:.4g} "
                            f"1/s) >= exp(-{decay_rate:g} h): not stable with the required margin"), sr
    S = family.coords(c, T)
    Tt_f = np.linalg.solve(S, T @ S)
    P, m, _ = _lyapunov(Tt_f, rho, spend)
    Ta, Tb, L2b = family.cell_ends(a, b, S, r_cell)
    with prec():
        Tqa = rational_matrix(balls.mid(Ta), bits=ROUND_BITS)
        Tqb = rational_matrix(balls.mid(Tb), bits=ROUND_BITS)
        e0 = frob_upper(arb_mat(Tqa) - Ta)
        e1 = frob_upper(arb_mat(Tqb) - Tb)
        delta = ((e0 if e0 > e1 else e1) + L2b * ball(b - a) * ball(b - a) / 8).upper()
        if extra is not None:
            delta = (delta + extra(c, S, r_cell)).upper()
        dq = upper_q(delta) * (1 + SLACK)
    d_f = float(dq)
    lam, nPT, nP = _endpoint_margins(P, [balls.mid(arb_mat(X)) for X in (Tqa, Tqb)], rho)
    mu_f = rho * rho * (2 * d_f * nPT + d_f * d_f * nP)
    if not (math.isfinite(mu_f) and lam > 0 and mu_f <= spend * lam):
        # the cell is too wide: the ends' Lyapunov decrease, or the curvature's share
        return "wide", (f"near alpha = {c:.10g} no cell can be certified (Lyapunov decrease "
                        f"{lam:.3g} at its ends against a perturbation bound {mu_f:.3g}, "
                        f"spectral radius {sr:.15g}" + (", the tail's coupling included"
                                                        if extra is not None else "") + ")"), sr
    Pq = rational_matrix(P, bits=ROUND_BITS, symmetric=True)
    with prec():
        na, nb = _norms(Pq, Tqa), _norms(Pq, Tqb)
        norms = (max(na[0], nb[0]), max(na[1], nb[1]))
    if not (norm_bounds_ok(Pq, Tqa, norms)[0] and norm_bounds_ok(Pq, Tqb, norms)[0]):
        norms = None  # the Frobenius norms instead
    mq, why = _proved_margin(Pq, (Tqa, Tqb), dq, r2, min(m, lam) * (1 - spend), norms)
    verdict = "pass" if mq is not None else f"fail: exact check: {why}"
    tail = None
    if mq is not None and tail_check is not None:
        tok, tail, twhy = tail_check(c, S, r_cell, Pq, mq)
        if not tok:
            verdict = f"fail: {twhy}"
    cell = Cell(c, r_cell, sr, float(dq), float(mq) if mq is not None else 0.0, verdict,
                a, b, S, (Pq, (Tqa, Tqb), dq, r2, mq, norms), tail, float(getattr(family, "last_scale", 1.0)))
    return ("unproved" if mq is None else "cell"), cell, sr


# --------------------------------------------------------------------------- the certificates
def _refuse(d, why: str, decay_rate: float = 0.0, **more) -> SampledCertificate:
    return SampledCertificate(False, (), why, d.alpha_min, d.alpha_max, decay_rate, math.nan, **more)


def certify_sampled_loop(model: FlexibleLink, ctrl, sim: SimulationParams, *,
                         decay_rate: float = 0.0) -> SampledCertificate:
    """Sampled-data robust stability of the simulated loop over the model's alpha interval.

    Refuses (``holds = False`` with the reason) when the highest kept mode is above the
    Nyquist frequency pi f_s (the kept model cannot represent it), or when the controller
    has no exact one-sample map (:func:`verify.certify.linearise.exact_linearisation`).
    """
    from verify.certify.linearise import NoExactLinearisation

    d = model.disturbance
    fs = float(sim.sample_rate_hz)
    w_top = float(model.omega_modes[-1]) if model.n_modes else 0.0
    if w_top >= math.pi * fs:
        return _refuse(d, f"the highest kept mode ({w_top:.4g} rad/s) is above the Nyquist frequency "
                          f"pi f_s = {math.pi * fs:.4g} rad/s (raise simulation.sample_rate_hz or keep "
                          "fewer modes)", decay_rate)
    try:
        fam = LoopFamily(model, ctrl, sim)
    except NoExactLinearisation as exc:
        return _refuse(d, f"{exc}", decay_rate)
    sc = cover(fam, d.alpha_min, d.alpha_max, fam.h, decay_rate=decay_rate)
    return replace(sc, source=fam.lin.source, plant=fam.plant.what, plant_coords=fam.plant.Sx)


def kept_modes_for(modes: FEModes, fs: float, n_min: int = 0, factor: float = KEEP_FACTOR) -> int:
    """K: the flexible modes of the FE link with omega_i <= factor pi f_s (at least ``n_min``)."""
    lim = factor * math.pi * float(fs)
    K = 0
    for i in range(1, modes.n):
        if upper_f(modes.omega(i)) <= lim:
            K = i
        else:
            break
    return min(max(K, int(n_min)), modes.n - 1)


def certify_sampled_truncation(model: FlexibleLink, ctrl, sim: SimulationParams, *,
                               keep_factor: float = KEEP_FACTOR) -> SampledCertificate:
    """Sampled-data robust stability of ``ctrl`` on the FE link with every mode (module docstring).

    The link is ``model``'s FE mesh (``model.n_elements`` elements, the plant and damping of
    ``model.plant``, pinned basis); the modes up to ``keep_factor`` times the Nyquist frequency
    are kept exactly, at least ``model.n_modes``.
    """
    from verify.certify.linearise import NoExactLinearisation

    d = model.disturbance
    if model.basis != "pinned":
        return _refuse(d, "the model uses the clamped basis; the FE link's modes are the pinned ones "
                          "(discretisation.basis = 'pinned')")
    if model.plant.zeta == 0.0:
        return _refuse(d, "no structural damping (zeta = 0): the omitted modes' one-sample map does not "
                          "contract (||T_yy||_W >= 1), nothing can bound them")
    try:
        check_policy_timing(ctrl, sim)
        lin = exact_linearisation(ctrl)
    except NoExactLinearisation as exc:
        return _refuse(d, f"{exc}")
    modes = fe_modes(model.plant, model.n_elements)
    K = kept_modes_for(modes, sim.sample_rate_hz, model.n_modes, keep_factor)
    fam = TailLoopFamily(modes, K, d, lin, sim)
    sc = cover(fam, d.alpha_min, d.alpha_max, fam.h)
    return replace(sc, source=lin.source, tail=fam.facts, plant=fam.plant.what, plant_coords=fam.plant.Sx)
