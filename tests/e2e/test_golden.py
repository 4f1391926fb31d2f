"""The reduced study's report tables, regenerated from scratch, byte for byte as committed (issue 12).

``make golden`` refreshes ``tests/data/reduced_tables`` (review the diff). Both run the
study from scratch with the OpenBLAS kernel pinned (``OPENBLAS_CORETYPE=Haswell``):
the solver's path, and so an optimised bound's printed digits, depend on the BLAS kernel
(measured on the reduced study: 13 of 50 certificate rows differ between the SkylakeX and
Sandybridge kernels, 9 of them in a printed bound, e.g. a truncation QSR index 0.0314 vs
0.0329 where the bisection's feasibility test flips; every row still holds and is proved,
and the gate accepts either report on either kernel), and Haswell is one every x86-64
machine with AVX2 has. The proofs (``tables/proofs/``) are not compared: their decision matrices are the
solver's; the gate re-checks them instead (the second test).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REDUCED = ROOT / "tests" / "data" / "reduced.toml"
GOLDEN = ROOT / "tests" / "data" / "reduced_tables"


def _has_avx2() -> bool:
    try:
        return platform.machine() in ("x86_64", "AMD64") and "avx2" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


pytestmark = pytest.mark.skipif(not _has_avx2(), reason="the golden tables are made with OpenBLAS's "
                                "Haswell kernel (x86-64 with AVX2)")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update({"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                "FLEXSTUDY_SCHEDULER": "serial"})
    return env


def _run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "verify", *args, "--config", str(REDUCED)], cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=3600, check=check)


@pytest.fixture(scope="module")
def fresh(reduced_build) -> Path:
    """The session's build of the reduced study from scratch (tests/conftest.py: one build shared
    by the suite, with the kernel pinned as here)."""
    return reduced_build


def _tables(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.is_file() and p.suffix in (".csv", ".json"))


@pytest.mark.build_first
def test_tables_are_the_committed_ones(fresh):
    want = _tables(GOLDEN)
    assert want, f"no golden tables in {GOLDEN}: run `make golden`"
    assert _tables(fresh / "tables") == want
    differ = [n for n in want if (fresh / "tables" / n).read_bytes() != (GOLDEN / n).read_bytes()]
    assert not differ, (f"{differ} differ from {GOLDEN.relative_to(ROOT)}: if the change is intended, "
                        "run `make golden` and review the diff")


def test_the_gate_passes_on_the_fresh_report(fresh):
    res = _run("check", "--out", str(fresh), check=False)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "verify check: OK" in res.stdout
