"""The best.json rule of transfer studies and the answer's verdicts, on known numbers."""

from __future__ import annotations

import optuna
import pytest
from optuna.distributions import FloatDistribution

from tuning.experiments.transfer_answer.report import sines_verdict
from tuning.tune_set import pareto_front, select_best


def _study(points, constraints=None, directions=2) -> optuna.Study:
    study = optuna.create_study(directions=["minimize"] * directions)
    for i, v in enumerate(points):
        crit = {} if constraints is None else {"constraints": [constraints[i]]}
        study.add_trial(optuna.trial.create_trial(
            params={"g": float(i)}, distributions={"g": FloatDistribution(0, 100)},
            values=list(v) if directions > 1 else None, value=None if directions > 1 else v,
            user_attrs={"criteria": crit}))
    return study


def test_pareto_front_keeps_the_non_dominated_points() -> None:
    study = _study([(1, 5), (2, 2), (3, 3), (5, 1), (2, 2.5)])
    front = pareto_front(study.trials)
    assert [t.number for t in front] == [0, 1, 3]


def test_best_rule_prefers_points_no_worse_than_the_paper_else_the_knee() -> None:
    study = _study([(1, 5), (2, 2), (3, 1.5), (5, 1)])
    best, rule = select_best(study.trials, [4.0, 2.0])  # no worse than 2 on the 2nd: 1, 2, 3 -> lowest 1st
    assert best.number == 1 and "no worse than the paper" in rule
    best, rule = select_best(study.trials, [4.0, 0.5])  # none has 2nd <= 0.5: knee = min over max ratio
    # ratios: (0.25, 10), (0.5, 4), (0.75, 3), (1.25, 2) -> max 10, 4, 3, 2 -> trial 3
    assert best.number == 3 and rule.startswith("knee")


def test_best_rule_with_constraints() -> None:
    study = _study([1.0, 2.0, 3.0], constraints=[0.5, -0.1, 0.0], directions=1)
    best, rule = select_best(study.trials, [10.0])
    assert best.number == 1 and "feasible" in rule
    study = _study([1.0, 2.0], constraints=[0.5, 0.2], directions=1)
    best, rule = select_best(study.trials, [10.0])
    assert best.number == 1 and "violation" in rule


def test_sines_verdict() -> None:
    def cells(p, s):
        return {"paper:1": {"objective": p}, "tuned:sines": {"objective": s}}

    ctrl = {"matrix": {"1": cells(10.0, 5.0), "2": cells(20.0, 21.0), "3": cells(30.0, 3.0)}}
    v = sines_verdict(ctrl)
    assert v["ratio"] == pytest.approx({"1": 0.5, "2": 1.05, "3": 0.1})
    assert not v["no_worse_everywhere"] and v["better_on_mean"]
    assert v["mean_sines"] == pytest.approx(29 / 3) and v["mean_paper"] == pytest.approx(20.0)
