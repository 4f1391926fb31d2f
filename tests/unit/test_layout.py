"""The package layout ARCHITECTURE.md describes, checked on the source (AST), not by convention.

``verify`` is layered: ``common`` <- ``certify`` <- ``study`` <- ``pipeline``, with ``report``
(the document model and figure style) beside ``study`` on ``common``; ``api`` (the library
entry point) and ``__main__`` (the command line) sit on top. A layer imports only the layers
below it; ``design`` never imports ``verify``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: verify's layers and what each may import of verify (besides itself).
ALLOWED = {
    "common": set(),
    "certify": {"common"},
    "study": {"common", "certify"},
    "report": {"common"},
    "pipeline": {"common", "certify", "study", "report"},
    "api": {"common", "certify", "study"},
    "__main__": {"common", "certify", "study", "report", "pipeline", "api"},
}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def _layer(path: Path) -> str:
    return path.relative_to(ROOT / "verify").parts[0].removesuffix(".py")


def test_design_never_imports_verify():
    offenders = {p.name: sorted(i for i in _imports(p) if i.split(".")[0] == "verify")
                 for p in (ROOT / "design").rglob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_every_verify_module_is_in_a_layer():
    top = sorted(p.name for p in (ROOT / "verify").iterdir() if p.suffix == ".py" and p.name != "__init__.py")
    assert top == ["__main__.py", "api.py"]
    packages = sorted(p.name for p in (ROOT / "verify").iterdir() if p.is_dir() and p.name != "__pycache__")
    assert packages == sorted(k for k in ALLOWED if k not in ("api", "__main__"))


def test_layers_import_only_the_layers_below():
    bad = {}
    for p in (ROOT / "verify").rglob("*.py"):
        if p.name == "__init__.py" and p.parent == ROOT / "verify":
            continue
        layer = _layer(p)
        used = {i.split(".")[1] for i in _imports(p) if i.startswith("verify.") and len(i.split(".")) > 1}
        wrong = sorted(used - ALLOWED[layer] - {layer})
        if wrong:
            bad[str(p.relative_to(ROOT))] = wrong
    assert bad == {}


def test_no_stage_imports_another_stage():
    stages = sorted((ROOT / "verify" / "pipeline" / "stages").glob("*.py"))
    assert len(stages) >= 10  # model, fuzzy, design, simulate, certificates, truncation, sweep, ...
    bad = {}
    for p in stages:
        hits = sorted(i for i in _imports(p) if i.startswith("verify.pipeline.stages"))
        if hits:
            bad[p.name] = hits
    assert bad == {}


def test_only_the_runner_loads_the_stages():
    # the runner loads stages by name (importlib); nothing else of verify depends on them
    bad = {}
    for p in (ROOT / "verify").rglob("*.py"):
        if "stages" in p.parts or p.name in ("runner.py", "__main__.py"):
            continue
        hits = sorted(i for i in _imports(p) if i.startswith("verify.pipeline.stages"))
        if hits:
            bad[str(p.relative_to(ROOT))] = hits
    assert bad == {}
