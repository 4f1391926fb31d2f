"""Stage ``gate``: what the gate proved of the certificates, for the report to print (issue 22).

The report used to print ``tables/certificates.csv``'s ``holds`` column as it
was. This stage runs the gate (:func:`verify.pipeline.gate.judge`) on the certificates and
design stages' outputs -- every holding row's proof re-checked on the study's
rebuilt system, the designs re-derived from the config -- and the report prints
its ``proved`` column instead: a row holds in the report only if the gate proved
it. ``make report`` runs it before the report stage (it is upstream of it);
``python -m verify check`` runs the same gate and fails on what it finds.

Outputs
-------
tables/gate.csv
    ``kind, reading, controller, required, holds, proved, problems``: one row per
    certificate row.
tables/gate.txt
    The gate's printed verdict (PASS/FAIL per required certificate, every problem).
"""

from __future__ import annotations

from verify.pipeline.gate import judge
from verify.pipeline.runner import StageContext

__all__ = ["run"]


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    _, text, table = judge(ctx.study, ctx.out)
    return {"tables/gate.csv": table, "tables/gate.txt": text}
