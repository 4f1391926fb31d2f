"""The numpydoc ``Examples`` of the library run as doctests (issue 13): every module with one."""

from __future__ import annotations

import doctest
import importlib

import pytest

#: Modules whose docstrings carry examples (a test below fails if one is missing here).
MODULES = ("design.params", "design.fuzzy", "design.simulate", "design.controllers", "design.lti",
           "design.affine", "verify.certify.norms", "verify.certify.lmi.solver", "verify.api", "verify.certify.bounds",
           "verify.common.progress")


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    import matplotlib

    matplotlib.use("Agg")
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 0, f"{name} has no examples"
    assert res.failed == 0


def test_every_module_with_examples_is_listed():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    have = {".".join(p.relative_to(root).with_suffix("").parts) for d in ("design", "verify")
            for p in (root / d).rglob("*.py") if ">>> " in p.read_text()}
    assert have == set(MODULES)
