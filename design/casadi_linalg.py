"""Matrix functions written in casadi operations, so that the design NLP has exact derivatives.

casadi differentiates any expression built from its operations (algorithmic differentiation,
AD); it has no matrix exponential, Lyapunov or Riccati solver of its own. Each function here
is a fixed sequence of products and linear solves -- so AD goes straight through it -- that
converges to the exact answer to machine precision for the inputs it is used on:

* :func:`expm` -- scaling and squaring with the [8/8] Pade approximant (Higham 2005, the
  number of squarings fixed from a bound on the norm, since it cannot depend on the value);
* :func:`zoh` -- the zero-order-hold discretisation through :func:`expm`;
* :func:`dlyap` -- the discrete Lyapunov equation X = A X A' + Q by doubling (Smith's
  method): after k doublings X holds the first 2^k terms of sum A^i Q A'^i;
* :func:`care` -- the continuous algebraic Riccati equation by the matrix sign function of
  its Hamiltonian (Newton's iteration with norm scaling; Roberts 1980, Byers 1987);
* :func:`matrix_power` -- A^k by repeated squaring;
* :func:`spectral_radius` / :func:`spectral_abscissa` -- eigenvalue functions as casadi
  Callbacks with the analytic first derivative of a simple eigenvalue,
  d|lambda| = Re(conj(lambda) u^H dA v) / (|lambda| u^H v) (left/right eigenvectors u, v).

Every function accepts numpy arrays too (then it returns a casadi DM); tests compare each
with scipy (``tests/unit/test_casadi_linalg.py``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["expm", "zoh", "dlyap", "care", "matrix_power", "spectral_radius", "spectral_abscissa",
           "PADE_THETA"]

#: ||A||_1 below which the [8/8] Pade approximant of exp(A) is accurate to double precision
#: (Higham 2005, Table 2.3: theta_9 = 2.098; we use the [8/8] value 1.49 with margin).
PADE_THETA = 1.49
_PADE8 = [1.0, 1.0 / 2, 7.0 / 60, 1.0 / 60, 1.0 / 624, 1.0 / 9360, 1.0 / 205920, 1.0 / 7207200,
          1.0 / 518918400]


def _mx(x):
    return x if isinstance(x, (ca.MX, ca.SX, ca.DM)) else ca.DM(np.atleast_2d(np.asarray(x, float)))


def expm(M, norm_bound: float):
    """exp(M) of a square casadi matrix whose 1-norm never exceeds ``norm_bound``.

    Parameters
    ----------
    M : casadi MX/SX/DM or ndarray, (n, n)
    norm_bound : float
        An a-priori bound on ||M||_1 over every value ``M`` takes (for example from the bounds
        of the design variables); fixes the number of squarings.

    Returns
    -------
    casadi matrix, (n, n)
    """
    M = _mx(M)
    n = M.shape[0]
    s = max(0, math.ceil(math.log2(max(float(norm_bound), 1e-300) / PADE_THETA)))
    A = M / (2.0**s)
    eye = ca.DM.eye(n)
    P = ca.DM.zeros(n, n) + eye * _PADE8[0]
    Q = ca.DM.zeros(n, n) + eye * _PADE8[0]
    Ak = eye
    for k in range(1, len(_PADE8)):
        Ak = ca.mtimes(Ak, A)
        P = P + _PADE8[k] * Ak
        Q = Q + ((-1.0) ** k) * _PADE8[k] * Ak
    E = ca.solve(Q, P)
    for _ in range(s):
        E = ca.mtimes(E, E)
    return E


def zoh(A, B, h: float, norm_bound: float):
    """(Ad, Bd) of x' = A x + B u with u held over [k h, (k+1) h): ``expm([[A, B], [0, 0]] h)``.

    ``norm_bound`` bounds ||[[A, B], [0, 0]]||_1 h (see :func:`expm`).
    """
    A, B = _mx(A), _mx(B)
    n, m = B.shape
    top = ca.horzcat(A, B)
    Mfull = ca.vertcat(top, ca.DM.zeros(m, n + m)) * float(h)
    E = expm(Mfull, norm_bound)
    return E[:n, :n], E[:n, n:]


def matrix_power(A, k: int):
    """A^k (k >= 0) by repeated squaring."""
    A = _mx(A)
    k = int(k)
    if k < 0:
        raise ValueError(f"matrix_power needs k >= 0, got {k}")
    out = ca.DM.eye(A.shape[0])
    base = A
    while k:
        if k & 1:
            out = ca.mtimes(out, base)
        k >>= 1
        if k:
            base = ca.mtimes(base, base)
    return out


def dlyap(A, Q, doublings: int = 40):
    """X = sum_{i < 2^doublings} A^i Q A'^i, the solution of X = A X A' + Q for a Schur-stable A.

    With spectral radius r < 1 the omitted tail is of order r^(2^doublings): 40 doublings reach
    1e12 terms, enough for r up to 1 - 1e-10.
    """
    A, Q = _mx(A), _mx(Q)
    X, Ak = Q, A
    for _ in range(int(doublings)):
        X = X + ca.mtimes([Ak, X, Ak.T])
        Ak = ca.mtimes(Ak, Ak)
    return 0.5 * (X + X.T)


def care(A, B, Q, R, iterations: int = 25, refinements: int = 1):
    """The stabilising solution X of A'X + XA - X B R^-1 B' X + Q = 0.

    Matrix sign function of the Hamiltonian H = [[A, -B R^-1 B'], [-Q, -A']] by Newton's
    iteration Z <- (c Z + (c Z)^-1) / 2 with Frobenius scaling c = sqrt(||Z^-1|| / ||Z||); then
    [W12; W22 + I] X = -[W11 + I; W21] in the least-squares sense, W = sign(H); then
    ``refinements`` Newton-Kleinman steps (each a Lyapunov equation, solved through its
    Kronecker form) polish it: the sign function alone loses digits on poorly scaled problems
    (the link's omega_N^2 ~ 1e5 beside weights of 1e-6), the Newton steps converge
    quadratically from it. Needs (A, B) stabilisable and (Q, A) detectable (no eigenvalue of H
    on the imaginary axis).
    """
    A, B, Q, R = (_mx(v) for v in (A, B, Q, R))
    n = A.shape[0]
    G = ca.mtimes([B, ca.solve(R, B.T)])
    Z = ca.vertcat(ca.horzcat(A, -G), ca.horzcat(-Q, -A.T))
    for _ in range(int(iterations)):
        Zi = ca.inv(Z)
        # scaling speeds the first iterations up (Higham 2008, sec. 5.5); the Frobenius form
        # is smooth, unlike the determinant's through a pivoted LU
        c = ca.sqrt(ca.norm_fro(Zi) / ca.norm_fro(Z))
        Z = 0.5 * (c * Z + Zi / c)
    W11, W12 = Z[:n, :n], Z[:n, n:]
    W21, W22 = Z[n:, :n], Z[n:, n:]
    eye = ca.DM.eye(n)
    lhs = ca.vertcat(W12, W22 + eye)
    rhs = -ca.vertcat(W11 + eye, W21)
    X = ca.solve(ca.mtimes(lhs.T, lhs), ca.mtimes(lhs.T, rhs))
    X = 0.5 * (X + X.T)
    eye = ca.DM.eye(n)
    for _ in range(int(refinements)):
        Ak = A - ca.mtimes(G, X)
        # Ak' X+ + X+ Ak = -(Q + X G X): (I kron Ak' + Ak' kron I) vec(X+) = -vec(...)
        K = ca.kron(eye, Ak.T) + ca.kron(Ak.T, eye)
        rhs_k = -(Q + ca.mtimes([X, G, X]))
        X = ca.reshape(ca.solve(K, ca.vec(rhs_k)), n, n)
        X = 0.5 * (X + X.T)
    return X


class _EigFunction(ca.Callback):
    """max over eigenvalues of f(lambda) (|lambda| or Re lambda) of a square matrix, as a
    casadi Callback with the analytic derivative of the maximising (simple) eigenvalue."""

    def __init__(self, name: str, n: int, which: str, opts: dict | None = None) -> None:
        ca.Callback.__init__(self)
        self.n, self.which = int(n), which
        self._jac = None
        self.construct(name, opts or {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, self.n)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def _value(self, A: np.ndarray):
        lam, U, V = _eig_lr(A)
        f = np.abs(lam) if self.which == "radius" else lam.real
        j = int(np.argmax(f))
        return float(f[j]), lam[j], U[:, j], V[:, j]

    def eval(self, arg):
        lam = np.linalg.eigvals(np.asarray(arg[0], dtype=float))
        f = np.abs(lam) if self.which == "radius" else lam.real
        return [ca.DM(float(np.max(f)))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        if self._jac is None:
            self._jac = _EigJacobian(f"{name}_cb", self)
        A = ca.MX.sym("A", self.n, self.n)
        out = ca.MX.sym("out", 1, 1)
        return ca.Function(name, [A, out], [self._jac(A)], inames, onames)


class _EigJacobian(ca.Callback):
    """d f / d vec(A) (1 x n^2, column-major vec as casadi's) of :class:`_EigFunction`."""

    def __init__(self, name: str, parent: _EigFunction, opts: dict | None = None) -> None:
        ca.Callback.__init__(self)
        self.parent = parent
        self.construct(name, opts or {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.parent.n, self.parent.n)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.parent.n ** 2)

    def eval(self, arg):
        A = np.asarray(arg[0], dtype=float)
        _, lam, u, v = self.parent._value(A)
        # d lambda = u^H dA v / (u^H v); dA_ij contributes conj(u_i) v_j
        dl = np.outer(np.conj(u), v) / (np.conj(u) @ v)
        if self.parent.which == "radius":
            r = abs(lam)
            g = np.real(np.conj(lam) * dl) / r if r > 0 else np.zeros_like(dl, dtype=float)
        else:
            g = np.real(dl)
        return [ca.DM(g.reshape(1, -1, order="F"))]


def _eig_lr(A: np.ndarray):
    """Eigenvalues with left (u) and right (v) eigenvectors: u_j^H A = lam_j u_j^H."""
    import scipy.linalg

    lam, U, V = scipy.linalg.eig(A, left=True, right=True)
    return lam, U, V


_EIG_CACHE: dict[tuple[int, str], _EigFunction] = {}


def _eig_function(n: int, which: str) -> _EigFunction:
    key = (n, which)
    if key not in _EIG_CACHE:
        _EIG_CACHE[key] = _EigFunction(f"eig_{which}_{n}", n, which)
    return _EIG_CACHE[key]


def spectral_radius(A):
    """max |lambda(A)| (a casadi expression with the analytic derivative of a simple eigenvalue)."""
    A = _mx(A)
    return _eig_function(A.shape[0], "radius")(A)


def spectral_abscissa(A):
    """max Re lambda(A) (as :func:`spectral_radius`)."""
    A = _mx(A)
    return _eig_function(A.shape[0], "abscissa")(A)
