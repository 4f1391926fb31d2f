"""Exponential Runge-Kutta integrator for a linear system with scalar nonlinear forcing.

The closed loop of the simulator, between two controller samples, is

    x_dot = L x + g f(s^T x),

with a constant matrix ``L`` (n, n), a constant column ``g`` (n,), a selector
row ``s`` (here: theta_dot) and a scalar forcing ``f`` that differs per run
(it carries the held torque and the run's alpha). Because ``L``, ``g`` and
``s`` are shared by the whole batch, every matrix function below is computed
once, and a step costs one (n + m, n) @ (n, nb) product plus scalar work per
run: the stage values of an exponential Runge-Kutta scheme are only needed
through ``s^T x``, so they are scalars.

The scheme is ETDRK4 of Cox & Matthews (J. Comput. Phys. 176, 430-455, 2002,
eq. 26-29). It integrates the linear part, including the fast flexible modes,
exactly, and the forcing to fourth order. The phi-functions are evaluated
without inverting ``L`` (which is singular: the hub angle is a pure
integrator) through one exponential of an augmented matrix (Higham,
Functions of Matrices, SIAM 2008, Thm. 10.3 / Al-Mohy & Higham 2011):

    expm([[h L, g, 0, ...], [0, J]]) = [[exp(h L), phi_1(h L) g, phi_2(h L) g, ...], [0, exp(J)]],

with ``J`` the nilpotent shift and ``phi_k(z) = sum_j z^j / (j + k)!``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["phi_vectors", "Etdrk4", "Etdrk4Stack"]


def phi_vectors(A: np.ndarray, b: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``exp(A)`` and the vectors ``phi_j(A) b`` for j = 1..k.

    Parameters
    ----------
    A : ndarray, (n, n)
        Matrix argument (already multiplied by the step, e.g. ``h L``).
    b : ndarray, (n,)
        Vector the phi-functions act on.
    k : int
        Highest phi-function (>= 1).

    Returns
    -------
    E : ndarray, (n, n)
        ``exp(A)``.
    P : ndarray, (k, n)
        Row ``j - 1`` is ``phi_j(A) b``.

    Notes
    -----
    One call of :func:`scipy.linalg.expm` on the (n + k, n + k) matrix
    ``[[A, b e_1^T], [0, J_k]]`` with ``J_k`` the k x k upper shift; no
    inverse of ``A`` is formed, so ``A`` may be singular.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n) or b.shape != (n,) or int(k) < 1:
        raise ValueError(f"phi_vectors: expected A (n, n), b (n,), k >= 1; got {A.shape}, "
                         f"{b.shape}, {k!r}")
    k = int(k)
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n] = b
    for j in range(k - 1):
        M[n + j, n + j + 1] = 1.0
    X = scipy.linalg.expm(M)
    return X[:n, :n], X[:n, n:n + k].T.copy()


@dataclass(frozen=True)
class Etdrk4:
    """Cox-Matthews ETDRK4 step for ``x_dot = L x + g f(x[sel])``, batched over columns.

    Build with :meth:`build`. States are stored as columns, ``X`` of shape
    (n, nb), so that the selected component ``X[sel]`` and every output row
    are contiguous.

    Attributes
    ----------
    h : float
        Step [s].
    sel : int
        Index of the state the forcing depends on.
    P : ndarray, (n + 1 + m, n)
        Stacked rows ``exp(h L)``, ``s^T exp(h L / 2)`` and the ``m`` output
        rows ``C``: ``P @ X`` gives all linear work of a step in one product.
    W : ndarray, (n, 3)
        Columns ``h (phi1 - 3 phi2 + 4 phi3) g``, ``2 h (phi2 - 2 phi3) g`` and
        ``h (4 phi3 - phi2) g``, all at ``h L``; they multiply
        ``f(x)``, ``f(a) + f(b)`` and ``f(c)``.
    s_half : float
        ``s^T (h/2) phi1(h L / 2) g``: a stage's selected state per unit forcing.
    q_half : float
        ``s^T exp(h L / 2) (h/2) phi1(h L / 2) g``.
    """

    h: float
    sel: int
    P: np.ndarray
    W: np.ndarray
    s_half: float
    q_half: float

    @classmethod
    def build(cls, L: np.ndarray, g: np.ndarray, sel: int, h: float,
              C: np.ndarray | None = None) -> Etdrk4:
        """Precompute the step matrices.

        Parameters
        ----------
        L : ndarray, (n, n)
            Linear part [1/s].
        g : ndarray, (n,)
            Direction of the scalar forcing.
        sel : int
            Index of the state the forcing depends on.
        h : float
            Step [s], > 0.
        C : ndarray, (m, n), optional
            Output rows evaluated on the state at the start of each step.
        """
        L = np.asarray(L, dtype=float)
        g = np.asarray(g, dtype=float)
        n = L.shape[0]
        if not (h > 0 and np.isfinite(h)):
            raise ValueError(f"step h must be finite and > 0 s, got {h!r}")
        if not 0 <= sel < n:
            raise ValueError(f"sel must index a state in [0, {n}), got {sel!r}")
        C = np.zeros((0, n)) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
        E, (p1, p2, p3) = phi_vectors(h * L, g, 3)
        E2, (q1,) = phi_vectors(0.5 * h * L, g, 1)
        half = 0.5 * h * q1
        P = np.vstack([E, E2[sel][None, :], C])
        W = np.stack([h * (p1 - 3 * p2 + 4 * p3), 2 * h * (p2 - 2 * p3), h * (4 * p3 - p2)], axis=1)
        return cls(h=float(h), sel=int(sel), P=P, W=W, s_half=float(half[sel]),
                   q_half=float((E2 @ half)[sel]))

    @property
    def n_states(self) -> int:
        """State dimension n."""
        return self.W.shape[0]

    @property
    def n_rows(self) -> int:
        """Rows of :meth:`linear`'s result, n + 1 + m."""
        return self.P.shape[0]

    def linear(self, X: np.ndarray) -> np.ndarray:
        """``P @ X``: rows ``exp(h L) X``, ``s^T exp(h L / 2) X`` and ``C X``, (n + 1 + m, nb)."""
        return self.P @ X

    def advance(self, X: np.ndarray, Y: np.ndarray, f: Callable[[np.ndarray, np.ndarray], None],
                work: np.ndarray) -> np.ndarray:
        """Advance every column of ``X`` by one step, given ``Y = self.linear(X)``.

        Parameters
        ----------
        X : ndarray, (n, nb)
            States at the start of the step, one run per column.
        Y : ndarray, (n + 1 + m, nb)
            ``self.linear(X)``.
        f : callable
            ``f(y, out)`` writes the scalar forcing of each run, a function of
            its selected state ``y`` (nb,), into ``out`` (nb,). Held inputs are
            folded into ``f``.
        work : ndarray, (4, nb)
            Scratch space, overwritten.

        Returns
        -------
        ndarray, (n, nb)
            States after the step (a new array).
        """
        adv = self.stepper(X.shape[1], f, work=work)
        return adv(X, Y, np.empty((self.W.shape[0], X.shape[1])))

    def stepper(self, nb: int, f: Callable[[np.ndarray, np.ndarray], None], *,
                work: np.ndarray | None = None
                ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """:meth:`advance` for a batch of ``nb`` runs and one forcing, as a closure with its scratch.

        Returns ``adv(X, Y, out) -> out``: the ETDRK4 step of the ``nb`` columns
        of ``X`` (with ``Y = self.linear(X)``) written into ``out`` (n, nb),
        which must not overlap ``X`` or ``Y``. It allocates nothing and looks
        nothing up per call (the simulator calls it once per sample); this is
        the only use of the step formula (:func:`_stepper`) for one plant; :meth:`advance` calls it.

        Parameters
        ----------
        nb : int
            Batch size (columns).
        f : callable
            ``f(y, out)``, as for :meth:`advance`.
        work : ndarray, (4, nb), optional
            Scratch rows to use (default: allocated here).
        """
        # scalars as 0-d float64 arrays: the same arithmetic as with Python floats, but
        # ~0.15 us less per ufunc call (no scalar conversion; measured, numpy 2.4)
        W = self.W
        return _stepper(self.W.shape[0], self.sel, np.array(self.s_half),
                        np.array(self.q_half - self.s_half), np.array(2.0 * self.s_half),
                        lambda w012, out: np.matmul(W, w012, out=out), nb, f, work)

    def step(self, X: np.ndarray, f: Callable[[np.ndarray], np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray]:
        """Advance every column of ``X`` by one step ``h`` (convenience form).

        Parameters
        ----------
        X : ndarray, (n, nb)
            States at the start of the step.
        f : callable
            ``f(y) -> (nb,)``, the scalar forcing as a function of the selected state.

        Returns
        -------
        X_next : ndarray, (n, nb)
            States after the step.
        Y_out : ndarray, (m, nb)
            The output rows ``C`` applied to ``X`` (the start of the step).
        """
        X = np.asarray(X, dtype=float)
        Y = self.linear(X)

        def f_out(y: np.ndarray, out: np.ndarray) -> None:
            out[...] = f(y)

        X_next = self.advance(X, Y, f_out, np.empty((4, X.shape[1])))
        return X_next, Y[self.W.shape[0] + 1:]


def _stepper(n: int, sel: int, sh: np.ndarray, c_half: np.ndarray, two_sh: np.ndarray,
             combine: Callable[[np.ndarray, np.ndarray], None], nb: int,
             f: Callable[[np.ndarray, np.ndarray], None], work: np.ndarray | None
             ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """The ETDRK4 step (Cox & Matthews eq. 26-29), written once for :class:`Etdrk4` and
    :class:`Etdrk4Stack`.

    ``sh``, ``c_half``, ``two_sh`` are ``s_half``, ``q_half - s_half`` and ``2 s_half``:
    0-d arrays (one plant) or (nb,) arrays (one plant per run); ``combine(w012, out)``
    writes ``W [N(x_n), N(a) + N(b), N(c)]`` into ``out`` (n, nb).
    """
    if work is None:
        work = np.empty((4, nb))
    # rows: N(x_n), N(a) (then N(a) + N(b)), N(c), N(b); W multiplies the first three
    w0, w1, w2, w3 = work[0], work[1], work[2], work[3]
    w012 = work[:3]
    y = np.empty(nb)  # the selected state of a stage
    tmp = np.empty(nb)
    multiply, add = np.multiply, np.add

    def adv(X: np.ndarray, Y: np.ndarray, out: np.ndarray) -> np.ndarray:
        # ufuncs with a positional out (a little cheaper than out=)
        Yh = Y[n]
        f(X[sel], w0)                       # N(x_n)
        multiply(w0, sh, y)
        add(Yh, y, y)                       # a: s^T exp(hL/2) x + s_half N(x_n)
        f(y, w1)                            # N(a)
        multiply(w1, sh, y)
        add(y, Yh, y)                       # b: s^T exp(hL/2) x + s_half N(a)
        f(y, w3)                            # N(b)
        multiply(w0, c_half, y)
        add(Y[sel], y, y)
        multiply(w3, two_sh, tmp)
        add(y, tmp, y)                      # c: s^T exp(hL) x + (q_half - s_half) N(x_n)
        #                                          + 2 s_half N(b)
        f(y, w2)                            # N(c)
        add(w1, w3, w1)                     # N(a) + N(b)
        combine(w012, out)
        add(out, Y[:n], out)
        return out

    return adv


def _grouped(A: np.ndarray, groups: int) -> np.ndarray:
    """View of (r, groups * npl) columns as (npl, r, groups): plant-major, for a stacked matmul."""
    r = A.shape[0]
    return A.reshape(r, groups, A.shape[1] // groups).transpose(2, 0, 1)


@dataclass(frozen=True, eq=False)
class Etdrk4Stack:
    """ETDRK4 steps of ``npl`` different linear parts (one plant per run), in ``groups`` repeats.

    The batch has ``groups * npl`` columns; column ``c npl + p`` belongs to plant
    ``p`` (block ``c`` of :func:`design.simulate.simulate_plants`, e.g. one
    controller per block on the same plants). The step is :class:`Etdrk4`'s with
    every matrix and scalar per plant; the products are stacked matrix products,
    one small (rows, n) @ (n, groups) per plant, and a per-column contraction for
    the combination of the stage terms, so a column agrees with its own
    :class:`Etdrk4` to rounding (not bit for bit; tests/unit/test_simulate.py).
    Built with :meth:`of`.

    Attributes
    ----------
    h : float
        Step [s] (the same for every run).
    sel : int
        Index of the state the forcing depends on (the same for every run).
    groups : int
        Repeats of the plant list along the batch.
    P : ndarray, (npl, n + 1 + m, n)
        ``steps[p].P`` in ``P[p]``.
    W : ndarray, (npl, n, 3)
        ``steps[p].W`` in ``W[p]``.
    s_half, q_half : ndarray, (npl,)
    """

    h: float
    sel: int
    groups: int
    P: np.ndarray
    W: np.ndarray
    s_half: np.ndarray
    q_half: np.ndarray

    @classmethod
    def of(cls, steps: list[Etdrk4], groups: int = 1) -> Etdrk4Stack:
        """Stack single-plant steppers of one size, step and selected state."""
        if not steps:
            raise ValueError("Etdrk4Stack.of needs at least one stepper")
        if not (isinstance(groups, int) and groups >= 1):
            raise ValueError(f"groups must be an integer >= 1, got {groups!r}")
        h, sel, shape = steps[0].h, steps[0].sel, steps[0].P.shape
        for i, st in enumerate(steps):
            if st.h != h or st.sel != sel or st.P.shape != shape:
                raise ValueError(f"stepper {i} has h = {st.h!r}, sel = {st.sel!r}, P {st.P.shape}; "
                                 f"expected {h!r}, {sel!r}, {shape} like stepper 0")
        return cls(h=h, sel=sel, groups=groups, P=np.stack([st.P for st in steps]),
                   W=np.stack([st.W for st in steps]),
                   s_half=np.array([st.s_half for st in steps]),
                   q_half=np.array([st.q_half for st in steps]))

    @property
    def n_states(self) -> int:
        """State dimension n."""
        return self.W.shape[1]

    @property
    def n_rows(self) -> int:
        """Rows of ``linear``'s result, n + 1 + m."""
        return self.P.shape[1]

    @property
    def nb(self) -> int:
        """Columns of the batch, groups * npl."""
        return self.groups * self.P.shape[0]

    def linear(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Column ``c npl + p`` of the result is ``P[p] @ X[:, c npl + p]``, (n + 1 + m, nb).

        ``X`` must be C-contiguous (n, nb); so must ``out`` if given.
        """
        out = np.empty((self.n_rows, X.shape[1])) if out is None else out
        np.matmul(self.P, _grouped(X, self.groups), out=_grouped(out, self.groups))
        return out

    def stepper(self, nb: int, f: Callable[[np.ndarray, np.ndarray], None], *,
                work: np.ndarray | None = None
                ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """As :meth:`Etdrk4.stepper`; ``nb`` must equal :attr:`nb` (``out`` C-contiguous)."""
        if nb != self.nb:
            raise ValueError(f"Etdrk4Stack holds {self.nb} runs, got a batch of {nb}")
        g = self.groups
        # W per column, (3, n, nb): one contraction over the three stage terms (cheaper here
        # than a stacked per-plant product: measured 12 vs 21-35 ns per run, numpy 2.4)
        Wc = np.ascontiguousarray(np.tile(self.W.transpose(2, 1, 0), (1, 1, g)))
        sh = np.tile(self.s_half, g)
        qh = np.tile(self.q_half, g)
        einsum = np.einsum

        def combine(w012: np.ndarray, out: np.ndarray) -> None:
            einsum("kib,kb->ib", Wc, w012, out=out)

        return _stepper(self.W.shape[1], self.sel, sh, qh - sh, 2.0 * sh, combine, nb, f, work)
