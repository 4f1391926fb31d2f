"""The lock file: every declared requirement pinned with hashes, and the venv installed from it (issue 12)."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements.lock"
PIN = re.compile(r"^([A-Za-z0-9._-]+)==([^\s\\;]+)")


def _pins() -> dict[str, tuple[str, int]]:
    """{normalised name: (version, number of hashes)} read from the lock."""
    pins: dict[str, tuple[str, int]] = {}
    name = None
    for line in LOCK.read_text().splitlines():
        m = PIN.match(line)
        if m:
            name = canonicalize_name(m.group(1))
            pins[name] = (m.group(2), 0)
        elif name and line.strip().startswith("--hash=sha256:"):
            v, n = pins[name]
            pins[name] = (v, n + 1)
    return pins


def _declared() -> list[Requirement]:
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())
    reqs = proj["project"]["dependencies"] + proj["project"]["optional-dependencies"]["test"]
    reqs += proj["build-system"]["requires"]
    return [Requirement(r) for r in reqs]


def test_every_declared_requirement_is_pinned_within_its_range():
    pins = _pins()
    assert len(pins) >= 20
    for req in _declared():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is declared in pyproject.toml but not pinned in requirements.lock"
        assert req.specifier.contains(pins[name][0], prereleases=True), \
            f"{req.name}: lock pins {pins[name][0]}, pyproject allows {req.specifier} (run `make lock`)"


def test_every_pin_has_a_hash():
    for name, (version, n_hashes) in _pins().items():
        assert n_hashes >= 1, f"{name}=={version} has no --hash line"


def test_this_venv_holds_the_locked_versions():
    # `make venv` installs from the lock; a venv built otherwise would make the
    # report with other library versions than the committed one.
    wrong = {}
    for name, (version, _) in _pins().items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = "missing"
        if have != version:
            wrong[name] = (version, have)
    if wrong:
        pytest.fail("installed versions differ from requirements.lock (re-run `make venv`): "
                    + ", ".join(f"{n} expected {v}, found {h}" for n, (v, h) in sorted(wrong.items())))
