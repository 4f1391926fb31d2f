"""A stage's cache key follows what it reads of the config: a whole section or one key of one."""

from __future__ import annotations

from dataclasses import replace

from design.params import Study
from verify.pipeline import runner as pipeline


def test_the_design_reruns_when_the_qsr_nu_it_reads_changes_and_not_for_other_certificate_keys(tmp_path):
    spec, base = pipeline.STAGES["design"], Study()
    key = pipeline.stage_key(spec, base, tmp_path)
    nu = base.replace(certificates=replace(base.certificates, qsr_nu=2 * base.certificates.qsr_nu))
    eps = base.replace(certificates=replace(base.certificates, eps=10 * base.certificates.eps))
    assert pipeline.stage_key(spec, nu, tmp_path) != key
    assert pipeline.stage_key(spec, eps, tmp_path) == key


def test_every_stage_reads_sections_or_keys_that_exist():
    study = Study()
    for spec in pipeline.STAGES.values():
        for name in spec.sections:
            sec, _, key = name.partition(".")
            section = study.section(sec)
            assert not key or hasattr(section, key), f"{spec.name}: {name}"
