"""Shared fixtures: the reduced study's report directory, built once per session.

``reduced_build`` is ``tests/data/reduced.toml`` built from scratch once for the whole
session (every xdist worker shares it, under a lock): the end-to-end, golden and gate tests
all read it, so the suite pays for one build (about 100 s on 2 cores). ``reduced_report`` is
a worker's own copy that tests may change. One test (marked ``build_first``) runs first and
starts the build on its worker while the other worker runs the unit tests; the other tests
using either run last (:func:`pytest_collection_modifyitems`). The session pins OpenBLAS to the kernel and thread
count of ``make golden`` so the build is the one the golden tables were made from.

``FLEXSTUDY_TEST_CONFIG`` selects another study TOML, and ``FLEXSTUDY_TEST_REPORTS``
names a build to use instead (for a quick local check; still brought up to date).
"""

from __future__ import annotations

import fcntl
import os
import platform
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _has_avx2() -> bool:
    try:
        return platform.machine() in ("x86_64", "AMD64") and "avx2" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


# The golden tables (tests/data/reduced_tables) are made with OpenBLAS's Haswell kernel and one
# thread (make golden); the session's builds must be too, so pin them before numpy loads.
if "numpy" not in sys.modules and _has_avx2():
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
REDUCED = Path(os.environ.get("FLEXSTUDY_TEST_CONFIG", ROOT / "tests" / "data" / "reduced.toml"))


def pytest_configure(config):
    config.addinivalue_line("markers", "build_first: runs first, starting the shared reduced build "
                            "(tests/conftest.py)")


def pytest_collection_modifyitems(config, items):
    """The test marked ``build_first`` runs first, so that one worker builds the shared study while
    the other runs the unit tests; the other tests using a build run after every other test, so
    that the build exists to copy (before, the second worker finished its share and then waited
    idle for the build: about 100 s of a 390 s suite)."""
    uses = ("reduced_report", "reduced_build")
    first = [it for it in items if it.get_closest_marker("build_first")]
    late = [it for it in items if it not in first and any(u in getattr(it, "fixturenames", ()) for u in uses)]
    if first or late:
        items[:] = first + [it for it in items if it not in late and it not in first] + late


def _shared_root(tmp_path_factory) -> Path:
    """The session's temporary directory every xdist worker sees (its base's parent under xdist)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def reduced_build(tmp_path_factory) -> Path:
    """The reduced study built once for the whole session, shared by every worker: read it, never
    write it (copy it first: :func:`reduced_report`). The first worker to ask builds it under a
    lock; the others wait and find it complete (``run_all`` re-runs nothing)."""
    from design.params import load_config
    from verify.pipeline import runner as pipeline

    root = _shared_root(tmp_path_factory)
    out = Path(os.environ["FLEXSTUDY_TEST_REPORTS"]) if os.environ.get("FLEXSTUDY_TEST_REPORTS") \
        else root / "reduced_shared"
    with open(root / "reduced_shared.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        pipeline.run_all(load_config(REDUCED), out)
    return out


@pytest.fixture(scope="session")
def reduced_report(tmp_path_factory, reduced_build) -> Path:
    """A report directory of the reduced study, every stage up to date: this worker's copy of
    :func:`reduced_build` (tests may change and re-run its stages)."""
    from design.params import load_config
    from verify.pipeline import runner as pipeline

    out = tmp_path_factory.getbasetemp() / "reduced_report"
    if not out.exists():
        shutil.copytree(reduced_build, out, symlinks=True)
    pipeline.run_all(load_config(REDUCED), out)
    return out


@pytest.fixture(scope="session")
def reduced_study():
    """The study of ``reduced_report`` (``tests/data/reduced.toml`` unless ``FLEXSTUDY_TEST_CONFIG``)."""
    from design.params import load_config

    return load_config(REDUCED)
