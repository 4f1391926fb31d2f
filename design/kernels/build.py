"""Compile design/kernels/kernel.c once per machine and source, and load it (ctypes).

The shared library is cached beside the source (``design/kernels/__pycache__``, or
``$FLEXSTUDY_KERNEL_CACHE``) under a name that is the hash of everything that decides its
machine code: the C source, the constants prepended to it (:func:`header`: register and
opcode numbers from :mod:`design.kernels.blocks`, the exp/tanh coefficients of
:mod:`design.kernels.mathfn`), the compiler's version, the flags and the CPU (``-march=native``).
A changed source therefore compiles anew; nothing stale is ever loaded. The library is written
to a temporary name and renamed into place, so concurrent processes (pytest-xdist, Dask
workers) that compile at once each finish with a complete file.

Flags: ``-O3 -march=native`` (vectorised loops over the runs of a tile), ``-ffp-contract=off``
(no fused multiply-add that the source does not write; it writes ``fma()`` where it wants one),
``-fno-math-errno`` (``floor``/``fma`` vectorise), no ``-ffast-math`` (no reassociation, IEEE
NaN and infinity semantics): the arithmetic is the source's, so results are the same bits on any
x86-64 (``fma`` is correctly rounded in hardware and in the C library alike).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from design.kernels import mathfn
from design.kernels.blocks import CODE_WIDTH, OPS, REGISTERS

__all__ = ["KernelUnavailable", "library", "header", "compile_library", "CFLAGS", "CACHE_ENV", "CC_ENV"]

SOURCE = Path(__file__).with_name("kernel.c")
#: Environment variables: the cache directory, the C compiler.
CACHE_ENV, CC_ENV = "FLEXSTUDY_KERNEL_CACHE", "CC"
CFLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math",
          # -O3 without the passes that cost compile time here and gave nothing measurable
          "-fno-unswitch-loops", "-fno-peel-loops", "-fno-split-loops", "-fno-tree-loop-distribution",
          "-fno-ipa-cp-clone", "-fno-version-loops-for-strides", "-fno-tree-partial-pre",
          "-fno-predictive-commoning", "-fno-split-paths", "-fno-loop-interchange", "-fno-loop-unroll-and-jam",
          "-fPIC", "-shared", "-std=c11")


class KernelUnavailable(RuntimeError):
    """No C compiler, or it failed: the compiled simulator cannot be used (the numpy loop can)."""


def header() -> str:
    """The constants kernel.c is compiled with, as C ``#define`` lines (one owner each: Python)."""
    from design.kernels.loop import TILE

    lines = [f"#define TILE {TILE}", f"#define N_REGISTERS {len(REGISTERS)}", f"#define CODE_WIDTH {CODE_WIDTH}"]
    lines += [f"#define REG_{name} {i}" for i, name in enumerate(REGISTERS)]
    lines += [f"#define OP_{name} {code}" for name, code in OPS.items()]
    lines += [f"#define {name} {float(value).hex()}" for name, value in mathfn.C_CONSTANTS.items()]
    return "\n".join(lines) + "\n"


def _compiler() -> str:
    cc = os.environ.get(CC_ENV) or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise KernelUnavailable("no C compiler found (cc, gcc or clang on PATH, or $CC): the compiled "
                                "simulator is unavailable; use engine='numpy'")
    return cc


def _cpu() -> str:
    """What -march=native depends on: the CPU's model and flags."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    keep = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(keep)))


def _cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else SOURCE.with_name("__pycache__")


def _key(cc: str, source: str) -> str:
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise KernelUnavailable(f"the C compiler {cc!r} does not run: {exc}") from exc
    h = hashlib.sha256()
    for part in (source, version, " ".join(CFLAGS), _cpu(), platform.machine()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def compile_library(out: Path | None = None) -> Path:
    """Compile kernel.c (with :func:`header`) into the cache, unless there already; its path.

    Raises
    ------
    KernelUnavailable
        Without a working C compiler, or when the compilation fails (the message holds its
        output).
    """
    cc = _compiler()
    source = header() + SOURCE.read_text()
    key = _key(cc, source)
    name = f"flexkernel-{key}.so"
    if out is None:
        dirs = [_cache_dir()]
        if not os.environ.get(CACHE_ENV):  # a read-only install: the user's temporary directory
            dirs.append(Path(tempfile.gettempdir()) / f"flexstudy-kernel-{os.getuid()}")
        for d in dirs:
            if (d / name).exists():
                return d / name
        for d in dirs:
            try:
                d.mkdir(parents=True, exist_ok=True)
            except OSError:
                continue
            if os.access(d, os.W_OK):
                out = d / name
                break
        else:
            raise KernelUnavailable(f"no writable cache directory for the compiled simulator among "
                                    f"{', '.join(map(str, dirs))} (set ${CACHE_ENV})")
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="flexkernel-") as tmp:
        src = Path(tmp) / "kernel.c"
        src.write_text(source)
        so = Path(tmp) / "kernel.so"
        proc = subprocess.run([cc, *CFLAGS, "-o", str(so), str(src), "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise KernelUnavailable(f"compiling {SOURCE.name} failed ({cc}, exit {proc.returncode}):\n"
                                    f"{proc.stderr.strip()[-4000:]}")
        fd, part = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.")
        with os.fdopen(fd, "wb") as f:
            f.write(so.read_bytes())
        os.replace(part, out)  # atomic: another process sees no file or a whole one
    for old in out.parent.glob("flexkernel-*.so"):  # libraries of earlier sources (a process that
        if old != out:                               # has one loaded keeps its mapping)
            with contextlib.suppress(OSError):
                old.unlink()
    return out


@functools.lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The loaded kernel (compiled first if needed; once per process).

    Raises
    ------
    KernelUnavailable
        As :func:`compile_library`.
    """
    lib = ctypes.CDLL(str(compile_library()))
    i64, dp, vp = ctypes.c_int64, ctypes.POINTER(ctypes.c_double), ctypes.c_void_p
    lib.kernel_exp_tanh.argtypes = [vp, vp, vp, i64]
    lib.kernel_exp_tanh.restype = None
    lib.kernel_run_chunk.argtypes = [i64, i64, i64, i64, i64, vp, i64, vp, vp, vp, i64, vp]
    lib.kernel_run_chunk.restype = ctypes.c_int
    del dp
    return lib
