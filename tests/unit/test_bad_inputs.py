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
    from verify.certify.beam_exact import pinned_exact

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
    from verify.pipeline.stages.fuzzy import optimisation_table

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


# --------------------------------------------------------------------------- named early (issue 22)
#: Values that failed late (the design stage, minutes in) or under another name; now refused
#: by load_config, naming the key and the range that works.
LATE_FAILURES = [
    ({"simulation": {"sample_rate_hz": 1.0}},
     r"simulation\.sample_rate_hz = 1\.0 Hz is too low for the noise model: .* sample_rate_hz must be >= "
     r"1 / noise_sample_time = 10 Hz"),
    ({"plant": {"I_h": 1e-320}},
     r"plant\.I_h = 1e-320 kg m\^2 must be >= 1e-12 times the link's inertia .* >= 6\.67e-13 kg m\^2"),
    ({"disturbance": {"b": 1e6}},
     r"disturbance\.b = 1000000\.0 N m: .* design\.bounds\.gain\[1\] = 1000 N m s/rad: no design can "
     r"stabilise the loop\. disturbance\.b must be <= 1e\+04 N m"),
    ({"simulation": {"noise_power": 1e6}},
     r"simulation\.noise_power = 1000000\.0 N\^2 m\^2 s, read as a hub torque .* simulation\.noise_power "
     r"must be <= 16\.3 N\^2 m\^2 s"),
    ({"discretisation": {"n_modes": 49}}, r"discretisation\.n_modes must be an integer in \[0, 12\], got 49"),
]


@pytest.mark.parametrize(("raw", "match"), LATE_FAILURES, ids=[repr(r[0])[:40] for r in LATE_FAILURES])
def test_a_value_that_makes_the_design_impossible_is_refused_at_load_time(tmp_path, raw, match):
    with pytest.raises(ConfigError, match=match):
        study_from_dict(raw)
    # and by the command line, before any stage: exit 2 (1 is the gate's "does not hold")
    from verify.__main__ import main

    sec, kv = next(iter(raw.items()))
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[{sec}]\n" + "".join(f"{k} = {v!r}\n" for k, v in kv.items()))
    assert main(["run", "model", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_the_feasibility_bounds_are_tight():
    # each refuses just beyond its stated limit and accepts at it
    SimulationParams(sample_rate_hz=10.0)
    with pytest.raises(ConfigError, match="too low for the noise model"):
        SimulationParams(sample_rate_hz=10.0 * (1 - 1e-6))
    study_from_dict({"disturbance": {"b": 1e4}})
    with pytest.raises(ConfigError, match=r"disturbance\.b must be <= 1e\+04"):
        study_from_dict({"disturbance": {"b": 1e4 * (1 + 1e-9)}})
    J = PlantParams().J_rigid
    at = 10.0 * 2 * J * 0.35 * 2.0
    study_from_dict({"simulation": {"noise_power": at * (1 - 1e-9)}})
    with pytest.raises(ConfigError, match=r"simulation\.noise_power .* must be <="):
        study_from_dict({"simulation": {"noise_power": at * (1 + 1e-9)}})
    # the torque reading only: read as an angle noise the same power is not refused here
    study_from_dict({"simulation": {"noise_power": 10 * at}, "design": {"noise_readings": ["theta"]}})
    J_link = 0.2 / 3 + 0.6
    PlantParams(I_h=1e-12 * J_link)
    with pytest.raises(ConfigError, match=r"plant\.I_h"):
        PlantParams(I_h=1e-12 * J_link * (1 - 1e-9))


def test_the_hub_inertia_bound_is_where_the_model_stops_depending_on_it():
    # MIN_HUB_RATIO's claim, against the exact characteristic equation (a second method): from
    # a hub 1e-10 kg m^2 down the modes no longer move (to 1e-7), and both methods agree
    from design.plant import pinned_frequencies
    from verify.certify.beam_exact import pinned_exact

    tiny = PlantParams(I_h=1e-10)
    at = PlantParams(I_h=1e-12 * (0.2 / 3 + 0.6))
    assert pinned_frequencies(at, 24, 4) == pytest.approx(pinned_frequencies(tiny, 24, 4), rel=1e-7)
    assert pinned_exact(at, 4) == pytest.approx(pinned_frequencies(at, 24, 4), rel=1e-4)


def test_a_deeply_nested_array_is_a_config_error_exit_2(tmp_path):
    # was RecursionError, exit 1 -- the gate's "a certificate does not hold"
    from verify.__main__ import main

    cfg = tmp_path / "deep.toml"
    cfg.write_text("x = " + "[" * 100000 + "]" * 100000 + "\n")
    with pytest.raises(ConfigError, match=r"config 'deep\.toml' nests arrays or tables too deeply"):
        load_config(cfg)
    assert main(["check", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2


def test_an_unexpected_shape_is_a_config_error(tmp_path):
    cfg = tmp_path / "shape.toml"
    cfg.write_text('[design]\nnoise_readings = [["theta"]]\n')
    with pytest.raises(ConfigError, match=r"config 'shape\.toml'|design\.noise_readings"):
        load_config(cfg)
