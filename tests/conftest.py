"""Shared fixtures: the reduced study's report directory, built once per session.

``reduced_report`` gives a directory with every stage of ``tests/data/reduced.toml``
up to date. Building it takes about a minute, and ``tests/e2e/test_pipeline.py``
builds the same study already; so the tests that use this fixture run last
(:func:`pytest_collection_modifyitems`) and start from a copy of any complete
build found in the session's temporary directory. :func:`verify.pipeline.run_all`
then re-runs whatever that copy has stale (another test may have changed a
section), so the copy is exactly what a fresh build would give.

``FLEXSTUDY_TEST_CONFIG`` selects another study TOML, and ``FLEXSTUDY_TEST_REPORTS``
names a build to start from instead (for a quick local check; still brought up to date).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REDUCED = Path(os.environ.get("FLEXSTUDY_TEST_CONFIG", ROOT / "tests" / "data" / "reduced.toml"))


def pytest_collection_modifyitems(config, items):
    """Tests using ``reduced_report`` run after every other test, so that a build exists to copy."""
    late = [it for it in items if "reduced_report" in getattr(it, "fixturenames", ())]
    if late:
        items[:] = [it for it in items if it not in late] + late


def _complete_builds(base: Path) -> list[Path]:
    """Report directories under ``base`` whose every stage left a stamp, newest first."""
    from verify import pipeline

    found = []
    for stamp in base.glob("*/.stamps/report.json"):
        out = stamp.parent.parent
        if all(pipeline.read_stamp(out, n) is not None for n in pipeline.STAGES):
            found.append(out)
    return sorted(found, key=lambda p: (p / ".stamps" / "report.json").stat().st_mtime, reverse=True)


@pytest.fixture(scope="session")
def reduced_report(tmp_path_factory) -> Path:
    """A report directory of the reduced study, every stage up to date (see the module docstring)."""
    from design.params import load_config
    from verify import pipeline

    base = tmp_path_factory.getbasetemp()
    out = base / "reduced_report"
    builds = [b for b in _complete_builds(base) if b != out]
    if os.environ.get("FLEXSTUDY_TEST_REPORTS"):
        builds = [Path(os.environ["FLEXSTUDY_TEST_REPORTS"])]
    if builds:
        shutil.copytree(builds[0], out, symlinks=True)
    pipeline.run_all(load_config(REDUCED), out)
    return out


@pytest.fixture(scope="session")
def reduced_study():
    """The study of ``reduced_report`` (``tests/data/reduced.toml`` unless ``FLEXSTUDY_TEST_CONFIG``)."""
    from design.params import load_config

    return load_config(REDUCED)
