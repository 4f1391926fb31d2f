"""Command line: ``python -m verify {list,run,all,check} ...``.

Every stage writes only under ``--out`` (default ``reports``) and is skipped
when its inputs are unchanged; see :mod:`verify.pipeline`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from design.params import ConfigError, load_config

DEFAULT_CONFIG = "configs/paper.toml"


def _parser() -> argparse.ArgumentParser:
    from verify.pipeline import STAGES

    stages = "\n".join(f"  {s.name:<14} {s.doc}" for s in STAGES.values())
    p = argparse.ArgumentParser(
        prog="python -m verify",
        description="Reproducible study of the hybrid sliding-mode / H-infinity controller.",
        epilog=f"stages (in dependency order):\n{stages}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--config", default=DEFAULT_CONFIG, help="study TOML (default: %(default)s)")
        sp.add_argument("--out", default="reports", help="report directory (default: %(default)s)")
        sp.add_argument("--force", action="store_true", help="run even if the stamp is up to date")
        sp.add_argument("--scheduler", default=None,
                        help="where the Monte Carlo runs execute: 'serial', a Dask scheduler address "
                             "tcp://host:port, or '' for a local cluster (default: $FLEXSTUDY_SCHEDULER, "
                             "else [cluster] scheduler in the config, else a local cluster)")

    sub.add_parser("list", help="list the stages")
    r = sub.add_parser("run", help="run one stage (and nothing else)")
    r.add_argument("stage", choices=sorted(STAGES))
    common(r)
    a = sub.add_parser("all", help="run every stage that is out of date")
    common(a)
    c = sub.add_parser("check", help="exit 1 if a required certificate does not hold")
    common(c)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = _parser().parse_args(argv)
    from verify import pipeline

    if args.cmd == "list":
        for s in pipeline.STAGES.values():
            print(f"{s.name:<14} after: {', '.join(s.upstream) or '-':<24} {s.doc}")
        return 0
    try:
        study = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    progress = sys.stderr.isatty() and not os.environ.get("CI")
    out = Path(args.out)
    try:
        if args.cmd == "run":
            pipeline.run_stage(args.stage, study, out, force=args.force, progress=progress,
                               scheduler=args.scheduler)
        elif args.cmd == "all":
            pipeline.run_all(study, out, force=args.force, progress=progress, scheduler=args.scheduler)
        elif args.cmd == "check":
            from verify.gate import check

            return check(study, out, progress=progress)
    except (OSError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug or an unexpected library error: still one clear line, exit 2
        print(f"error: unexpected {type(exc).__name__}: {exc} (nothing half-written: outputs are atomic)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: completed stages are kept; re-run to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
