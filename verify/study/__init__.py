"""The study's analyses built on the certificates: metrics, limits, Monte Carlo and the worst
case, the design re-check and what the study requires of its recommended design. Depends on
``design``, :mod:`verify.certify` and :mod:`verify.common`."""
