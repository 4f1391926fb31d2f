"""The certificate screen of the design stage: may a tuned design be recommended?

The recommended design must hold the certificates :mod:`verify.study.required` names. Two of them
a robustly stable loop can fail: QSR passivity w -> theta_dot and the regional circle criterion,
for the link with every omitted mode (:mod:`verify.certify.truncation`). The design problem
imposes only a frequency condition of the first on the kept-mode loop (necessary for an index
rho >= design.qsr_rho_min, :mod:`design.passivity`; not on the LQG family) and none of the second. The design
stage screens the designs with these two, best first, and recommends the first that holds them
(:func:`verify.study.design_check.recommend`); the certificates stage still poses and proves every
required row of the recommended design, and the gate checks them.
"""

from __future__ import annotations

import numpy as np

from design import interrupts, registry
from design.controllers import Controller
from design.params import Study
from verify.certify import rows
from verify.certify.truncation import certify as certify_truncation

__all__ = ["SCREEN_KINDS", "certificate_screen"]

#: The required kinds (without their ``truncation_`` prefix) the screen asks for.
SCREEN_KINDS = ("qsr_passivity", "circle_sector")


def certificate_screen(study: Study, label: str, ctrl: Controller) -> str:
    """``""`` if the tuned design ``label`` holds ``truncation_qsr_passivity`` and
    ``truncation_circle_sector`` over the study's interval -- posed, solved and proved exactly as
    the certificates stage poses them -- else the kind of the first that does not."""
    cfg = study.certificates
    solvers, _ = rows.installed_solvers()
    try:
        found = certify_truncation(registry.model_for(study, label), ctrl, SCREEN_KINDS, eps=cfg.eps,
                                   qsr_nu=cfg.qsr_nu, sector=rows.circle_sector(study),
                                   theta_dot_region=cfg.theta_dot_region, solvers=solvers)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return f"truncation_{SCREEN_KINDS[0]} (not posed: {type(exc).__name__})"
    for tc in found:
        if not tc.holds:
            return f"truncation_{tc.kind}"
    return ""
