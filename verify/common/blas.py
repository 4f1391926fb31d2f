"""One BLAS setting for every entry point that runs or judges a stage (``python -m verify`` and
``python -m verify.pipeline.stampcheck``): single-threaded, and OpenBLAS's Haswell kernel.

The stage cache keys on the kernel (:func:`verify.pipeline.runner.stage_key`): an entry point
that computed keys under another setting than the one the stages ran under would find every
stamp unsealed and re-run the whole study (it did: ``make report`` re-ran every stage, because
the stamp check ran without the kernel the CLI pins). Standard library only, and effective only
before numpy is first imported.
"""

from __future__ import annotations

import os
import sys

__all__ = ["pin"]


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            return " avx2" in f.read()
    except OSError:
        return False


def pin() -> None:
    """Set the defaults (an explicit setting in the environment wins).

    The study's matrices are small (tens of states): a multi-threaded BLAS only adds contention
    (measured: an LQG bisection 10x slower with the default threads on a loaded 2-core machine).
    The solvers' path, and so the optimised designs and printed bounds, depend on the OpenBLAS
    kernel (measured: the Quanser design and one of its certificates differ between the SkylakeX
    and Haswell kernels); Haswell runs on every x86-64 CPU with AVX2, and without AVX2 OpenBLAS
    chooses. Only before numpy is loaded: set later (this module imported by a test) it would not
    change this process's kernel, only its children's, and a Dask worker would then compute on
    another kernel than its parent.
    """
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if "OPENBLAS_CORETYPE" not in os.environ and "numpy" not in sys.modules and _has_avx2():
        os.environ["OPENBLAS_CORETYPE"] = "Haswell"
