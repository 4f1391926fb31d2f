"""The paper's structure as a tunable design (design/tune.py) and the optimiser's bad-input paths.

* :func:`design.tune.build_tuned` builds the observed sliding mode / hybrid from its design
  variables, and refuses unknown kinds and missing values by name;
* the describing function the design model gives the switching term
  (:func:`design.families.describing_gain`) against a Monte-Carlo estimate of Bussgang's gain;
* bad input and a failed design: clear messages naming the constraint, nothing overwritten.

The optimiser itself (:mod:`design.optimise`) is tested against LQR optima in test_optimise.py.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from design import tune
from design.controllers import closed_loop_linear
from design.families import describing_gain
from design.optimise import DesignError, problem_for, solve
from design.params import ConfigError, DesignParams, Study
from design.plant import build_model
from design.readings import reading_plant


@pytest.fixture(scope="module")
def paper():
    return Study()


# --------------------------------------------------------------------------- build_tuned
def test_build_tuned_makes_the_observed_design_and_names_what_is_wrong(paper):
    values = {"lam": 3.0, "k_ratio": 1.2, "gain": 10.0, "observer_bandwidth": 10.0}
    ctrl = tune.build_tuned(paper, "smc", values)
    assert ctrl.name == "optimised/smc" and ctrl.observer.bandwidth == pytest.approx(10.0)
    # k = eq. 17's gain times k_ratio, phi = k / gain: the boundary layer the values ask for
    k = ctrl.inner.gains["k"]
    assert k == pytest.approx(1.2 * tune._switching_gain(paper, "smc"), rel=1e-12)
    with pytest.raises(ValueError, match="unknown design kind 'pid'"):
        tune.build_tuned(paper, "pid", values)
    with pytest.raises(ValueError, match=r"miss \['hinf_scale'\]"):
        tune.build_tuned(paper, "hybrid", values)


def test_small_gains_leave_the_anti_damped_link_unstable(paper):
    # the smallest gains of the box at alpha = -1, where the friction is anti-damping: the
    # optimiser must start elsewhere (design.optimise checks the start's stability)
    start = {"lam": 0.2, "k_ratio": 1.0, "gain": 0.05, "observer_bandwidth": 0.5}
    model = build_model(reading_plant(paper, "corrected"), paper.disturbance, paper.discretisation)
    ctrl = tune.build_tuned(paper, "smc", start)
    assert np.max(np.linalg.eigvals(closed_loop_linear(model, ctrl, -1.0).A).real) > 0


# --------------------------------------------------------------------------- describing function
def _gain(k: float, phi: float, sigma: float) -> float:
    k_ratio = 1.0
    ctx = SimpleNamespace(const={"k17": k / k_ratio})
    return float(describing_gain([1.0, k_ratio, k / phi], sigma, ctx, False))


@pytest.mark.parametrize("ratio", [0.3, 1.0, 3.0])
def test_describing_gain_is_bussgangs_gain(ratio):
    # Bussgang: for Gaussian S, the best linear fit of k sat(S/phi) is E[S f(S)] / E[S^2]
    k, phi = 2.0, 0.5
    sigma = phi * ratio
    S = np.random.default_rng(3).normal(0.0, sigma, 2_000_000)
    mc = float(np.mean(S * k * np.clip(S / phi, -1, 1)) / np.mean(S * S))
    assert _gain(k, phi, sigma) == pytest.approx(mc, rel=3e-3)


def test_describing_gain_limits():
    # relay (phi -> 0): k sqrt(2/pi) / sigma; linear zone (sigma -> 0): k / phi
    assert _gain(2.0, 1e-9, 0.1) == pytest.approx(2.0 * math.sqrt(2 / math.pi) / 0.1, rel=1e-6)
    assert _gain(2.0, 0.5, 1e-9) == pytest.approx(4.0, rel=1e-12)


# --------------------------------------------------------------------------- bad input, failure
@pytest.mark.parametrize("kw, words", [
    ({"torque_rms_max": 0.0}, ["design.torque_rms_max", "(0, inf]"]),
    ({"torque_peak_max": -1.0}, ["design.torque_peak_max", "(0, inf]"]),
    ({"bounds": (("lam", 5.0, 10.0),)}, ["design.start.lam", "design.bounds.lam", "[5, 10]"]),
    ({"bounds": (("foo", 1.0, 2.0),)}, ["foo", "design.bounds", "known"]),
    ({"max_iter": 0}, ["design.max_iter", "[1, 10000]"]),
    ({"noise_readings": ("wind",)}, ["design.noise_readings", "theta", "torque"]),
    ({"feedforward_model": "exact"}, ["design.feedforward_model", "'rigid'", "'inverse'"]),
])
def test_design_section_rejects_bad_input(kw, words):
    with pytest.raises(ConfigError) as exc:
        replace(DesignParams(), **kw)
    for w in words:
        assert w in str(exc.value)


def test_constraints_no_design_meets_are_a_named_error(paper):
    # every pole faster than 5 1/s with a step's peak torque under 0.5 N m: no PID does both
    # (an rms bound below what any controller can reach is refused earlier, by the config's own
    # check), and the error names the constraints the best point found still violates
    # (the check grid = the grid: one solve, no exchange rounds; the error is the same)
    st = paper.replace(design=replace(paper.design, torque_peak_max=0.5, decay_margin=5.0, max_iter=4,
                                      exchange_alphas=paper.design.n_alpha))
    model = build_model(reading_plant(st, "corrected"), st.disturbance, st.discretisation)
    with pytest.raises(DesignError, match=r"no point meets the constraints.*violated: .*decay_margin by"):
        solve(problem_for(st, "baseline/pid"), model, st.simulation, st.plant.J_rigid)


def test_failed_design_leaves_the_previous_outputs(tmp_path: Path, monkeypatch, paper):
    import verify.pipeline.stages.design as stage
    from verify.pipeline.runner import run_stage

    def fail(*args, **kwargs):
        raise DesignError("IPOPT found no feasible point of the smc design problem (test)")

    monkeypatch.setattr(stage, "_designs", fail)
    tables = tmp_path / "tables"
    tables.mkdir()
    before = {n: f"previous {n}\n" for n in ("design.json", "design.csv", "design_check.csv")}
    for n, text in before.items():
        (tables / n).write_text(text)
    with pytest.raises(DesignError, match="no feasible point"):
        run_stage("design", paper, tmp_path, force=True, log=lambda s: None)
    for n, text in before.items():
        assert (tables / n).read_text() == text
    assert not list(tmp_path.rglob("*.tmp*"))
