"""Solver calls that SIGINT and SIGTERM interrupt at once, and never turn into a result.

Python runs a signal handler only in the main thread, between two bytecodes. A
solver that holds the main thread in compiled code (IPOPT, Clarabel: minutes for
the large problems) delays Ctrl-C until it returns; one that polls for signals
itself turns the interrupt into a status and returns: casadi's IPOPT interface
calls ``PyErr_CheckSignals``, catches the ``KeyboardInterrupt`` and reports
``"KeyboardInterruptException"`` / ``NonIpopt_Exception_Thrown``, after which
the design stage used to write another design and exit 0.

:func:`call` runs the solver in a worker thread, with SIGINT and SIGTERM blocked
there, while the main thread waits for it in slices of :data:`POLL_S`: a signal
runs its handler in the main thread within that time and raises there as it
would anywhere else (``KeyboardInterrupt``, or :class:`Terminated` for SIGTERM).
The solve is then *abandoned*: its result is never read, it is told to stop
(:func:`cancelled`), and the command line exits without waiting for it
(:func:`abandoned`). Two hooks make an abandoned solve stop early instead of
running to its end on a spare core: an IPOPT iteration
callback that ends the solve at its next iteration (:class:`IpoptSolver`), and a
solver's Python callbacks (casadi ``Callback`` evaluations) ask :func:`cancelled`.

:func:`watch` is the second line: it records every SIGINT/SIGTERM that arrives
while a block runs, so that a signal some library swallowed (caught the
exception and carried on) is still raised when the block ends -- the stage
runner wraps every stage in it, so a swallowed signal can never let a stage
write its outputs. Every ``except`` clause of ours that turns a failure into a
status or a row calls :func:`raise_if_signalled` first, so a signal a library
turned into an error of its own stops the stage there, not at its end.

Only the standard library is imported here (casadi only by
:class:`IpoptSolver`): the module is cheap for every solver site to use.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["POLL_S", "SIGNALS", "Terminated", "call", "call_masked", "cancelled",
           "IpoptSolver", "abandoned", "watch", "exception_for", "raise_if_signalled"]

#: How long the main thread waits for a worker between two looks at the signals [s].
POLL_S = 0.05
#: The signals that interrupt a run.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

T = TypeVar("T")
_local = threading.local()
_abandoned: list[threading.Thread] = []
#: The signal lists of the :func:`watch` blocks now open (outermost first).
_open: list[list[int]] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an exception so that ``finally`` blocks and the atomic
    writer's clean-up run (the default action would kill the process and leave
    its temporary files)."""


def exception_for(signum: int) -> KeyboardInterrupt:
    """The exception a run raises for signal ``signum`` (SIGTERM: :class:`Terminated`)."""
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def raise_if_signalled() -> None:
    """Raise the signal an open :func:`watch` block has recorded, if one has.

    For the ``except`` clauses that turn a failure into a status or a row: a library may turn
    the ``KeyboardInterrupt`` a signal raised inside it into an error of its own (casadi raises
    ``NotImplementedError``, "Wrong number or type of arguments", for one raised while it
    converts an argument), which such a clause would take for a failed solve, and the stage would
    run on to its end before :func:`watch` raised the signal. Called first in the clause, it
    stops the stage there instead. Safe in any thread (it only reads)."""
    for seen in list(_open):
        if seen:
            raise exception_for(seen[0]) from None  # not "during handling of" the library's error


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def call(fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, interruptible by SIGINT/SIGTERM within :data:`POLL_S`.

    In the main thread ``fn`` runs in a daemon worker thread (signals blocked
    there) and the main thread waits for it; an exception of ``fn`` is raised
    here as if ``fn`` had run here. In any other thread (a worker of a worker,
    a Dask thread) ``fn`` simply runs: only the main thread receives signals,
    and its own :func:`call` is what waits.

    Raises
    ------
    KeyboardInterrupt
        (or :class:`Terminated`) if a signal arrives meanwhile: ``fn`` is then
        abandoned (:func:`cancelled` is true in its thread) and its result never read.
    """
    return _run(fn, args, kwargs, masked=False)


def call_masked(fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
    """:func:`call` for a solver that installs a SIGINT handler of its own (SCS does, to stop
    on Ctrl-C and report a status): the signals stay blocked in every thread of ours
    while it runs, and the main thread takes them with ``sigtimedwait`` and raises
    them itself, so the solver's handler never sees one.

    The main thread then notices the end of ``fn`` by polling (within 1 ms for a
    short solve, :data:`POLL_S` for a long one), so :func:`call` is the faster
    choice for every solver that leaves signals alone.
    """
    if not hasattr(signal, "sigtimedwait"):  # pragma: no cover - not POSIX
        return _run(fn, args, kwargs, masked=False)
    return _run(fn, args, kwargs, masked=True)


def _run(fn: Callable[..., T], args: tuple, kwargs: dict, *, masked: bool) -> T:
    if not _in_main_thread():
        return fn(*args, **kwargs)
    cancel, done = threading.Event(), threading.Event()
    box: dict[str, Any] = {}

    def work() -> None:
        _local.cancel = cancel
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # handed to the caller's thread, whatever it is
            box["error"] = exc
        finally:
            done.set()

    name = f"interruptible {getattr(fn, '__qualname__', type(fn).__name__)}"
    t = threading.Thread(target=work, name=name, daemon=True)
    # the worker inherits the mask it is started with: it never takes SIGINT/SIGTERM, so
    # the kernel delivers them to the main thread and interrupts its wait at once
    can_mask = hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS) if can_mask else None
    try:
        if not masked and can_mask:
            t.start()
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            can_mask = False
            while not done.wait(POLL_S):
                pass
        else:
            t.start()
            t0 = time.monotonic()
            while not done.is_set():
                wait = min(POLL_S, 0.001 + (time.monotonic() - t0) / 20)
                info = signal.sigtimedwait(SIGNALS, wait)
                if info is not None:
                    _dispatch(info.si_signo)
    except BaseException:
        cancel.set()
        _abandoned.append(t)
        raise
    finally:
        if can_mask:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    t.join()
    if "error" in box:
        raise box["error"]
    return box["value"]


def _dispatch(signum: int) -> None:
    """Do what the Python handler of ``signum`` does (it was taken by ``sigtimedwait``)."""
    h = signal.getsignal(signum)
    if h is signal.SIG_IGN:
        return
    if callable(h):
        h(signum, None)
        return
    raise exception_for(signum)


def cancelled() -> bool:
    """Whether the solve running in this thread has been abandoned by its caller."""
    ev = getattr(_local, "cancel", None)
    return ev is not None and ev.is_set()


def abandoned() -> list[threading.Thread]:
    """Abandoned solves still running (the command line then exits without waiting for them)."""
    _abandoned[:] = [t for t in _abandoned if t.is_alive()]
    return list(_abandoned)


class IpoptSolver:
    """``casadi.nlpsol(name, "ipopt", nlp, opts)`` whose every solve is interruptible.

    Calling it runs the solve through :func:`call`; an iteration callback stops
    IPOPT (status ``User_Requested_Stop``) at its next iteration once the solve is
    abandoned. The object owns the callback (casadi keeps only a reference it does
    not own), so keep the solver, not just its options.

    Parameters
    ----------
    name : str
    nlp : dict
        ``{"x": ..., "f": ..., "g": ...}`` as for ``casadi.nlpsol``.
    opts : dict
        Solver options (not modified).
    """

    def __init__(self, name: str, nlp: dict[str, Any], opts: dict[str, Any]):
        import casadi as ca

        n_x = int(nlp["x"].numel())
        n_g = int(nlp["g"].numel()) if "g" in nlp else 0

        class _Stop(ca.Callback):
            def __init__(self) -> None:
                ca.Callback.__init__(self)
                self.construct(f"{name}_stop_when_abandoned", {})

            def get_n_in(self) -> int:
                return ca.nlpsol_n_out()

            def get_n_out(self) -> int:
                return 1

            def get_name_in(self, i: int) -> str:
                return ca.nlpsol_out(i)

            def get_name_out(self, i: int) -> str:
                return "ret"

            def get_sparsity_in(self, i: int):
                n = ca.nlpsol_out(i)
                if n == "f":
                    return ca.Sparsity.scalar()
                if n in ("x", "lam_x"):
                    return ca.Sparsity.dense(n_x)
                if n in ("g", "lam_g"):
                    return ca.Sparsity.dense(n_g)
                return ca.Sparsity(0, 0)

            def eval(self, arg):
                return [1 if cancelled() else 0]  # nonzero: IPOPT stops

        self._stop = _Stop()
        # building it takes seconds for a large NLP (casadi's sparsity and derivative graphs)
        self._solver = call(ca.nlpsol, name, "ipopt", nlp, {**opts, "iteration_callback": self._stop})

    def __call__(self, **kwargs: Any) -> dict[str, Any]:
        """One solve (``casadi.Function`` call with the given inputs), via :func:`call`."""
        return call(self._solver, **kwargs)

    def stats(self) -> dict[str, Any]:
        """IPOPT's statistics of the last solve (``return_status``, ``iter_count``, ...)."""
        return self._solver.stats()


@contextmanager
def watch() -> Iterator[list[int]]:
    """Record the SIGINT/SIGTERM that arrive while the block runs; re-raise a swallowed one.

    Each signal still does what its handler did (the handler is chained: a
    Python handler is called, the default action of SIGINT or SIGTERM becomes
    ``KeyboardInterrupt`` / :class:`Terminated`, an ignored signal stays
    ignored). If the block then ends *normally* although a signal arrived --
    some library caught the exception and carried on -- the exception is raised
    at the end of the block, so nothing after it (a stage's outputs, its stamp)
    can treat the block's result as whole. Outside the main thread signals
    cannot be handled here: the block just runs.

    Yields
    ------
    list of int
        The signals received so far.
    """
    seen: list[int] = []
    if not _in_main_thread():
        yield seen
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}

    def handler(signum: int, frame: Any) -> None:
        prev = old[signum]
        if prev is signal.SIG_IGN:
            return
        seen.append(signum)
        if callable(prev):
            prev(signum, frame)
        raise exception_for(signum)  # SIG_DFL, None (set from C), or a handler that returned

    try:
        for s in SIGNALS:
            signal.signal(s, handler)
        _open.append(seen)
        yield seen
    finally:
        for i in range(len(_open) - 1, -1, -1):  # by identity: two empty lists are equal
            if _open[i] is seen:
                del _open[i]
                break
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
    if seen:
        raise exception_for(seen[0])
