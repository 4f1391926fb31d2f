"""Drop the stamp of every stage whose outputs are missing or changed on disk, or whose seal is not its inputs'.

``make`` only sees the stamps; a deleted or edited table would otherwise go
unnoticed, and so would a stamp written by hand. Run before the stage rules
(``make report`` does): a stage whose stamp is dropped is then re-run by
``make``, and everything after it too. A stamp is dropped when it is unreadable,
lists no outputs, or an output is missing or has another hash; given the config
(``make`` passes it), also when it is not sealed for the stage's inputs as they
are now (:func:`verify.pipeline.runner.stamp_valid`: the seal is keyed by the stage key,
recomputed here from the config, the code and the upstream stamps). A stage
another run is writing is left alone (its lock is held: that run leaves a
consistent stamp). Without the config only the standard library is used, so it
costs milliseconds; with it, about a second (the stage keys need the study).

Usage: ``python -m verify.pipeline.stampcheck REPORT_DIR [CONFIG]``
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import sys
from pathlib import Path


def _busy(out: Path, name: str) -> bool:
    """Whether another run holds stage ``name``'s lock (verify.pipeline.runner.stage_locks)."""
    path = out / ".stamps" / ".locks" / f"{name}.lock"
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def stale_stamps(out: Path, config: str | Path | None = None) -> list[Path]:
    """Stamps in ``out/.stamps`` that do not show their stage up to date (module docstring)."""
    bad = []
    for stamp in sorted((out / ".stamps").glob("*.json")):
        if _busy(out, stamp.stem):
            continue
        try:
            outputs = json.loads(stamp.read_text())["outputs"]
            ok = isinstance(outputs, dict) and bool(outputs)
        except (OSError, ValueError, KeyError, TypeError):
            ok = False
        for rel, sha in (outputs.items() if ok else ()):
            try:
                ok = hashlib.sha256((out / rel).read_bytes()).hexdigest() == sha
            except (OSError, TypeError):
                ok = False
            if not ok:
                break
        if not ok:
            bad.append(stamp)
    if config is not None:
        bad += _unsealed(out, Path(config), set(bad))
    return sorted(set(bad))


def _unsealed(out: Path, config: Path, bad: set[Path]) -> list[Path]:
    """Stamps not sealed for their stage's current inputs, in stage order (a dropped
    upstream stamp drops its dependants' too: their keys cannot be computed)."""
    from design.params import load_config
    from verify.pipeline import runner as pipeline

    study = load_config(config)
    dropped = []
    for name in pipeline.stage_order():
        path = out / ".stamps" / f"{name}.json"
        if not path.exists() or _busy(out, name):
            continue
        if path in bad or any((out / ".stamps" / f"{u}.json") in dropped
                              for u in pipeline.STAGES[name].upstream):
            dropped.append(path)
            continue
        try:
            key = pipeline.stage_key(pipeline.STAGES[name], study, out)
        except RuntimeError:  # an upstream stage has no stamp
            dropped.append(path)
            continue
        if pipeline.stamp_valid(pipeline.read_stamp(out, name), name, key, out):
            dropped.append(path)
    return dropped


def main(argv: list[str]) -> int:
    from verify.common import blas

    blas.pin()  # the stage keys as ``python -m verify`` computes them (they key on the BLAS kernel)
    if len(argv) not in (1, 2):
        print("usage: python -m verify.pipeline.stampcheck REPORT_DIR [CONFIG]", file=sys.stderr)
        return 2
    try:
        stale = stale_stamps(Path(argv[0]), argv[1] if len(argv) == 2 else None)
    except ValueError as exc:  # a bad config: the stages will say so themselves
        print(f"stampcheck: {exc}", file=sys.stderr)
        return 2
    for stamp in stale:
        print(f"[{stamp.stem}] outputs missing or changed, or not sealed for its inputs: will re-run",
              file=sys.stderr)
        stamp.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
