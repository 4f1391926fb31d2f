"""design.interrupts: a signal interrupts a solver call at once, and a swallowed one is raised (issue 22)."""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest

from design import interrupts

main_only = pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                               reason="signals need the main thread")


def _signal_main_after(delay: float, sig: int = signal.SIGINT) -> threading.Timer:
    t = threading.Timer(delay, signal.pthread_kill, (threading.main_thread().ident, sig))
    t.start()
    return t


def test_call_returns_the_value_and_raises_the_exception_of_the_call():
    assert interrupts.call(lambda a, b=0: a + b, 2, b=3) == 5
    with pytest.raises(ZeroDivisionError):
        interrupts.call(lambda: 1 / 0)
    # outside the main thread it is a plain call, in that thread
    seen = {}
    th = threading.Thread(target=lambda: seen.update(
        same=interrupts.call(threading.current_thread) is threading.current_thread()))
    th.start()
    th.join()
    assert seen == {"same": True}


@main_only
@pytest.mark.parametrize("how", [interrupts.call, interrupts.call_masked])
def test_a_signal_interrupts_a_long_call_at_once_and_the_call_is_abandoned(how):
    stop, flags = threading.Event(), []

    def long_solve():
        while not stop.wait(0.01):
            if interrupts.cancelled():
                flags.append("cancelled")
                return "a result nobody reads"
        return "finished"

    timer = _signal_main_after(0.2)
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            how(long_solve)
        assert time.monotonic() - t0 < 0.2 + 5 * interrupts.POLL_S
    finally:
        timer.cancel()
    for _ in range(100):  # the worker sees the cancellation and ends by itself
        if flags:
            break
        time.sleep(0.01)
    stop.set()
    assert flags == ["cancelled"]
    assert interrupts.abandoned() == [] or all(not t.is_alive() for t in interrupts.abandoned())


@main_only
def test_sigterm_is_terminated_through_the_installed_handler():
    def on_term(signum, frame):
        raise interrupts.Terminated

    old = signal.signal(signal.SIGTERM, on_term)
    timer = _signal_main_after(0.1, signal.SIGTERM)
    try:
        with pytest.raises(interrupts.Terminated):
            interrupts.call(time.sleep, 5)
    finally:
        timer.cancel()
        signal.signal(signal.SIGTERM, old)


@main_only
@pytest.mark.parametrize(("sig", "exc"), [(signal.SIGINT, KeyboardInterrupt),
                                          (signal.SIGTERM, interrupts.Terminated)])
def test_watch_raises_a_signal_that_the_block_swallowed(sig, exc):
    # a library that catches the interrupt and carries on (casadi did): the block ends normally,
    # and watch raises it then, so that what follows (a stage's outputs) never happens
    carried_on = []
    with pytest.raises(exc):
        with interrupts.watch() as seen:
            try:
                signal.pthread_kill(threading.main_thread().ident, sig)
                time.sleep(1)
            except KeyboardInterrupt:
                carried_on.append(True)
            assert seen == [sig]
    assert carried_on == [True]
    # the handlers are back as they were
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _casadi_like(sig: int):
    """What casadi does with a KeyboardInterrupt raised while it converts an argument (measured:
    tests/unit/test_montecarlo.py): it raises NotImplementedError instead."""
    def solve(*args, **kwargs):
        try:
            signal.pthread_kill(threading.main_thread().ident, sig)
            time.sleep(1)
        except KeyboardInterrupt:
            raise NotImplementedError("Wrong number or type of arguments for overloaded function") from None
        raise AssertionError("the signal did not arrive")
    return solve


@main_only
@pytest.mark.parametrize(("sig", "exc"), [(signal.SIGINT, KeyboardInterrupt),
                                          (signal.SIGTERM, interrupts.Terminated)])
def test_a_clause_that_turns_errors_into_a_status_raises_a_signal_a_library_converted(sig, exc, monkeypatch):
    """The fuzzy estimator's guard turns a solver's RuntimeError into a status; NotImplementedError
    is one. Inside a stage (watch) a signal converted so must stop it there, not at the stage's end."""
    from design import fuzzy

    monkeypatch.setattr(fuzzy, "_ipopt", _casadi_like(sig))
    after = []
    t0 = time.monotonic()
    with pytest.raises(exc):
        with interrupts.watch():
            fuzzy._guarded("mse", False, None, None, None, None, None)
            after.append(True)  # the stage carrying on: must not happen
    assert after == [] and time.monotonic() - t0 < 2.0
    # without a signal the same error is still a status (a failed solve is a row, not a crash)
    def fails(*args, **kwargs):
        raise NotImplementedError("Wrong number or type of arguments")
    monkeypatch.setattr(fuzzy, "_ipopt", fails)
    with interrupts.watch():
        _, status, ok, _ = fuzzy._guarded("mse", False, None, None, None, None, None)
    assert status.startswith("exception: ") and not ok


def test_raise_if_signalled_is_quiet_with_no_signal_and_outside_a_stage():
    interrupts.raise_if_signalled()
    before = len(interrupts._open)
    with interrupts.watch() as outer:
        with interrupts.watch() as inner:
            interrupts.raise_if_signalled()
            assert interrupts._open[-1] is inner and interrupts._open[-2] is outer
        # the inner block's list left by identity (the two are equal, both empty)
        assert interrupts._open[-1] is outer and len(interrupts._open) == before + 1
    assert len(interrupts._open) == before


@main_only
def test_watch_passes_a_quiet_block_and_leaves_the_handlers():
    before = {s: signal.getsignal(s) for s in interrupts.SIGNALS}
    with interrupts.watch() as seen:
        x = 1 + 1
    assert x == 2 and seen == []
    assert {s: signal.getsignal(s) for s in interrupts.SIGNALS} == before


@main_only
def test_an_abandoned_ipopt_solve_stops_at_its_next_iteration():
    import casadi as ca

    n = 200
    x = ca.SX.sym("x", n)
    f = ca.sumsqr(ca.sin(x * ca.DM(np.arange(n))) - 0.5) + 1e-3 * ca.sumsqr(x) ** 2
    g = ca.vertcat(*[x[i] * x[(i + 1) % n] for i in range(n)])
    solver = interrupts.IpoptSolver("long", {"x": x, "f": f, "g": g},
                                    {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                     "ipopt.max_iter": 100000, "ipopt.tol": 1e-14,
                                     "ipopt.hessian_approximation": "limited-memory"})
    timer = _signal_main_after(0.5)
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            solver(x0=np.full(n, 0.3), lbg=-0.2, ubg=0.2)
        assert time.monotonic() - t0 < 0.5 + 5 * interrupts.POLL_S
    finally:
        timer.cancel()
    for th in interrupts.abandoned():
        th.join(5)
    assert not interrupts.abandoned()
    assert solver.stats()["return_status"] == "User_Requested_Stop"


@main_only
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stage_that_swallows_a_signal_writes_nothing_and_the_command_does_not_exit_0(tmp_path, monkeypatch,
                                                                                       sig, code):
    # the audit's case: a library catches the interrupt and carries on (casadi's IPOPT did), the
    # stage returns its tables -- which must never be written, nor the command end with 0
    import verify.pipeline.stages.model as sm
    from verify.__main__ import main

    def swallowing(ctx):
        try:
            signal.pthread_kill(threading.main_thread().ident, sig)
            time.sleep(2)
        except KeyboardInterrupt:
            pass
        return {"tables/a.csv": "a\n1\n"}

    monkeypatch.setattr(sm, "run", swallowing)
    assert main(["run", "model", "--config", "tests/data/reduced.toml", "--out", str(tmp_path)]) == code
    assert not (tmp_path / "tables" / "a.csv").exists()
    assert not (tmp_path / ".stamps" / "model.json").exists()
