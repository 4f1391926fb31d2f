"""The design optimiser: its solver path on a problem with a known optimum, and its contract."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np

from design.casadi_linalg import dlyap
from design.optimise import ipopt_minimise


def test_ipopt_through_the_lyapunov_machinery_finds_the_lqr_gain():
    # discrete LQR of a sampled double integrator: min over K of trace(P), P the cost-to-go of
    # x+ = (A - B K) x from x0 ~ N(0, I); the optimum is control.dlqr's gain (Riccati, a second method)
    h = 0.1
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.5 * h * h], [h]])
    Q, R = np.diag([1.0, 0.1]), np.array([[0.5]])
    K_ref, _, _ = control.dlqr(A, B, Q, R)
    k = ca.MX.sym("k", 1, 2)
    Acl = A - ca.mtimes(B, k)
    P = dlyap(Acl.T, Q + ca.mtimes([k.T, R, k]), doublings=30)
    x, status, iters, kkt = ipopt_minimise(ca.trace(P), ca.MX.zeros(0, 1), ca.vec(k), np.array([1.0, 1.0]),
                                           np.full(2, 0.01), np.full(2, 100.0), np.zeros(0), np.zeros(0),
                                           tol=1e-12)
    assert status == "Solve_Succeeded"
    assert np.allclose(x, np.ravel(K_ref), rtol=1e-6)
    assert kkt["dual_infeasibility"] < 1e-8


def test_a_synthesis_that_returns_a_non_finite_controller_is_no_design_not_a_crash(monkeypatch):
    # mixsyn near a singular weighting returned a controller with NaN entries; the derivative-free
    # search evaluated the design model on it and the eigenvalue callback raised (a casadi
    # RuntimeError), ending the design stage. Such a point must score as infeasible.
    import dataclasses
    import math

    from design import families, optimise, registry
    from design.params import Study

    def builder(v, ctx):
        k = float(v[0])
        gain = math.nan if k > 3.0 else -k
        return np.array([[-50.0]]), np.array([[50.0]]), np.array([[gain]]), np.array([[-0.5]])

    monkeypatch.setitem(families._BUILDERS, "nanfam", builder)
    fam = families.Family("nanfam", ("k",), ("N m/rad",), 1, False, "test family")
    st = Study()
    base = optimise.problem_for(st, "baseline/mixsyn")
    problem = dataclasses.replace(base, family=fam, bounds={"k": (0.1, 10.0)}, start={"k": 1.0})
    ctx = optimise._make_context(problem, registry.model_for(st, "baseline/mixsyn"), st.simulation, st.plant.J_rigid)
    f = optimise._penalised(problem, ctx, (-1.0, 0.0, 1.0))
    assert f(np.log([5.0])) == 1e6
    assert math.isfinite(f(np.log([1.0])))


def test_a_one_off_prediction_is_the_eliminated_graphs_to_the_bit():
    # the design stage and the gate evaluate each predictor once, without casadi's common-
    # subexpression elimination (it costs more than it saves there); the derivative-free search
    # evaluates it hundreds of times, with it. Elimination only merges identical subexpressions,
    # so both must give the same numbers exactly, and a repeated request upgrades the cached one.
    from design import optimise, registry
    from design.params import Study

    st = Study()
    problem = optimise.problem_for(st, "baseline/pid")
    model = registry.model_for(st, "baseline/pid")
    ctx = optimise._make_context(problem, model, st.simulation, st.plant.J_rigid)
    mats = optimise._numeric_discrete(problem.family, dict(problem.start), ctx)
    once = optimise._evaluate(ctx, problem, mats, [0.5])
    plain, flag = next(iter(ctx.predictors.values()))
    assert not flag
    again = optimise._evaluate(ctx, problem, mats, [0.5], repeated=True)
    eliminated, flag = next(iter(ctx.predictors.values()))
    assert flag and eliminated is not plain  # rebuilt with the elimination
    assert eliminated.n_nodes() < 0.8 * plain.n_nodes()  # and it did eliminate
    assert len(ctx.predictors) == 1
    assert once == again
    assert all(np.isfinite(v) for v in once[0.5].values())
