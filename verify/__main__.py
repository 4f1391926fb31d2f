"""Command line: ``python -m verify {list,run,all,check} ...``.

Every stage writes only under ``--out`` (default ``reports``) and is skipped
when its inputs are unchanged; see :mod:`verify.pipeline.runner`.

Exit codes: 0 done; 1 ``check`` found a required certificate that does not
hold; 2 an error (bad config, unwritable directory, failed stage); 130
interrupted (SIGINT, Ctrl-C); 143 terminated (SIGTERM). An interrupted or
terminated stage leaves no stamp and no partial file, so the next run redoes
it. A signal interrupts even a solver (every solve runs through
:func:`design.interrupts.call`) within a fraction of a second, and one that a
library swallowed is raised when the stage returns (:func:`design.interrupts.watch`):
an interrupt is never exit 0. Only the standard library (and
:mod:`design.interrupts`, which imports nothing else) is imported at module
level: the heavy imports (numpy, pandas, the solvers) happen inside
:func:`main`, where an interrupt during them is still an interrupt, not a
traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from verify.common import blas  # noqa: E402 (standard library only)

# before numpy is imported: one thread, one OpenBLAS kernel (the stage cache keys on it)
blas.pin()

#: The paper's study, found beside the package (not in the working directory), so that
#: ``python -m verify`` works from anywhere in an editable install of the repository.
from design import interrupts  # noqa: E402 (standard library only)
from design.interrupts import Terminated  # noqa: E402

#: The paper's study, found beside the package (not in the working directory), so that
#: ``python -m verify`` works from anywhere in an editable install of the repository.
DEFAULT_CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "paper.toml")

EXIT_GATE_FAILED = 1
EXIT_ERROR = 2
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM


def _on_sigterm(signum, frame):
    raise Terminated


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose help ends with every command's own help (options included)."""

    commands: dict[str, argparse.ArgumentParser] | None = None

    def format_help(self) -> str:
        text = super().format_help()
        for name, sp in (self.commands or {}).items():
            body = sp.format_help().rstrip().splitlines()
            text += f"\ncommand {name!r}:\n" + "\n".join("  " + line for line in body) + "\n"
        return text


def _parser() -> argparse.ArgumentParser:
    from verify.pipeline.runner import STAGES

    stages = "\n".join(f"  {s.name:<14} {s.doc}" for s in STAGES.values())
    p = _Parser(
        prog="python -m verify",
        description="Reproducible study of the hybrid sliding-mode / H-infinity controller.",
        epilog=f"stages (in dependency order):\n{stages}\n\n"
               "exit codes: 0 ok, 1 a required certificate does not hold (check), 2 error, "
               "130 interrupted, 143 terminated",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", required=True, metavar="{list,run,all,check}")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--config", default=DEFAULT_CONFIG, metavar="TOML",
                        help="study TOML (default: configs/paper.toml of the repository, wherever you "
                             "run from; a relative path is relative to the working directory)")
        sp.add_argument("--out", default="reports", metavar="DIR",
                        help="report directory (default: %(default)s, in the working directory)")
        sp.add_argument("--force", action="store_true", help="run even if the stamp is up to date")

    def scheduler(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--scheduler", default=None,
                        help="where the Monte Carlo runs execute: 'serial', a Dask scheduler address "
                             "tcp://host:port, or '' for a local cluster (default: $FLEXSTUDY_SCHEDULER, "
                             "else [cluster] scheduler in the config, else a local cluster)")

    sub.add_parser("list", help="list the stages", description="List the stages and what each needs.")
    r = sub.add_parser("run", help="run one stage (and nothing else)",
                       description="Run one stage; its upstream stages must have run.")
    r.add_argument("stage", choices=list(STAGES), help="the stage to run")
    common(r)
    scheduler(r)
    a = sub.add_parser("all", help="run every stage that is out of date",
                       description="Run every stage that is out of date, in dependency order.")
    common(a)
    scheduler(a)
    c = sub.add_parser("check", help="exit 1 if a required certificate does not hold",
                       description="Run (or reuse) the certificates stage and gate on it.")
    common(c)
    p.commands = dict(sub.choices)
    return p


def _main(argv: list[str] | None) -> int:
    from design.params import ConfigError, load_config

    args = _parser().parse_args(argv)
    from verify.pipeline import runner as pipeline

    if args.cmd == "list":
        for s in pipeline.STAGES.values():
            print(f"{s.name:<14} after: {', '.join(s.upstream) or '-':<24} {s.doc}")
        return 0
    try:
        study = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    from verify.common.progress import mode as progress_mode
    from verify.common.progress import record_seconds, stage_output

    try:
        progress = progress_mode() != "off"
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    out = Path(args.out)
    sched = getattr(args, "scheduler", None)
    try:
        if args.cmd in ("run", "all") and sched not in (None, "", "serial") and (
                args.cmd == "all" or args.stage == "montecarlo"):
            from verify.study.montecarlo import check_scheduler

            check_scheduler(study, sched)
        if args.cmd == "run" and (why := _missing_upstream(pipeline, args, out)):
            print(f"error: {why}", file=sys.stderr)
            return EXIT_ERROR
        if args.cmd == "run":
            t0 = time.monotonic()
            with stage_output(args.stage, out):
                ran = pipeline.run_stage(args.stage, study, out, force=args.force, progress=progress,
                                         scheduler=sched)
            if ran:
                record_seconds(out, args.stage, time.monotonic() - t0)
        elif args.cmd == "all":
            with stage_output("all", out):
                pipeline.run_all(study, out, force=args.force, progress=progress, scheduler=sched)
        elif args.cmd == "check":
            from verify.pipeline.gate import check

            with stage_output("check", out):
                return check(study, out, progress=progress)
    except (OSError, RuntimeError, ValueError) as exc:
        interrupts.raise_if_signalled()  # an interrupt a library turned into an error: exit 130/143
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except Exception as exc:  # a bug or an unexpected library error: still one clear line, exit 2
        interrupts.raise_if_signalled()
        print(f"error: unexpected {type(exc).__name__}: {exc} (nothing half-written: outputs are atomic)",
              file=sys.stderr)
        return EXIT_ERROR
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (module docstring).

    Everything, the imports of numpy, pandas and the solvers included, runs
    inside the ``KeyboardInterrupt`` handler, so Ctrl-C at any moment prints
    one line and exits 130. SIGTERM is handled alike (exit 143) while
    ``main`` runs in the main thread.
    """
    in_main_thread = _is_main_thread()
    if in_main_thread:
        old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        # a signal swallowed anywhere (a library that caught the KeyboardInterrupt and went
        # on) is raised when _main returns: it never ends as exit 0
        with interrupts.watch():
            return _main(argv)
    except KeyboardInterrupt as exc:
        if in_main_thread:
            # a second Ctrl-C while we report the first would be a traceback
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        word = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"{word}: completed stages are kept, nothing half-written; re-run to resume",
              file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    finally:
        if in_main_thread:
            for sig, handler in old.items():
                signal.signal(sig, handler)


def _missing_upstream(pipeline, args: argparse.Namespace, out: Path) -> str:
    """'' if every stage ``args.stage`` reads from has run in ``out``, else what to run first."""
    missing = [u for u in pipeline.STAGES[args.stage].upstream if pipeline.read_stamp(out, u) is None]
    if not missing:
        return ""
    chain = " then ".join(_command(["run", u], args) for u in pipeline.stage_order(missing))
    return (f"stage {args.stage!r} needs stage(s) {', '.join(map(repr, missing))}, which have not run in "
            f"{str(out)!r}: run {_command(['all'], args)} (every stage that is out of date), or {chain} first")


def _command(words: list[str], args: argparse.Namespace) -> str:
    """The command line that runs ``words`` with this call's config and report directory."""
    cmd = ["python -m verify", *words]
    if args.config != DEFAULT_CONFIG:
        cmd += ["--config", args.config]
    if args.out != "reports":
        cmd += ["--out", args.out]
    return "`" + " ".join(cmd) + "`"


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _exit(code: int) -> None:
    """Exit with ``code``; at once after an interrupt, or while an abandoned solve still runs.

    An interrupted solve (:func:`design.interrupts.call`) may go on in compiled code
    for minutes; the interpreter's shutdown would wait for it, or crash when it
    touches what shutdown freed. And the shutdown itself (freeing casadi's, numpy's,
    Dask's modules) takes 1.5 s on a loaded machine (measured), most of the 2 s an
    interrupt may take. Every ``finally`` block has run by now: nothing is left to do.
    """
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED) or interrupts.abandoned():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit(main())
