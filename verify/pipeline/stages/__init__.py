"""The pipeline stages: each module's ``run(ctx)`` maps a study to named artefacts.

A stage reads its inputs (the study, upstream tables through the
:class:`~verify.pipeline.runner.StageContext`) and returns artefacts; it never imports
another stage. The analysis library they call lives in :mod:`verify` and
:mod:`design`. The runner, the cache and the stage list are in
:mod:`verify.pipeline.runner`.
"""
