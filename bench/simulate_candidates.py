"""Engines and integrators tried for design/simulate.py, kept so the choice can be re-measured.

Called by ``bench/bench_simulate.py --candidates``. Nothing here is used by
``design/``. Two tables:

1. *Integrator accuracy*: max |x - x_DOP853| at 20 s (DOP853 rtol = atol = 1e-12,
   interval by interval) for alpha = -1, 0.1, 1 under a PD law on the filtered
   sensor, for ETDRK4 (ours), ETD2RK (Cox & Matthews eq. 22) and classical RK4
   with 1, 2 and 4 sub-steps per 1 ms sample, all vectorised numpy, with the
   wall time of the 3-run batch.
2. *Engines* with the benchmark's policy on the 201-run batch: numba
   (``@njit`` sensor+check and integrator+record, one call each per sample;
   only if numba is importable - it is not a project dependency) and casadi
   (the ETDRK4 step as an SX Function ``map``-ped over the batch, plain and
   JIT-compiled, timed over 1 s and scaled).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from design.params import SimulationParams
from design.plant import FlexibleLink
from design.sensor import derivative_filter_coefficients
from design.simulate import RefSample, _output_rows, closed_loop_integrator, reference, simulate

__all__ = ["run_candidates"]


class _PD:
    n_states = 0

    def initial_state(self, nb):
        return np.zeros((nb, 0))

    def __call__(self, t, th, td, ref, z):
        return 20.0 * (ref.r - th) + 6.0 * (ref.r_dot - td), z


def _loop(model, policy, alphas, sim, advance):
    """Sampled loop with the noise-free filtered sensor; ``advance(X, tau) -> X`` (n, nb)."""
    fs = sim.sample_rate_hz
    h = 1.0 / fs
    n_steps = round(sim.horizon_s * fs)
    nb = len(alphas)
    X = np.zeros((model.n_states, nb))
    z = policy.initial_state(nb)
    fa, fb = derivative_filter_coefficients(h, sim.derivative_tau)
    y = X[model.theta_dot_index].copy()
    prev = None
    for k in range(n_steps):
        thm = X[0].copy()
        if k > 0:
            y = fa * y + fb * (thm - prev)
        prev = thm
        tau, z = policy(k / fs, thm, y.copy(), reference("sine", k / fs), z)
        X = advance(X, np.asarray(tau, dtype=float))
    return X.T


def _dop853(model, alphas, sim):
    alphas = np.asarray(alphas, dtype=float)
    nb, n = alphas.size, model.n_states

    def advance(X, tau):
        f = lambda t, v: model.rhs(v.reshape(nb, n), tau, alphas).ravel()  # noqa: E731
        sol = solve_ivp(f, (0.0, 1.0 / sim.sample_rate_hz), X.T.ravel(), method="DOP853",
                        rtol=1e-12, atol=1e-12)
        return sol.y[:, -1].reshape(nb, n).T

    return _loop(model, _PD(), alphas, sim, advance)


def _scheme(model, alphas, sim, name, sub=1):
    alphas = np.asarray(alphas, dtype=float)
    h = 1.0 / sim.sample_rate_hz / sub
    integ = closed_loop_integrator(model, h)
    d = model.disturbance
    tdi = model.theta_dot_index
    L = integ_L = model.F + d.slope_affine()[0] * np.outer(model.G, np.eye(model.n_states)[tdi])
    from design.expint import phi_vectors

    E, (p1, p2, _p3) = phi_vectors(h * integ_L, model.G, 3)

    def N(y, tau):
        return d.held_forcing(tau, y, alphas)

    def advance(X, tau):
        for _ in range(sub):
            if name == "ETDRK4":
                X, _ = integ.step(X, lambda y: N(y, tau))
            elif name == "ETD2RK":
                Nu = N(X[tdi], tau)
                A = E @ X + np.outer(h * p1, Nu)
                X = A + np.outer(h * p2, N(A[tdi], tau) - Nu)
            else:  # RK4 on x' = L x + G N
                def f(V):
                    return L @ V + np.outer(model.G, N(V[tdi], tau))
                k1 = f(X)
                k2 = f(X + 0.5 * h * k1)
                k3 = f(X + 0.5 * h * k2)
                k4 = f(X + h * k3)
                X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return X

    return _loop(model, _PD(), alphas, sim, advance)


def accuracy_table(model: FlexibleLink, sim: SimulationParams) -> None:
    alphas = [-1.0, 0.1, 1.0]
    t0 = time.perf_counter()
    ref = _dop853(model, alphas, sim)
    print(f"\nintegrator accuracy, PD law, N = {model.n_modes}, 20 s, vs DOP853 1e-12 "
          f"({time.perf_counter() - t0:.1f} s for the reference)")
    print(f"{'scheme':<16}{'alpha=-1':>11}{'alpha=0.1':>11}{'alpha=1':>11}{'wall s (3 runs)':>17}")
    for name, sub in (("ETDRK4", 1), ("ETD2RK", 1), ("RK4", 1), ("RK4", 2), ("RK4", 4)):
        t0 = time.perf_counter()
        x = _scheme(model, alphas, sim, name, sub)
        wall = time.perf_counter() - t0
        err = np.abs(x - ref).max(axis=1)
        label = f"{name} x{sub}"
        print(f"{label:<16}" + "".join(f"{e:>11.2e}" for e in err) + f"{wall:>17.2f}")


def _numba_engine():
    from numba import njit

    @njit(cache=True)
    def pre(X, y_f, prev, thm, tdm, fa, fb, k, tdi, th_max, td_max):
        n, nb = X.shape
        ok = True
        for i in range(nb):
            s = 0.0
            for j in range(n):
                s += X[j, i]
            th = X[0, i]
            if not (abs(th) <= th_max and abs(X[tdi, i]) <= td_max and math.isfinite(s)):
                ok = False
            thm[i] = th
            if k > 0:
                y_f[i] = fa * y_f[i] + fb * (th - prev[i])
            tdm[i] = y_f[i]
            prev[i] = th
        return ok

    @njit(cache=True)
    def post(X, tau, a, b, neg_alpha, P, W, sh, qh, sel, Xn, Y, rec, j):
        n, nb = X.shape
        m = P.shape[0]
        for r in range(m):
            for i in range(nb):
                Y[r, i] = 0.0
            for jj in range(n):
                p = P[r, jj]
                for i in range(nb):
                    Y[r, i] += p * X[jj, i]
        for i in range(nb):
            # DisturbanceParams.held_forcing, compiled: numba cannot call the method (a twin of
            # the one definition, for this benchmark candidate only)
            na = neg_alpha[i]
            t = tau[i] + a
            Nu = t + b * math.exp(na * X[sel, i])
            Na = t + b * math.exp(na * (Y[n, i] + sh * Nu))
            Nb = t + b * math.exp(na * (Y[n, i] + sh * Na))
            Nc = t + b * math.exp(na * (Y[sel, i] + (qh - sh) * Nu + 2.0 * sh * Nb))
            Nab = Na + Nb
            for jj in range(n):
                Xn[jj, i] = Y[jj, i] + W[jj, 0] * Nu + W[jj, 1] * Nab + W[jj, 2] * Nc
            rec[j, 0, i] = X[0, i]
            rec[j, 1, i] = X[sel, i]
            rec[j, 2, i] = Y[n + 3, i]
            rec[j, 3, i] = tau[i]

    def run(model, policy, alphas, sim):
        fs = sim.sample_rate_hz
        h = 1.0 / fs
        K = round(sim.horizon_s * fs)
        integ = closed_loop_integrator(model, h, _output_rows(model, sim))
        n, tdi = model.n_states, model.theta_dot_index
        nb = len(alphas)
        X = np.zeros((n, nb))
        Xn = np.empty_like(X)
        Y = np.empty((integ.P.shape[0], nb))
        fa, fb = derivative_filter_coefficients(h, sim.derivative_tau)
        y_f = np.zeros(nb)
        prev = np.zeros(nb)
        r = reference("sine", np.arange(K + 1) / fs)
        rl, rdl, rddl = r.r.tolist(), r.r_dot.tolist(), r.r_ddot.tolist()
        rec = np.empty((K + 1, 4, nb))
        z = policy.initial_state(nb)
        na = -np.asarray(alphas, dtype=float)
        d = model.disturbance
        for k in range(K):
            thm = np.empty(nb)
            tdm = np.empty(nb)
            if not pre(X, y_f, prev, thm, tdm, fa, fb, k, tdi, sim.theta_max, sim.theta_dot_max):
                raise RuntimeError("a run diverged: this candidate does not handle it")
            tau, z = policy(k / fs, thm, tdm, RefSample(rl[k], rdl[k], rddl[k]), z)
            post(X, np.asarray(tau, dtype=float), d.a, d.b, na, integ.P, integ.W, integ.s_half,
                 integ.q_half, tdi, Xn, Y, rec, k)
            X, Xn = Xn, X
        return X.T

    return run


def _casadi_step_time(model: FlexibleLink, nb: int, n_calls: int = 1000) -> dict[str, float]:
    import casadi as ca

    integ = closed_loop_integrator(model, 1e-3)
    n, sel, d = model.n_states, model.theta_dot_index, model.disturbance
    x, tau, al = ca.SX.sym("x", n), ca.SX.sym("tau"), ca.SX.sym("alpha")
    Y = ca.mtimes(ca.DM(integ.P), x)

    def f(y):
        return d.held_forcing(tau, y, al, ca)

    sh, qh = integ.s_half, integ.q_half
    Nu = f(x[sel])
    Na = f(Y[n] + sh * Nu)
    Nb = f(Y[n] + sh * Na)
    Nc = f(Y[sel] + (qh - sh) * Nu + 2 * sh * Nb)
    xn = Y[:n] + ca.mtimes(ca.DM(integ.W), ca.vertcat(Nu, Na + Nb, Nc))
    X = np.zeros((n, nb))
    T = np.full((1, nb), 0.3)
    A = np.linspace(-1, 1, nb)[None, :]
    out = {}
    for label, opts in (("casadi map (VM)", {}),
                        ("casadi map (JIT)", {"jit": True, "compiler": "shell",
                                              "jit_options": {"flags": ["-O3"]}})):
        try:
            F = ca.Function("step", [x, tau, al], [xn], opts).map(nb, "serial")
            F(X, T, A)
            t0 = time.perf_counter()
            for _ in range(n_calls):
                F(X, T, A)
            out[label] = (time.perf_counter() - t0) / n_calls
        except Exception as exc:  # JIT needs a C compiler
            print(f"{label}: unavailable ({type(exc).__name__}: {exc})")
    return out


def run_candidates(model: FlexibleLink, policy, alphas, sim: SimulationParams,
                   t_ours: float) -> None:
    """Print both candidate tables; ``t_ours`` is the numpy engine's batch wall time [s]."""
    accuracy_table(model, sim)
    nb = len(alphas)
    steps = round(sim.horizon_s * sim.sample_rate_hz)
    print(f"\nengines, batch {nb}, same policy, 20 s")
    print(f"{'engine':<40}{'ms / sim':>10}{'max|dx| vs numpy':>18}")
    print(f"{'numpy ETDRK4 (design.simulate)':<40}{1e3 * t_ours / nb:>10.2f}{'-':>18}")
    x_ours = simulate(model, policy, alphas, "sine", sim).x_final
    try:
        run = _numba_engine()
    except ImportError:
        print(f"{'numba':<40}{'not installed':>10}")
    else:
        short = SimulationParams(horizon_s=0.01)
        run(model, policy, alphas, short)  # compile
        t0 = time.perf_counter()
        x = run(model, policy, alphas, sim)
        wall = time.perf_counter() - t0
        print(f"{'numba @njit, 2 calls per sample':<40}{1e3 * wall / nb:>10.2f}"
              f"{np.abs(x - x_ours).max():>18.2e}")
    for label, t_step in _casadi_step_time(model, nb).items():
        print(f"{label + ', integrator step only':<40}{1e3 * t_step * steps / nb:>10.2f}"
              f"{'(step only)':>18}")
