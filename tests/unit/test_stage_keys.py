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


def test_a_stage_the_cli_ran_is_up_to_date_for_the_stamp_check(tmp_path):
    """``make report`` runs the stamp check, then the stages through ``python -m verify``: both must
    compute the same keys from a plain environment (the CLI pins the OpenBLAS kernel, which the key
    includes; a check that did not re-ran the whole study every time)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    cfg = str(root / "tests" / "data" / "reduced.toml")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS",
                                                             "OMP_NUM_THREADS")}
    run = subprocess.run([sys.executable, "-m", "verify", "run", "model", "--config", cfg, "--out", str(tmp_path)],
                         env=env, cwd=root, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    check = subprocess.run([sys.executable, "-m", "verify.pipeline.stampcheck", str(tmp_path), cfg],
                           env=env, cwd=root, capture_output=True, text=True, timeout=300)
    assert check.returncode == 0 and "will re-run" not in check.stderr, check.stderr
    assert (tmp_path / ".stamps" / "model.json").exists()
    again = subprocess.run([sys.executable, "-m", "verify", "run", "model", "--config", cfg, "--out", str(tmp_path)],
                           env=env, cwd=root, capture_output=True, text=True, timeout=300)
    assert "up to date" in again.stderr, again.stderr


def test_an_edited_c_kernel_reruns_the_stages_that_simulate(monkeypatch):
    # the compiled simulator is design/kernels/kernel.c: its source is part of the code hash of
    # every stage whose code imports design.kernels, and of no other (the model stage does not
    # simulate); a stage's key includes its code hash (pipeline.stage_key)
    from pathlib import Path

    kernel = Path(pipeline._PROJECT_ROOT) / "design" / "kernels" / "kernel.c"
    mods = {n: s.target.split(":")[0] for n, s in pipeline.STAGES.items()}
    before = {n: pipeline._code_hash(m) for n, m in mods.items()}
    real = Path.read_bytes

    def edited(self):
        data = real(self)
        return data + b"\n/* edited */\n" if self == kernel else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    after = {n: pipeline._code_hash(m) for n, m in mods.items()}
    uses = {n for n, m in mods.items() if "design.kernels.build" in pipeline._project_imports(m)}
    assert "simulate" in uses and "montecarlo" in uses and "model" not in uses
    assert {n for n in mods if before[n] != after[n]} == uses
