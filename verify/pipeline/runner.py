"""A small stage runner: pure stages, atomic outputs, input-hash stamps.

A stage is a function ``run(ctx: StageContext) -> dict[str, artefact]`` that
maps relative output paths (under the report directory) to artefacts: a
``pandas.DataFrame`` (written as canonical CSV), a matplotlib ``Figure``
(PNG), ``str`` or ``bytes``. The runner

* computes the stage key: a hash of the config sections the stage declares,
  the output hashes of its upstream stages, the source of every project module
  loaded to run it, and the library versions;
* skips the stage when its stamp is sealed with that key (:func:`stamp_valid`: an
  HMAC of the stamp's outputs keyed by the stage key recomputed now, which the
  stamp does not hold), lists at least one output, and every output on disk still
  has its recorded hash (it then only refreshes the stamp's mtime, so ``make``
  sees it up to date); a stamp written by hand, listing no outputs, or sealed for
  other inputs never passes;
* otherwise runs it, removes its old stamp, writes each output atomically and
  the new stamp last, so an interrupted stage leaves no stamp and is re-run
  next time; a signal during the stage -- even one a library swallowed -- is
  raised before anything is written (:func:`design.interrupts.watch`);
* holds, while it looks at or runs a stage, an exclusive lock on that stage and
  shared locks on its upstream stages (:func:`stage_locks`; ``fcntl.flock`` on
  ``<out>/.stamps/.locks/<stage>.lock``, taken in stage order, so two runs never
  wait for each other in a cycle). A second run of the same report directory
  (``make report`` twice, ``python -m verify all`` beside it) therefore waits, with
  a message, for a stage the first is writing, then finds it up to date; a stage
  never reads an upstream stage's outputs while they are being replaced;
* removes, each time it looks at a stage, the temporary files that a killed
  run (SIGKILL, power loss) left beside that stage's outputs and stamp; only
  files named after them (:func:`verify.common.io.remove_stale_temps`), and under the
  stage's exclusive lock, so no live writer's file is taken for a leftover;
* after a run, removes the outputs the stage's previous stamp listed that it no
  longer writes (e.g. the proof artefact of a row that no longer holds), so what is
  on disk is what the stamp describes.

Outputs under ``logs/`` (:data:`LOG_DIR`) are diagnostics, not results: written
atomically like the others, but not listed in the stamp, so they are in no stage
key and in no comparison of outputs (a log may differ from machine to machine).

Stamps live in ``<out>/.stamps/<stage>.json`` and carry no timestamps or paths.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import hmac
import importlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from design import interrupts
from design.params import Study
from verify.common.io import canonical_csv, figure_png, locked, remove_stale_temps, write_atomic

__all__ = ["StageSpec", "StageContext", "STAGES", "run_stage", "run_all", "stage_order", "versions",
           "stage_key", "stamp_valid", "stage_locks", "read_stamp"]

_PROJECT_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = ("design", "verify")
_VERSIONED = (
    "numpy", "scipy", "pandas", "matplotlib", "control", "slycot", "cvxpy", "clarabel", "scs",
    "casadi", "python-flint",
)


@dataclass(frozen=True)
class StageSpec:
    """What a stage reads and where its code lives.

    Attributes
    ----------
    name : str
        Stage name (the ``make`` target and CLI word).
    target : str
        ``"module:function"`` of the stage function.
    sections : tuple of str
        Config sections whose values the stage depends on.
    upstream : tuple of str
        Stages whose outputs it reads.
    doc : str
        One line for ``python -m verify --help``.
    """

    name: str
    target: str
    sections: tuple[str, ...]
    upstream: tuple[str, ...] = ()
    doc: str = ""


#: All stages, in an order compatible with their dependencies.
STAGES: dict[str, StageSpec] = {
    s.name: s
    for s in [
        StageSpec(
            "model",
            "verify.pipeline.stages.model:run",
            ("plant", "disturbance", "discretisation"),
            doc="modal frequencies, FE convergence, linearisation tables",
        ),
        StageSpec("fuzzy", "verify.pipeline.stages.fuzzy:run", ("fuzzy", "weighting", "disturbance"),
                  doc="fuzzy estimator variants, optimised consequents, eq. 17, weighting"),
        StageSpec("design", "verify.pipeline.stages.design:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "design", "certificates.qsr_nu"),  # the QSR constraint's nu
                  doc="optimisation-based design of the hybrid and the sliding mode under noise"),
        StageSpec("simulate", "verify.pipeline.stages.simulate:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "design"),
                  upstream=("design",),
                  doc="controllers of both readings and the optimised pair: Fig. 6b-g, 7a-f, tracking, claims"),
        StageSpec("certificates", "verify.pipeline.stages.certificates:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "certificates", "design"),
                  upstream=("design",),
                  doc="LMI, truncation-robust and sampled-data certificates with exact re-check; eq. 26, eq. 30"),
        StageSpec("gate", "verify.pipeline.stages.gate:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "certificates", "design"),
                  upstream=("certificates", "design"),
                  doc="the gate: every holding certificate's proof re-checked on the study, the designs "
                      "re-derived (what the report prints)"),
        StageSpec("truncation", "verify.pipeline.stages.truncation:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "certificates", "design"),
                  upstream=("design",),
                  doc="omitted modes: spectral abscissa vs kept modes, residual bound, Proposition 1"),
        StageSpec("sweep", "verify.pipeline.stages.sweep:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "sweep", "design"),
                  upstream=("certificates", "design"),
                  doc="alpha sweep: poles, closed-loop H-inf norm, tracking (clean and noisy), divergence"),
        StageSpec("limit", "verify.pipeline.stages.limit:run",
                  ("plant", "disturbance", "discretisation", "simulation", "design", "sweep"),
                  upstream=("sweep",),
                  doc="the H2/LQG lower bound on the rms tracking error under noise, and our ratio to it"),
        StageSpec("montecarlo", "verify.pipeline.stages.montecarlo:run",
                  ("plant", "disturbance", "discretisation", "fuzzy", "weighting", "controller",
                   "simulation", "certificates", "montecarlo", "design"),
                  upstream=("design",),
                  doc="Monte Carlo over uncertain plants and noise (Dask), worst case beyond sampling"),
    ]
}
#: Outputs under this directory are logs: written, never hashed into a stamp.
LOG_DIR = "logs/"
#: Config sections that say how to run, never what is computed: in no stage's key.
EXECUTION_SECTIONS = ("cluster",)
# The report reads every table and prints values of every config section.
STAGES["report"] = StageSpec(
    "report",
    "verify.pipeline.stages.report:run",
    tuple(f.name for f in dataclasses.fields(Study) if f.name not in ("name",) + EXECUTION_SECTIONS),
    upstream=tuple(STAGES),
    doc="assemble reports/README.md and report.html from the tables",
)


@dataclass
class StageContext:
    """What a stage sees: the study, the report directory, upstream tables.

    ``scheduler`` is where parallel work runs (``--scheduler``; see
    :func:`verify.study.montecarlo.resolve_scheduler`); like ``progress`` it cannot
    change an output, so it is not part of the stage key.
    """

    study: Study
    out: Path
    progress: bool = False
    scheduler: str | None = None
    _cache: dict[str, Any] = field(default_factory=dict)

    def table(self, relpath: str) -> pd.DataFrame:
        """Read an upstream table (relative to the report directory)."""
        if relpath not in self._cache:
            self._cache[relpath] = pd.read_csv(self.out / relpath)
        return self._cache[relpath]

    def json(self, relpath: str) -> Any:
        """Read an upstream JSON artefact (relative to the report directory)."""
        if relpath not in self._cache:
            self._cache[relpath] = json.loads((self.out / relpath).read_text(encoding="utf-8"))
        return self._cache[relpath]


def versions() -> dict[str, str]:
    """Installed versions of the libraries whose results enter the report."""
    out = {"python": ".".join(map(str, sys.version_info[:3]))}
    for dist in _VERSIONED:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    return out


def _load(target: str) -> Callable[[StageContext], Mapping[str, Any]]:
    mod, fn = target.split(":")
    return getattr(importlib.import_module(mod), fn)


def _module_file(name: str) -> Path | None:
    """Source file of project module ``name``, or None if it is not one."""
    if name.split(".")[0] not in _PACKAGES:
        return None
    base = _PROJECT_ROOT.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def _project_imports(modname: str) -> dict[str, Path]:
    """Project modules that ``modname`` imports, transitively (static, by AST).

    Static, so the closure does not depend on what else happens to be imported
    in the process (a key computed after another stage ran is the same).
    """
    seen: dict[str, Path] = {}
    todo = [modname]
    while todo:
        name = todo.pop()
        f = _module_file(name)
        if name in seen or f is None:
            continue
        seen[name] = f
        todo += _imported_names(f.read_bytes())
    return seen


@functools.lru_cache(maxsize=1024)
def _imported_names(source: bytes) -> tuple[str, ...]:
    """The absolute imports of a module's source (keyed by the source itself: an edited file is
    parsed again). Every stage key walks most of the project; parsing each file once per
    process instead of once per key is most of a key's cost."""
    import ast

    out: list[str] = []
    for node in ast.walk(ast.parse(source.decode("utf-8"))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return tuple(out)


#: Sources beside a project module that it compiles or loads at run time (the compiled
#: simulator's C kernel, design/kernels/kernel.c): hashed with the module's own source.
NATIVE_SOURCES = ("*.c", "*.h")


def _code_hash(modname: str) -> str:
    """Hash of the source of ``modname``, every project module it imports, and the native
    sources (:data:`NATIVE_SOURCES`) in those modules' directories: an edited kernel.c changes
    every result the compiled simulator computes, so it must re-run the stages that use it."""
    h = hashlib.sha256()
    mods = sorted(_project_imports(modname).items())
    for name, f in mods:
        h.update(name.encode())
        h.update(f.read_bytes())
    dirs = sorted({f.parent for _, f in mods})
    for d in dirs:
        # not an editor's lock or backup file (".#kernel.c"), not a dangling link
        for native in sorted(p for pat in NATIVE_SOURCES for p in d.glob(pat)
                             if not p.name.startswith(".") and p.is_file()):
            h.update(str(native.relative_to(_PROJECT_ROOT)).encode())
            h.update(native.read_bytes())
    return h.hexdigest()


def _section_json(study: Study, names: tuple[str, ...]) -> dict[str, Any]:
    """The config a stage reads: whole sections (``"plant"``) or single keys of one
    (``"certificates.qsr_nu"``), so that a stage reruns exactly when what it reads changes."""
    out: dict[str, Any] = {}
    for n in names:
        sec, _, key = n.partition(".")
        out[n] = getattr(study.section(sec), key) if key else dataclasses.asdict(study.section(sec))
    return out


def _stamp_path(out: Path, name: str) -> Path:
    return out / ".stamps" / f"{name}.json"


def _lock_path(out: Path, name: str) -> Path:
    return out / ".stamps" / ".locks" / f"{name}.lock"


@contextlib.contextmanager
def stage_locks(out: str | Path, *, exclusive: str | None = None, shared: Iterable[str] = (),
                log: Callable[[str], None] = lambda s: print(s, file=sys.stderr)) -> Iterator[None]:
    """Hold the stage locks of ``out``: ``exclusive`` (a stage to write) and ``shared`` (stages to read).

    Taken in stage order (every run takes them in the same order, so no two runs wait
    for each other in a cycle) and released at the end of the block; a lock held by
    another run is waited for, after one message through ``log``.
    """
    out = Path(out)
    want = {n: False for n in shared}
    if exclusive is not None:
        want[exclusive] = True
    with contextlib.ExitStack() as stack:
        for n in stage_order(list(want)):
            if n not in want:
                continue
            what = "writing" if want[n] else "reading"

            def say(n=n, what=what) -> None:
                log(f"[{n}] waiting: another run in {str(out)!r} is "
                    f"{'reading or writing' if what == 'writing' else 'writing'} stage {n!r}")

            stack.enter_context(locked(_lock_path(out, n), shared=not want[n], on_wait=say))
        yield


def _seal(key: str, name: str, outputs: Mapping[str, str]) -> str:
    """The stamp's seal: an HMAC of its stage and outputs keyed by the stage key."""
    msg = json.dumps({"stage": name, "outputs": dict(outputs)}, sort_keys=True).encode()
    return hmac.new(key.encode(), msg, hashlib.sha256).hexdigest()


def stamp_valid(stamp: Mapping[str, Any] | None, name: str, key: str, out: Path) -> str:
    """Why ``stamp`` does not show stage ``name`` up to date for stage key ``key`` (``""`` if it does).

    It must be a stamp of ``name``, list at least one output, each inside ``out`` and on
    disk with its recorded hash, and carry the seal of those outputs keyed by ``key``
    (the stage key recomputed by the caller: the stamp does not hold it).
    """
    if not isinstance(stamp, Mapping):
        return "no stamp"
    outputs = stamp.get("outputs")
    if stamp.get("stage") != name or not isinstance(outputs, Mapping) or not outputs:
        return "the stamp lists no outputs" if isinstance(outputs, Mapping) else "malformed stamp"
    if not isinstance(stamp.get("seal"), str) or not hmac.compare_digest(
            stamp["seal"], _seal(key, name, outputs)):
        return "the stamp is not sealed for the stage's current inputs"
    for rel, sha in outputs.items():
        if not (isinstance(rel, str) and _inside(out, rel)) or _sha_file(out / rel) != sha:
            return f"output {rel!r} is missing or changed"
    return ""


def read_stamp(out: Path, name: str) -> dict[str, Any] | None:
    """The stamp of stage ``name`` in ``out``, or None if absent or unreadable."""
    p = _stamp_path(out, name)
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _serialise(obj: Any) -> bytes:
    if isinstance(obj, pd.DataFrame):
        return canonical_csv(obj)
    if isinstance(obj, bytes):
        return obj
    if isinstance(obj, str):
        return obj.encode("utf-8")
    if hasattr(obj, "savefig"):
        return figure_png(obj)
    raise TypeError(f"cannot write artefact of type {type(obj).__name__}")


def _sha_file(p: Path) -> str | None:
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()
    except OSError:
        return None


def stage_key(spec: StageSpec, study: Study, out: Path) -> str:
    """The hash that decides whether ``spec`` must run again."""
    ups = {}
    for u in spec.upstream:
        st = read_stamp(out, u)
        if st is None:
            raise RuntimeError(f"stage {spec.name!r} needs stage {u!r}, which has not run in {out}")
        ups[u] = st["outputs"]
    payload = {
        "stage": spec.name,
        "config": _section_json(study, spec.sections),
        "upstream": ups,
        "code": _code_hash(spec.target.split(":")[0]),
        "versions": versions(),
        # the solvers' path, and so an optimised bound's last digits, depend on the BLAS kernel
        "blas_kernel": os.environ.get("OPENBLAS_CORETYPE", ""),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def run_stage(
    name: str, study: Study, out: str | Path, *, force: bool = False, progress: bool = False,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr), scheduler: str | None = None,
) -> bool:
    """Run stage ``name`` unless it is up to date; return True if it ran.

    Raises
    ------
    KeyError
        For an unknown stage name.
    OSError
        If the report directory cannot be written (nothing is left half-written).
    """
    if name not in STAGES:
        raise KeyError(f"unknown stage {name!r}; known: {', '.join(STAGES)}")
    spec = STAGES[name]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise OSError(f"report directory {str(out)!r} is not writable")
    with stage_locks(out, exclusive=name, shared=spec.upstream, log=log):
        return _run_locked(spec, study, out, force=force, progress=progress, log=log,
                           scheduler=scheduler)


def _run_locked(spec: StageSpec, study: Study, out: Path, *, force: bool, progress: bool,
                log: Callable[[str], None], scheduler: str | None) -> bool:
    name = spec.name
    key = stage_key(spec, study, out)
    old = read_stamp(out, name)
    stamp_path = _stamp_path(out, name)
    old_outputs = [out / rel for rel in (old or {}).get("outputs", {}) if _inside(out, rel)] \
        if isinstance((old or {}).get("outputs"), Mapping) else []
    _log_removed(remove_stale_temps([stamp_path, *old_outputs]), name, out, log)
    if not force and not stamp_valid(old, name, key, out):
        os.utime(_stamp_path(out, name))
        log(f"[{name}] up to date")
        return False
    log(f"[{name}] running")
    t0 = time.perf_counter()
    # a signal that some library swallowed during the stage is raised here, before any
    # output is written (design.interrupts.watch): an interrupt never becomes a result
    with interrupts.watch():
        artefacts = _load(spec.target)(StageContext(study=study, out=out, progress=progress,
                                                    scheduler=scheduler))
    # From here on the outputs change: the old stamp no longer describes them.
    stamp_path.unlink(missing_ok=True)
    _log_removed(remove_stale_temps(out / rel for rel in artefacts), name, out, log)
    hashes = {}
    for rel in sorted(artefacts):
        sha = write_atomic(out / rel, _serialise(artefacts[rel]))
        if not rel.startswith(LOG_DIR):
            hashes[rel] = sha
    for rel in sorted({p.relative_to(out).as_posix() for p in old_outputs} - set(artefacts)):
        (out / rel).unlink(missing_ok=True)
    stamp = {"stage": name, "outputs": hashes, "seal": _seal(key, name, hashes), "versions": versions(),
             "blas_kernel": os.environ.get("OPENBLAS_CORETYPE", "")}
    write_atomic(stamp_path, (json.dumps(stamp, indent=1, sort_keys=True) + "\n").encode())
    log(f"[{name}] wrote {len(hashes)} file(s) in {time.perf_counter() - t0:.2f} s")
    return True


def _inside(out: Path, rel: str) -> bool:
    """Whether ``out / rel`` lies inside ``out`` (a stamp is data: never follow it elsewhere)."""
    try:
        (out / rel).resolve().relative_to(out.resolve())
    except ValueError:
        return False
    return True


def _log_removed(paths: list[Path], name: str, out: Path, log: Callable[[str], None]) -> None:
    for p in paths:
        log(f"[{name}] removed {p.relative_to(out)}, left by an interrupted run")


def stage_order(names: list[str] | None = None) -> list[str]:
    """Stages (all, or those needed for ``names``) in dependency order."""
    want = list(STAGES) if names is None else list(names)
    order: list[str] = []

    def visit(n: str) -> None:
        if n in order:
            return
        for u in STAGES[n].upstream:
            visit(u)
        order.append(n)

    for n in want:
        if n not in STAGES:
            raise KeyError(f"unknown stage {n!r}; known: {', '.join(STAGES)}")
        visit(n)
    return order


def run_all(study: Study, out: str | Path, *, force: bool = False, progress: bool = False,
            stages: list[str] | None = None, scheduler: str | None = None) -> list[str]:
    """Run every stage (or those needed for ``stages``); return those that ran."""
    return [
        n for n in stage_order(stages)
        if run_stage(n, study, out, force=force, progress=progress, scheduler=scheduler)
    ]
