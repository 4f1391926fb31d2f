"""A solver that fails, panics or is interrupted mid-solve: a status, never a crash or a lost signal (issue 12)."""

from __future__ import annotations

import signal
import threading

import cvxpy as cp
import pytest

from verify.lmi import solver


def _problem() -> cp.Problem:
    x = cp.Variable()
    return cp.Problem(cp.Minimize(x), [x >= 1])


def test_a_solver_error_is_a_status(monkeypatch):
    def fail(self, *a, **k):
        raise cp.error.SolverError("Solver 'CLARABEL' failed. Try another solver.")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    assert solver.solve_problem(_problem(), "CLARABEL") == "solver_error"


def test_a_rust_panic_is_a_status_not_a_crash(monkeypatch):
    # pyo3's PanicException derives from BaseException, as this stand-in does
    PanicException = type("PanicException", (BaseException,), {})

    def panic(self, *a, **k):
        raise PanicException("index out of bounds: the len is 3 but the index is 7\nbacktrace...")

    monkeypatch.setattr(cp.Problem, "solve", panic)
    status = solver.solve_problem(_problem(), "CLARABEL")
    assert status == "solver_error: PanicException: index out of bounds: the len is 3 but the index is 7"


def test_other_base_exceptions_propagate(monkeypatch):
    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cp.Problem, "solve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        solver.solve_problem(_problem(), "CLARABEL")


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals need the main thread")
def test_sigint_during_a_solve_is_delivered_after_it_and_the_solve_completes(monkeypatch):
    real_solve = cp.Problem.solve
    seen = {}

    def solve_while_signalled(self, *a, **k):
        # to the main thread, which runs the solve (a process-directed signal may be taken by
        # another thread, e.g. a BLAS worker; Python still raises it in the main thread)
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        seen["value"] = real_solve(self, *a, **k)
        return seen["value"]

    monkeypatch.setattr(cp.Problem, "solve", solve_while_signalled)
    prob = _problem()
    with pytest.raises(KeyboardInterrupt):
        solver.solve_problem(prob, "CLARABEL")
    # the solve ran to its end before the interrupt was raised: the answer is whole
    assert prob.status == "optimal" and abs(seen["value"] - 1.0) < 1e-6
