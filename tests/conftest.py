"""Shared fixtures: the reduced study's report directory, built once per session.

``reduced_build`` is ``tests/data/reduced.toml`` built from scratch once for the whole
session (every xdist worker shares it, under a lock): the end-to-end, golden and gate tests
all read it, so the suite pays for one build (about 100 s on 2 cores). ``reduced_report`` is
a worker's own copy that tests may change; the tests using either run last
(:func:`pytest_collection_modifyitems`). The session pins OpenBLAS to the kernel and thread
count of ``make golden`` so the build is the one the golden tables were made from.

``FLEXSTUDY_TEST_CONFIG`` selects another study TOML, and ``FLEXSTUDY_TEST_REPORTS``
names a build to use instead (for a quick local check; still brought up to date).

``FLEXSTUDY_TEST_PREBUILD=1`` (``make test`` sets it) starts that build in a background
process when the session starts, so that it runs beside the unit tests instead of after
them with a core idle (:func:`pytest_configure`); the fixture then waits for it and checks
it is complete, building whatever it left undone.
"""

from __future__ import annotations

import fcntl
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import warnings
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


#: The background build of the session (:func:`pytest_configure`): where, and its lock file.
_PREBUILD_DIR = "FLEXSTUDY_TEST_PREBUILT"


def pytest_configure(config):
    """With ``FLEXSTUDY_TEST_PREBUILD=1``, start the reduced study's build in a background process.

    Only the controlling process does it (not an xdist worker), before the workers start: it
    takes the build's lock and hands it to the child, which holds it until the build ends, so a
    worker that needs the build waits for it there (:func:`reduced_build`).
    """
    if hasattr(config, "workerinput") or os.environ.get("FLEXSTUDY_TEST_PREBUILD") != "1" \
            or os.environ.get("FLEXSTUDY_TEST_REPORTS"):
        return
    root = Path(tempfile.mkdtemp(prefix="flexstudy-prebuild-"))
    lock = open(root / "build.lock", "w")  # noqa: SIM115 -- handed to the child, closed here after
    fcntl.flock(lock, fcntl.LOCK_EX)
    log = open(root / "build.log", "w")  # noqa: SIM115
    # the shell writes the build's exit code where the fixture can read it (and keeps the lock,
    # as its child does, until both have exited)
    cmd = (f"{shlex.quote(sys.executable)} -m verify all --config {shlex.quote(str(REDUCED))} "
           f"--out {shlex.quote(str(root / 'reports'))}; echo $? > {shlex.quote(str(root / 'build.rc'))}")
    config._flexstudy_prebuild = subprocess.Popen(
        ["/bin/sh", "-c", cmd], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        pass_fds=(lock.fileno(),), env={**os.environ, "FLEXSTUDY_PROGRESS": "off"}, start_new_session=True)
    lock.close()  # the child's copy of the descriptor keeps the lock until it exits
    log.close()
    os.environ[_PREBUILD_DIR] = str(root)  # the workers, started after this, inherit it


def pytest_unconfigure(config):
    proc = getattr(config, "_flexstudy_prebuild", None)
    if proc is None:
        return
    try:
        if proc.poll() is None:  # a session ended early: do not leave the build running
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    finally:
        root = os.environ.pop(_PREBUILD_DIR, None)
        if root:
            shutil.rmtree(root, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """Tests using ``reduced_report`` run after every other test, so that a build exists to copy."""
    uses = ("reduced_report", "reduced_build")
    late = [it for it in items if any(u in getattr(it, "fixturenames", ()) for u in uses)]
    if late:
        items[:] = [it for it in items if it not in late] + late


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
    lock = root / "reduced_shared.lock"
    out = root / "reduced_shared"
    if os.environ.get("FLEXSTUDY_TEST_REPORTS"):
        out = Path(os.environ["FLEXSTUDY_TEST_REPORTS"])
    elif os.environ.get(_PREBUILD_DIR):
        pre = Path(os.environ[_PREBUILD_DIR])
        out, lock = pre / "reports", pre / "build.lock"
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # the background build, if any, holds it until it ends
        if os.environ.get(_PREBUILD_DIR) and lock.parent == Path(os.environ[_PREBUILD_DIR]):
            _prebuild_outcome(lock.parent)
        pipeline.run_all(load_config(REDUCED), out)
    return out


def _prebuild_outcome(pre: Path) -> None:
    """Say so (a warning in the summary, the log's tail) when the background build failed; the
    fixture then builds what it left undone, and fails as any build would."""
    rc = (pre / "build.rc").read_text().strip() if (pre / "build.rc").exists() else "none (killed?)"
    if rc != "0":
        tail = (pre / "build.log").read_text(errors="replace")[-3000:] if (pre / "build.log").exists() else ""
        warnings.warn(f"the background build of the reduced study exited {rc}; rebuilding here. Its log "
                      f"ends:\n{tail}", stacklevel=2)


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
