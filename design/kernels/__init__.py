"""The compiled batched simulator (issue 20): :func:`design.simulate._simulate`'s loop in C.

:func:`design.simulate.simulate`, :func:`~design.simulate.simulate_blocks` and
:func:`~design.simulate.simulate_plants` run here when every policy of the batch is
*kernel-capable* (it has a ``kernel_blocks()`` method, as :class:`design.controllers.Controller`,
:class:`design.observer.ObservedController`, :class:`design.lti.LTIController` and the issue-18
designs do), and in the numpy loop otherwise (any other :class:`design.simulate.Policy`).
``engine="numpy"`` or ``FLEXSTUDY_ENGINE=numpy`` forces the numpy loop, the reference the
kernel is tested against (tests/unit/test_kernel.py: every registered controller, both noise
readings, both references, with and without noise, to 1e-12 relative). Without a C compiler
``engine="auto"`` takes the numpy loop (one warning) and ``engine="kernel"`` raises.

Why C (compiled on first use), not numba
    The loop is ~60 small array operations per sample on arrays of a few hundred runs; numpy
    spends most of its time in per-call overhead, so the loop is compiled, vectorised across
    the runs of a tile. It was first written in numba: measured, its cold compile took 37-52 s
    of CPU on this machine (numba's per-function pipeline, ~0.2-2 s per function; numba-level
    inlining was slower still, 88 s; every caller re-optimises the code of the callees linked
    into it), against the < 10 s a fresh clone (CI, a Dask worker) can afford. The same loop
    in C (kernel.c) compiles in ~3 s with gcc and runs faster; the compiler is part of this
    project's machines (gcc 12), and :mod:`design.kernels.build` caches the library by the hash
    of its source, flags, compiler and CPU. Alternatives considered: Cython or a C extension
    built at install (a build step in ``make venv`` for the same C), JAX (a large dependency),
    casadi's code generation (a generated C file needs a compiler too).
Determinism
    No threads, no reassociation (``-ffp-contract=off``, no ``-ffast-math``), fixed loop order:
    the same inputs give the same bits run to run, in any batch or block composition (runs are
    independent). Results differ from the numpy loop by rounding only: the kernel's exp and
    tanh (within 1-2 ulp of numpy's), sums of products taken in OpenBLAS's order with fused
    multiply-adds (numpy's BLAS may sum in another).
Layout
    :mod:`~design.kernels.blocks` (a controller as data: blocks, registers, assembly; plain
    Python), kernel.c (exp and tanh, one function per block, the plant step, the closed loop
    over tiles of runs), :mod:`~design.kernels.mathfn` (the constants of exp and tanh),
    :mod:`~design.kernels.build` (compile, cache, load), :mod:`~design.kernels.loop` (the
    arguments of one chunk), :mod:`~design.kernels.driver` (from ``_simulate``'s set-up to
    the arrays and back).
Extension point
    A new controller is kernel-capable when its ``kernel_blocks()`` returns blocks of
    :mod:`~design.kernels.blocks`; an LTI feedback with the reference feedforward is
    ``LTIController.kernel_blocks(output="u") + (Feedforward(...), Add("u", "ff"))``. A new
    kind of block: a dataclass with ``emit`` in blocks.py, its opcode in ``blocks.OPS``, a
    function and a ``case`` in kernel.c's ``program``, and a test against the numpy policy it
    mirrors.
"""

from __future__ import annotations

__all__ = ["warm", "available"]


def available() -> bool:
    """Whether the compiled simulator can be used here (a C compiler, or the library cached)."""
    from design.kernels.build import KernelUnavailable, library

    try:
        library()
    except KernelUnavailable:
        return False
    return True


def warm() -> bool:
    """Compile (or load) the kernel now, e.g. before starting Dask workers, so that they load
    the cached library instead of each compiling it. Returns :func:`available`."""
    return available()
