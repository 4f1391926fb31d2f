"""Every bad input a clear error naming the key, the value and the allowed range (issue 12).

Each row was a traceback, a hang or a runaway allocation before: TypeError
(rules, sigma_bounds), UnicodeDecodeError, a loop of 1e297 sub-steps, an
OverflowError, "zero-size array", "found only 0 of 5 roots", "Array must not
contain infs or NaNs", a 74.5 GiB allocation, hours of sweep. Derived bounds
are tested tight (accepted just inside, refused just beyond) and their
estimates against the model they stand for.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from design.params import (
    MAX_MASS_RATIO,
    MAX_MODE_FREQUENCY,
    ConfigError,
    DisturbanceParams,
    FuzzyParams,
    PlantParams,
    SimulationParams,
    load_config,
    study_from_dict,
)

ROOT = Path(__file__).resolve().parents[2]

BAD_CONFIG = [
    ({"fuzzy": {"rules": 5}},
     r"fuzzy\.rules must be a list of 7 output-set indices in \[0, 2\], one per input set, got 5"),
    ({"fuzzy": {"sigma_bounds": 0.5}},
     r"fuzzy\.sigma_bounds must be a list \[lo, hi\] of standard deviations with 0 < lo < hi \[rad/s\], got 0\.5"),
    ({"fuzzy": {"rules": "2211100"}}, r"fuzzy\.rules must be a list of 7 .* got '2211100'"),
    ({"simulation": {"max_step_s": 1e-300}},
     r"simulation\.max_step_s = 1e-300 s gives 2e\+301 integration steps per run .* allowed at most 2e\+07: "
     r"max_step_s must be >= 1e-06 s"),
    ({"plant": {"EI": 1e300}},
     r"sqrt\(plant\.EI / plant\.rho\) / plant\.L\^2 = 2\.24e\+150 rad/s .* must be <= 1e\+06 rad/s: .* "
     r"\(plant\.EI = 1e\+300 N m\^2"),
    ({"plant": {"rho": 1e-300}},
     r"plant\.m / \(plant\.rho \* plant\.L\) = 6e\+299 \(tip mass over link mass\) must be <= 1e\+05: .* "
     r"plant\.rho = 1e-300 kg/m"),
    ({"plant": {"L": 1e300}}, r"plant\.L must be in \(0, 1000\] m, got 1e\+300"),
    ({"controller": {"lam": 1e300}}, r"controller\.lam must be in \(0, 1e\+06\] 1/s, got 1e\+300"),
    ({"fuzzy": {"grid_alpha": 100001}},
     r"fuzzy\.grid_theta_dot \* fuzzy\.grid_alpha = 201 \* 100001 = 2\.01e\+07 grid points; allowed at most "
     r"5e\+05: .* \(131 GiB here\)"),
    ({"sweep": {"n_alpha": 100000}},
     r"sweep\.n_alpha \* integration steps per run = 100000 \* 2e\+04 = 2e\+09; allowed at most 1e\+08 .* "
     r"about 2\.8 h\); lower sweep\.n_alpha to at most 5000"),
    ({"discretisation": {"n_modes": 16}},
     r"discretisation\.n_modes must be an integer in \[0, 12\], got 16: the certificates' LMIs grow .* "
     r"570 s at 16\)"),
    ({"discretisation": {"n_modes": 12}, "plant": {"EI": 2e6}},   # 1000x the paper's frequencies
     r"flexible mode 12 \(discretisation\.n_modes = 12\) lies near 4\.13e\+06 rad/s .* allowed at most 1e\+06"),
]


@pytest.mark.parametrize(("raw", "match"), BAD_CONFIG, ids=[next(iter(r[0].values())).__repr__()[:40]
                                                             for r in BAD_CONFIG])
def test_bad_config_values_are_config_errors_naming_key_value_and_range(raw, match):
    with pytest.raises(ConfigError, match=match):
        study_from_dict(raw)


def test_config_that_is_not_utf8_is_a_config_error(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"config 'latin1\.toml' is not UTF-8 text \(TOML must be\): "
                                          r"found byte 0xe9 at offset 11"):
        load_config(p)


# --------------------------------------------------------------------------- tight bounds
def test_mode_frequency_estimate_is_the_clamped_beam():
    # against the FE model (a second method) with no tip mass, where the roots of
    # 1 + cos x cosh x = 0 are the exact frequencies
    from design.plant import clamped_frequencies

    p = PlantParams(m=0.0)
    fe = clamped_frequencies(p, 24, 5)
    est = np.array([p.mode_frequency_estimate(k) for k in range(1, 6)])
    assert est == pytest.approx(fe, rel=2e-4)
    # a tip mass lowers every mode: the estimate bounds them from above
    assert np.all(clamped_frequencies(PlantParams(), 24, 5) < est)


def test_highest_mode_bound_is_tight_and_the_accepted_extreme_builds():
    from design.plant import build_model

    x4 = 7 * math.pi / 2
    EI_at = (MAX_MODE_FREQUENCY / x4**2) ** 2 * 0.2        # mode 4 exactly at the limit (rho = 0.2, L = 1)
    ok = study_from_dict({"plant": {"EI": EI_at * (1 - 1e-6)}})
    with pytest.raises(ConfigError, match="flexible mode 4"):
        study_from_dict({"plant": {"EI": EI_at * (1 + 1e-6)}})
    m = build_model(ok.plant, ok.disturbance, ok.discretisation)
    assert np.all(np.isfinite(m.omega_modes)) and m.omega_modes[-1] < MAX_MODE_FREQUENCY


def test_mass_ratio_bound_is_tight_and_the_references_still_agree_at_it():
    from design.plant import pinned_frequencies
    from verify.beam_exact import pinned_exact

    p = PlantParams(m=MAX_MASS_RATIO * 0.2 * 1.0)  # exactly at the limit: accepted
    assert pinned_exact(p, 5) == pytest.approx(pinned_frequencies(p, 24, 5), rel=1e-4)
    with pytest.raises(ConfigError, match=r"tip mass over link mass\) must be <= 1e\+05"):
        PlantParams(m=MAX_MASS_RATIO * 0.2 * (1 + 1e-9))


def test_step_bound_is_tight():
    SimulationParams(horizon_s=20.0, max_step_s=1e-6)             # 2e7 steps: the limit
    with pytest.raises(ConfigError, match=r"2\.02e\+07 integration steps"):
        SimulationParams(horizon_s=20.0, max_step_s=0.99e-6)


def test_the_simulator_refuses_an_unbounded_sub_step_count_it_is_handed():
    # a SimulationParams built past its validation (object.__setattr__ on the frozen dataclass)
    from design.controllers import make_controller
    from design.params import Study
    from design.plant import build_model
    from design.simulate import simulate

    study = Study()
    sim = SimulationParams(horizon_s=0.01)
    object.__setattr__(sim, "max_step_s", 1e-300)
    model = build_model(study.plant, study.disturbance, replace(study.discretisation, n_modes=0))
    ctrl = make_controller(study, "paper", "smc")
    with pytest.raises(ValueError, match=r"simulation\.max_step_s = 1e-300 s needs 1e\+297 sub-steps"):
        simulate(model, ctrl, [0.0], "sine", sim)


def test_b_zero_makes_the_lower_bound_ratio_undefined_not_a_division_by_zero():
    # with b = 0 the disturbance a + c theta_dot has no alpha term: the best
    # estimator is exact, the lower bound 0, the ratio objective / bound undefined
    from verify.stages.fuzzy import optimisation_table

    fz = FuzzyParams(grid_theta_dot=11, grid_alpha=3)
    r = SimpleNamespace(kind="minimax", widths="fixed", status="Solve_Succeeded", success=True,
                        tie_break_status="", objective=0.01, solver_objective=0.01, cross_check=0.01,
                        cross_check_status="optimal")
    tab = optimisation_table([{"variant": "v", "status": "ok", "result": r}], fz, DisturbanceParams(b=0.0))
    assert tab.loc[0, "lower_bound"] == pytest.approx(0.0, abs=1e-15)
    assert math.isnan(tab.loc[0, "objective_over_lower_bound"])
    tab = optimisation_table([{"variant": "v", "status": "ok", "result": r}], fz, DisturbanceParams())
    assert tab.loc[0, "objective_over_lower_bound"] > 0


# --------------------------------------------------------------------------- command line
def test_help_lists_every_commands_options(capsys):
    from verify.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("list", "run", "all", "check"):
        assert f"command '{cmd}':" in out
    assert out.count("--config TOML") >= 3 and out.count("--force") >= 3


def test_make_report_with_a_missing_config_names_it(tmp_path):
    venv_ok = subprocess.run(["make", "-q", ".venv/.installed"], cwd=ROOT, capture_output=True)
    if venv_ok.returncode != 0:
        pytest.skip("the venv is not up to date with the lock; make would reinstall it")
    missing = tmp_path / "nope.toml"
    p = subprocess.run(["make", "--no-print-directory", "report", f"CONFIG={missing}",
                        f"REPORTS={tmp_path / 'r'}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert f"error: config file '{missing}' not found" in p.stderr
    assert "No rule to make target" not in p.stderr
