"""Drop the stamp of every stage whose outputs are missing or changed on disk.

``make`` only sees the stamps; a deleted or edited table would otherwise go
unnoticed. Run before the stage rules (``make report`` does): a stage whose
stamp is dropped is then re-run by ``make``, and everything after it too.
Standard library only, so it costs milliseconds.

Usage: ``python -m verify.stampcheck REPORT_DIR``
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path


def stale_stamps(out: Path) -> list[Path]:
    """Stamps in ``out/.stamps`` whose recorded outputs do not match the files."""
    bad = []
    for stamp in sorted((out / ".stamps").glob("*.json")):
        try:
            outputs = json.loads(stamp.read_text())["outputs"]
        except (OSError, ValueError, KeyError, TypeError):
            bad.append(stamp)
            continue
        for rel, sha in outputs.items():
            try:
                ok = hashlib.sha256((out / rel).read_bytes()).hexdigest() == sha
            except OSError:
                ok = False
            if not ok:
                bad.append(stamp)
                break
    return bad


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m verify.stampcheck REPORT_DIR", file=sys.stderr)
        return 2
    for stamp in stale_stamps(Path(argv[0])):
        print(f"[{stamp.stem}] outputs missing or changed: will re-run", file=sys.stderr)
        stamp.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
