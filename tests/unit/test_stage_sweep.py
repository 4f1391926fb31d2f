"""The sweep stage's small-deflection flag: a row's largest tip deflection against 0.1 L of its link."""

from __future__ import annotations

import pandas as pd

from design.params import PlantParams, Study
from verify.pipeline.stages.sweep import _leaves_range
from verify.study.metrics import SMALL_DEFLECTION_FRACTION


def test_rows_are_flagged_against_their_own_links_length():
    study = Study(plant=PlantParams(L=1.2))
    limit = SMALL_DEFLECTION_FRACTION * 1.2  # 0.12 m on this link (every reading uses plant.L)
    df = pd.DataFrame({"reading": ["paper", "corrected", "optimised", "optimised"],
                       "controller": ["hinf", "smc", "hybrid", "smc"],
                       "max_abs_tip_m": [0.9 * limit, 1.1 * limit, float("nan"), 0.5 * limit]})
    flags = _leaves_range(study, df)
    assert flags.iloc[0] == False and flags.iloc[1] == True and flags.iloc[3] == False  # noqa: E712
    assert pd.isna(flags.iloc[2])  # a row whose every run diverged has no tip to judge
