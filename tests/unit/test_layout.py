"""The package layout the style guide promises, checked on the source (AST), not by convention."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_design_never_imports_verify():
    offenders = {p.name: sorted(i for i in _imports(p) if i.split(".")[0] == "verify")
                 for p in (ROOT / "design").rglob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_no_stage_imports_another_stage():
    stages = sorted((ROOT / "verify" / "stages").glob("*.py"))
    assert len(stages) >= 10  # model, fuzzy, design, simulate, certificates, truncation, sweep, ...
    bad = {}
    for p in stages:
        hits = sorted(i for i in _imports(p) if i.startswith("verify.stages"))
        if hits:
            bad[p.name] = hits
    assert bad == {}


def test_the_library_does_not_import_the_stages():
    # verify/*.py (the analysis library) must not depend on the pipeline stages
    bad = {}
    for p in (ROOT / "verify").glob("*.py"):
        if p.name in ("pipeline.py", "__main__.py"):
            continue  # the runner loads stages by name (importlib), the CLI calls the runner
        hits = sorted(i for i in _imports(p) if i.startswith("verify.stages"))
        if hits:
            bad[p.name] = hits
    assert bad == {}
