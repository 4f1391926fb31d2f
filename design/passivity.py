"""The QSR supply's frequency-domain condition on the loop ``w -> theta_dot``, in casadi (issue 18).

The certificates stage requires ``truncation_qsr_passivity``: a storage function that proves the
supply ``theta_dot w - rho theta_dot^2 + nu w^2`` with some ``rho > 0`` for the link with every
omitted mode (:mod:`verify.certify.truncation`). For the kept-mode linearised loop with transfer
function ``T(s)`` from the hub torque ``w`` [N m] to the hub rate ``theta_dot`` [rad/s], the
certificate's LMI with index ``rho`` (its part without the omitted modes' port) implies, by the
KYP lemma,

    Re T(j w) - rho |T(j w)|^2 + nu >= 0        for every frequency w >= 0.

The design problem holds this on a frequency grid with ``rho`` the config's
``design.qsr_rho_min``: necessary for the certificate to prove an index ``rho >= qsr_rho_min``,
so a design margin (the certificate itself asks only ``rho > 0``, so the condition can refuse a
design that would be certified with a smaller index). It is not the certificate -- the grid may
miss a dip, the omitted modes are absent and the certificate's storage is one per alpha piece --
so the design stage's screen still poses and proves the certificate itself
(:mod:`verify.study.screen`).

The loop is :func:`design.controllers.closed_loop_linear`'s, built from the family's continuous
controller: the kept-mode link at ``alpha`` (eq. 18), the derivative filter ``theta_dot_m = s /
(tau_f s + 1) theta`` and the controller on ``[theta_m, theta_dot_m]``. ``T(j w)`` comes from the
real form of ``(j w I - A) x = B``, so casadi differentiates it exactly.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["FREQUENCIES", "CHECK_FREQUENCIES", "loop_rate_matrices", "qsr_rows", "qsr_floor"]

#: The frequency grid of the design condition [rad/s]: 0.01 to 3000 rad/s, 12 points per decade
#: (the plant's kept modes lie inside; beyond, the collocated link is positive real).
FREQUENCIES = tuple(float(w) for w in np.logspace(-2, np.log10(3000.0), 67))
#: The dense grid the optimum is checked on [rad/s]: 1e-3 to 1e4 rad/s, 400 points per decade; a
#: dip between the design grid's points brings its neighbourhood on this grid into that grid
#: (design.optimise).
CHECK_FREQUENCIES = tuple(float(w) for w in np.logspace(-3, 4, 2801))


def loop_rate_matrices(A, G, c_theta, c_rate, mats, tau_f: float):
    """(Acl, Bcl, Ccl) of the closed loop from ``w`` to ``theta_dot``.

    Parameters
    ----------
    A : ndarray, (n, n)
        The kept-mode link's linearised state matrix at alpha (``FlexibleLink.A``).
    G, c_theta, c_rate : ndarray, (n,)
        Torque column, hub-angle row and hub-rate row.
    mats : tuple
        The family's continuous ``(Ac, Bc, Cc, Dc)`` (casadi or numpy) on one input (the angle)
        or two (angle and rate); ``tau_fb = Cc z + Dc u``.
    tau_f : float
        The derivative filter's time constant [s] (0: the rate is measured directly).
    """
    Ac, Bc, Cc, Dc = (ca.MX(m) if not isinstance(m, (ca.MX, ca.SX)) else m for m in
                      (ca.DM(np.atleast_2d(m)) if isinstance(m, np.ndarray) else m for m in mats))
    n = A.shape[0]
    nk = int(Ac.shape[0])
    nf = 1 if tau_f > 0 else 0
    N = n + nf + nk
    # measurement rows over the loop's state: theta_m and theta_dot_m
    My = np.zeros((2, N))
    My[0, :n] = c_theta
    if nf:
        My[1, n] = 1.0
    else:
        My[1, :n] = c_rate
    if int(Bc.shape[1]) == 1:  # a one-input controller reads the angle only
        Bc = ca.horzcat(Bc, ca.MX.zeros(nk, 1))
        Dc = ca.horzcat(Dc, ca.MX.zeros(1, 1))
    tau = ca.mtimes(Dc, ca.DM(My)) + ca.horzcat(ca.MX.zeros(1, n + nf), Cc)  # tau row over the state
    top = ca.DM(np.hstack([A, np.zeros((n, nf + nk))])) + ca.mtimes(ca.DM(G.reshape(-1, 1)), tau)
    rows = [top]
    if nf:
        f = np.zeros((1, N))
        f[0, :n] = c_rate / tau_f
        f[0, n] = -1.0 / tau_f
        rows.append(ca.DM(f))
    if nk:
        rows.append(ca.horzcat(ca.MX.zeros(nk, n + nf), Ac) + ca.mtimes(Bc, ca.DM(My)))
    Acl = ca.vertcat(*rows)
    Bcl = np.zeros((N, 1))
    Bcl[:n, 0] = G
    Ccl = np.zeros((1, N))
    Ccl[0, :n] = c_rate
    return Acl, Bcl, Ccl


def qsr_rows(Acl, Bcl, Ccl, rho: float, nu: float, frequencies=FREQUENCIES):
    """``Re T(j w) - rho |T(j w)|^2 + nu`` at each frequency, a casadi column [rad/(N m s)].

    ``(j w I - A)(x_r + j x_i) = B`` is ``[[-A, -w I], [w I, -A]] [x_r; x_i] = [B; 0]``; ``T = C x``.
    """
    Acl = Acl if isinstance(Acl, (ca.MX, ca.SX)) else ca.MX(ca.DM(Acl))
    N = int(Acl.shape[0])
    I = ca.DM.eye(N)
    B = ca.DM(Bcl)
    C = ca.DM(Ccl)
    rhs = ca.vertcat(B, ca.DM.zeros(N, 1))
    out = []
    for w in frequencies:
        M = ca.vertcat(ca.horzcat(-Acl, -w * I), ca.horzcat(w * I, -Acl))
        x = ca.solve(M, rhs)
        re = ca.mtimes(C, x[:N])
        im = ca.mtimes(C, x[N:])
        out.append(re - rho * (re**2 + im**2) + nu)
    return ca.vertcat(*out)


def qsr_floor(Acl, Bcl, Ccl, rho: float, nu: float, frequencies=None) -> tuple[float, float]:
    """(min, argmin) over ``frequencies`` of ``Re T - rho |T|^2 + nu`` in numpy complex arithmetic
    (the check of :func:`qsr_rows` on a denser grid: :data:`CHECK_FREQUENCIES` by default).

    ``T(j w) = sum_k r_k / (j w - lambda_k)`` from one eigendecomposition of ``Acl`` (residues
    ``r = (C V) * (V^-1 B)``), checked against the linear solve at every 100th frequency; where
    they differ by more than 1e-9 of the largest |T| there (an ill-conditioned eigenbasis), every
    frequency is solved directly.
    """
    A = np.asarray(Acl, dtype=float)
    B = np.asarray(Bcl, dtype=float)
    C = np.asarray(Ccl, dtype=float)
    w = np.asarray(CHECK_FREQUENCIES if frequencies is None else frequencies, dtype=float)
    N = A.shape[0]

    def solved(ws):
        M = 1j * ws[:, None, None] * np.eye(N)[None] - A[None]
        return (C[None] @ np.linalg.solve(M, np.broadcast_to(B, (ws.size, N, 1)).astype(complex)))[:, 0, 0]

    T = None
    try:
        lam, V = np.linalg.eig(A)
        r = (C @ V)[0] * np.linalg.solve(V, B.astype(complex))[:, 0]
        T = (r[None, :] / (1j * w[:, None] - lam[None, :])).sum(axis=1)
        probe = np.arange(0, w.size, 100)
        ref = solved(w[probe])
        if not np.max(np.abs(T[probe] - ref)) <= 1e-9 * np.max(np.abs(ref)):
            T = None
    except np.linalg.LinAlgError:
        T = None
    if T is None:
        T = solved(w)
    f = T.real - rho * np.abs(T) ** 2 + nu
    k = int(np.argmin(f))
    return float(f[k]), float(w[k])
