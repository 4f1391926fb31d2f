"""The compiled batched simulator (issue 20): :func:`design.simulate._simulate`'s loop in numba.

:func:`design.simulate.simulate`, :func:`~design.simulate.simulate_blocks` and
:func:`~design.simulate.simulate_plants` run here when every policy of the batch is
*kernel-capable* (it has a ``kernel_blocks()`` method, as :class:`design.controllers.Controller`,
:class:`design.observer.ObservedController` and :class:`design.lti.LTIController` do), and
in the numpy loop otherwise (any other :class:`design.simulate.Policy`). ``engine="numpy"``
or ``FLEXSTUDY_ENGINE=numpy`` forces the numpy loop, the reference the kernel is tested
against (tests/unit/test_kernel.py: every registered controller, both noise readings, both
references, with and without noise, to 1e-12 relative).

Why numba
    The loop is ~60 small array operations per sample on arrays of a few hundred runs; numpy
    spends most of its time in per-call overhead. A compiled loop removes it, and the
    arithmetic per run and step is small (a 17 x 10 matrix-vector product, ~11 exponentials),
    so it is worth compiling only if it also vectorises across runs. numba (LLVM through
    llvmlite wheels) needs no compiler at install time, compiles the loops over a tile of runs
    to AVX-512/AVX2 code, and caches the machine code on disk (``cache=True``), so a fresh
    process loads it instead of compiling. Alternatives considered: Cython or a C extension
    (a compiler toolchain at install, a build step in ``make venv``), JAX (a large
    dependency, float64 only by a global switch, and its XLA loop is not easier to make
    bitwise reproducible), casadi's code generation (already here, but a generated C file
    needs a compiler too).
Determinism
    No threads, no reassociation (no ``fastmath``), fixed loop order: the same inputs give
    the same bits run to run, in any batch or block composition (runs are independent).
    Results differ from the numpy loop by rounding only: the kernel's exp and tanh
    (:mod:`design.kernels.mathfn`, <= 1-2 ulp of numpy's), sums of products taken left to
    right (BLAS sums in its own order), fused multiply-adds in the matrix products.
Layout
    :mod:`~design.kernels.blocks` (a controller as data: blocks, registers, assembly; plain
    Python), :mod:`~design.kernels.mathfn` (vectorisable exp, tanh), :mod:`~design.kernels.ops`
    (one compiled loop per block), :mod:`~design.kernels.loop` (the closed loop over tiles of
    runs), :mod:`~design.kernels.driver` (from ``_simulate``'s set-up to the arrays and back).
Extension point
    A new controller is kernel-capable when its ``kernel_blocks()`` returns blocks of
    :mod:`~design.kernels.blocks`; an LTI feedback with the reference feedforward is
    ``LTIController.kernel_blocks(output="u") + (Feedforward(...), Add("u", "ff"))``. A new
    kind of block: a dataclass with ``emit`` in blocks.py, a loop in ops.py, one ``elif`` in
    ``loop._program``, and a test against the numpy policy it mirrors.
Compile time
    The first call in an environment compiles the kernel (about a minute of CPU on this
    2-core machine, more when it is busy) and writes it to ``design/kernels/__pycache__``;
    later processes load it in about a second. :func:`design.kernels.loop.ensure_fresh_cache`
    drops a cache older than any of the kernel's source files (numba itself checks only the
    file of the cached function).
"""
