"""A solver that fails, panics or is interrupted mid-solve: a status, never a crash or a lost signal (issues 12, 22)."""

from __future__ import annotations

import signal
import threading

import cvxpy as cp
import pytest

from verify.certify.lmi import solver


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


def _ignore_sigint_in_c():
    """Make SIGINT ignored at the C level from any thread, as a solver's own handler would make it
    swallowed (SCS calls sigaction from the thread that solves); returns the restorer."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.signal.restype = ctypes.c_void_p
    libc.signal.argtypes = (ctypes.c_int, ctypes.c_void_p)
    old = libc.signal(signal.SIGINT, 1)  # SIG_IGN
    return lambda: libc.signal(signal.SIGINT, old)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals need the main thread")
@pytest.mark.parametrize("name", ["CLARABEL", "SCS"])
def test_sigint_during_a_long_solve_interrupts_it_at_once_and_no_status_is_returned(monkeypatch, name):
    # the solve would take 30 s; the interrupt must not wait for it (issue 22: some Clarabel
    # solves take minutes). The SCS stand-in swallows SIGINT at the C level while it runs, as
    # SCS's own handler does (it reports Ctrl-C as a status): the signal must still interrupt.
    import time

    stop = threading.Event()

    def slow(self, *a, **k):
        restore = _ignore_sigint_in_c() if name == "SCS" else (lambda: None)
        try:
            stop.wait(30)
        finally:
            restore()
        return 1.0

    monkeypatch.setattr(cp.Problem, "solve", slow)
    timer = threading.Timer(0.3, signal.pthread_kill, (threading.main_thread().ident, signal.SIGINT))
    t0 = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            solver.solve_problem(_problem(), name)
        assert time.monotonic() - t0 < 1.5
    finally:
        timer.cancel()
        stop.set()
