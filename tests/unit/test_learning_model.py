"""The design model's learning of alpha (design.adaptive.learning_torque, design.sampled_loop).

Reference: the simulation itself -- the nonlinear flexible link, sampled at 1 kHz, with the
adaptive controller's own estimator in the loop -- on noise-free runs, where the metric has no
sampling error: the model with the estimator's torque error must predict it, the model that takes
alpha as known must not (else the test could not tell them apart).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from design import registry
from design.adaptive import ekf_params, learning_torque
from design.optimise import predict, problem_for
from design.params import load_config
from design.simulate import simulate
from design.startup import start_up
from verify.study.metrics import study_metric

ROOT = Path(__file__).resolve().parents[2]
#: A tuned adaptive PID of the paper config (the optimum of a design-stage run with the 2 s start-up).
PID = {"T": 0.0125394, "kd": 1.91292, "ki": 0.0423437, "kp": 2.14953, "zeta": 3.0}
ALPHAS = (-1.0, 1.0)


@pytest.fixture(scope="module")
def study():
    st = load_config(ROOT / "configs" / "paper.toml")
    assert st.design.start_blend_s > 0  # the learning model needs the start-up
    return st


@pytest.mark.parametrize("jump_blend_s", [0.0, 1.0])
def test_the_model_with_the_estimators_learning_predicts_the_noise_free_simulation(study, jump_blend_s):
    """Within 3 % (measured: sine +1.0 % / -1.4 %; square +0.5 % / -0.08 % without the jump blend,
    -0.7 % / +3.7 % with it, at alpha = -1 / +1). The one cell allowed 4 %: the blended square at
    alpha = +1, where the estimator learns again along the blend and the model runs it as if the
    hub followed the blend exactly."""
    study = dataclasses.replace(study, design=dataclasses.replace(study.design, jump_blend_s=jump_blend_s))
    label = "adaptive/pid"
    problem = problem_for(study, label, PID)
    assert problem.learning is not None
    model = registry.model_for(study, label)
    ctrl = registry.build(study, label, {"designs": {label: PID}, "recommended": label})
    learnt = predict(problem, PID, model, study.simulation, ALPHAS, study.plant.J_rigid)
    known = predict(dataclasses.replace(problem, learning=None), PID, model, study.simulation, ALPHAS,
                    study.plant.J_rigid)
    for ref in ("sine", "square"):
        res = simulate(model, ctrl, np.array(ALPHAS), ref, study.simulation, noise=False)
        sim = study_metric(res.error, study.simulation)
        for i, a in enumerate(ALPHAS):
            rel = 0.04 if (jump_blend_s > 0 and ref == "square" and a == 1.0) else 0.03
            assert learnt[a][f"clean_{ref}"] == pytest.approx(sim[i], rel=rel), (ref, a)
        if ref == "sine":  # alpha_hat still converging after the start-up: known alpha misses it
            for i, a in enumerate(ALPHAS):
                assert known[a]["clean_sine"] < 0.7 * sim[i], a
        elif jump_blend_s > 0:  # learning again along the blended jump: known alpha misses it (18-27 %)
            for i, a in enumerate(ALPHAS):
                assert known[a]["clean_square"] < 0.85 * sim[i], a


def test_an_estimator_that_starts_at_the_true_alpha_leaves_no_torque_error(study):
    # the prior is the interval's midpoint: at alpha = 0 the feedforward is right from the start
    # and stays right while the hub follows the trajectory (the estimator's residuals are its
    # own Euler step's, not alpha's); at the interval's end it is not
    ekf = ekf_params(study)
    err = learning_torque(ekf, study.disturbance, (0.0, -1.0), ("sine", "square"), start_up(study), 6000)
    assert err.shape == (2, 2, 6000)
    assert np.max(np.abs(err[0])) < 1e-2 * np.max(np.abs(err[1]))
    # the square rests after its start-up: d(0; .) is the same for every alpha
    k = int(round(study.design.start_blend_s * study.simulation.sample_rate_hz))
    assert np.all(err[:, 1, k:] == 0.0)
