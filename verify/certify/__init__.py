"""Certificate mathematics: LMIs (:mod:`.lmi`), exact and ball-arithmetic re-checks, proof
artefacts, printed bounds, norms, the truncation and sampled-data certificates, and the
robustness margin. Depends on ``design`` and :mod:`verify.common` only."""
