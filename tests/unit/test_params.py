"""Parameter validation and config loading (issue 2, bad input)."""

from __future__ import annotations

import math

import pytest

from design.params import (
    ConfigError,
    DiscretisationParams,
    DisturbanceParams,
    PlantParams,
    Study,
    load_config,
    study_from_dict,
)

BAD = [
    (PlantParams, {"I_h": 0.0}, r"plant\.I_h must be in \(0, inf\] kg m\^2, got 0.0"),
    (PlantParams, {"I_h": -1.0}, r"plant\.I_h"),
    (PlantParams, {"EI": -2.0}, r"plant\.EI must be in \(0, inf\]"),
    (PlantParams, {"L": 0.0}, r"plant\.L must be in \(0, 1000\] m"),
    (PlantParams, {"rho": 0.0}, r"plant\.rho must be in \(0, inf\] kg/m"),
    (PlantParams, {"m": -0.1}, r"plant\.m must be in \[0, inf\]"),
    (PlantParams, {"EI": math.nan}, r"plant\.EI must be finite, got nan"),
    (PlantParams, {"L": "1"}, r"plant\.L must be a real number"),
    (PlantParams, {"zeta": 1.0}, r"plant\.zeta must be in \[0, 1\)"),
    (DisturbanceParams, {"alpha_min": 1.0, "alpha_max": -1.0}, r"disturbance\.alpha_max must be in \(1, inf\]"),
    (DisturbanceParams, {"b": math.inf}, r"disturbance\.b must be finite"),
    (DiscretisationParams, {"n_elements": 0}, r"discretisation\.n_elements must be an integer in \[1, 2000\], got 0"),
    (DiscretisationParams, {"n_elements": 2.5}, r"discretisation\.n_elements must be an integer, got 2.5"),
    (DiscretisationParams, {"n_modes": -1}, r"discretisation\.n_modes"),
    (DiscretisationParams, {"n_elements": 2, "n_modes": 5}, r"n_modes must be an integer in \[0, 4\]"),
]


@pytest.mark.parametrize(("cls", "kwargs", "match"), BAD)
def test_bad_parameters_raise_naming_the_parameter(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_simulation_length_is_bounded():
    from design.params import SimulationParams

    with pytest.raises(ConfigError, match=r"simulation\.horizon_s \* simulation\.sample_rate_hz = 1e\+10 samples"):
        SimulationParams(sample_rate_hz=1e6, horizon_s=1e4)
    assert SimulationParams(sample_rate_hz=1e4, horizon_s=200.0)


def test_alpha_range_check():
    d = DisturbanceParams()
    assert d.check_alpha(-1) == -1.0
    with pytest.raises(ConfigError, match=r"alpha must be in \[-1, 1\] s/rad, got 1.01"):
        d.check_alpha(1.01)


def test_defaults_are_the_papers():
    s = Study()
    assert (s.plant.I_h, s.plant.EI, s.plant.rho, s.plant.m, s.plant.L) == (0.5, 2.0, 0.2, 0.6, 1.0)
    assert (s.disturbance.a, s.disturbance.b, s.disturbance.c) == (0.2, 0.2, 0.02)
    assert s.disturbance.alpha_antidamped == pytest.approx(0.1)


def test_paper_config_equals_defaults():
    s = load_config("configs/paper.toml")
    assert s.plant == PlantParams() and s.disturbance == DisturbanceParams()


def test_unknown_keys_and_sections_are_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key\(s\) plant\.Ih"):
        study_from_dict({"plant": {"Ih": 1.0}})
    with pytest.raises(ConfigError, match=r"unknown section\(s\) 'plnt'"):
        study_from_dict({"plnt": {}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nI_h = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.toml")


def test_sweep_range_must_lie_in_disturbance_range():
    with pytest.raises(ConfigError, match=r"sweep alpha range \[-2, 1\] must lie inside"):
        study_from_dict({"sweep": {"alpha_min": -2.0}})
    with pytest.raises(ConfigError, match=r"sweep\.alpha_max must be in \(0\.5, inf\]"):
        study_from_dict({"sweep": {"alpha_min": 0.5, "alpha_max": 0.5}})
    with pytest.raises(ConfigError, match=r"sweep\.n_alpha must be an integer in \[1, 100000\], got 0"):
        study_from_dict({"sweep": {"n_alpha": 0}})
