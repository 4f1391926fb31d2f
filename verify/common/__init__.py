"""What every layer of ``verify`` shares: atomic, canonical artefact writing (:mod:`.io`) and
progress reporting (:mod:`.progress`). Imports nothing else of ``verify``."""
