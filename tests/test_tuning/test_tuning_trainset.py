"""Transfer-study objective: aggregation on known numbers, common random numbers, parsing."""

from __future__ import annotations

import numpy as np
import pytest

from capri_gym.model.params import PlantParams
from tuning.aggregation import aggregate, normalise
from tuning.objective import ObjectiveConfig
from tuning.trainset import (
    RobustConfig,
    SetObjective,
    TrainCell,
    parse_constraint,
    parse_objectives,
    resolve_train,
    train_label,
)


def test_aggregate_known_numbers() -> None:
    v = np.array([[1.0, 2.0, 3.0, 10.0], [4.0, 4.0, 4.0, 4.0]])
    np.testing.assert_allclose(aggregate(v, "mean"), [4.0, 4.0])
    np.testing.assert_allclose(aggregate(v, "max"), [10.0, 4.0])
    np.testing.assert_allclose(aggregate(v, "worst"), [10.0, 4.0])
    np.testing.assert_allclose(aggregate(v, "cvar", 0.25), [10.0, 4.0])  # worst 1 of 4
    np.testing.assert_allclose(aggregate(v, "cvar", 0.5), [6.5, 4.0])  # worst 2 of 4
    np.testing.assert_allclose(aggregate(v, "cvar", 0.3), [6.5, 4.0])  # ceil(1.2) = 2
    np.testing.assert_allclose(aggregate(v, "cvar", 1.0), [4.0, 4.0])  # = mean
    np.testing.assert_allclose(aggregate(np.full((1, 10), 2.0), "cvar", 0.1), [2.0])  # 0.1 x 10 = 1 lane
    np.testing.assert_allclose(aggregate(v.T, "max", axis=0), [10.0, 4.0])
    np.testing.assert_allclose(normalise([[2.0, 30.0]], [1.0, 10.0]), [[2.0, 3.0]])
    with pytest.raises(ValueError, match="allowed: mean, max"):
        aggregate(v, "median")
    with pytest.raises(ValueError, match=r"alpha=0 is not allowed: must be in \(0, 1\]"):
        aggregate(v, "cvar", 0)
    with pytest.raises(ValueError, match="must be finite and > 0"):
        normalise([[1.0]], [0.0])


class Recorder:
    """A fake lane evaluator: err2 = scale x (sum of gains) + seed, every lane completes."""

    def __init__(self, scale: float, log: list) -> None:
        self.scale, self.log = scale, log

    def __call__(self, gains: np.ndarray, seeds: np.ndarray) -> dict[str, np.ndarray]:
        self.log.append((self.scale, gains.copy(), seeds.copy()))
        m = len(seeds)
        err2 = self.scale * gains.sum(axis=1) + seeds
        zeros = np.zeros(m)
        return {"err1": zeros, "err2": err2, "ic_rms1": gains[:, 0], "ic_rms2": zeros,
                "chattering1": zeros, "chattering2": zeros + 0.5, "hf_rms2": zeros, "ic_peak2": zeros,
                "sat_frac1": zeros, "sat_frac2": zeros + 0.02, "diverged": np.zeros(m, bool),
                "failed": np.zeros(m, bool), "t_end": np.full(m, 20.0)}


def _objective(log: list, **kw) -> SetObjective:
    cfg = ObjectiveConfig(err1=0.0, err2=1.0, input=0.0, chattering=0.0, saturation=0.0)
    cells = (TrainCell("traj1", 0, Recorder(1.0, log)), TrainCell("traj1", 1, Recorder(2.0, log)),
             TrainCell("traj2", 0, Recorder(10.0, log)), TrainCell("traj2", 1, Recorder(30.0, log)))
    return SetObjective(cells, (0, 1), 20.0, cfg, **kw)


def test_set_objective_aggregates_draws_then_normalised_trajectories() -> None:
    log: list = []
    obj = _objective(log, over_draws="max", over_trajectories="mean")
    gains = np.array([[1.0, 0.0], [2.0, 1.0]])  # gain sums 1 and 3
    # lane err2 = scale x sum + seed, mean over seeds 0, 1 adds 0.5; max over the two draws
    # traj1: max(1 s, 2 s) + 0.5; traj2: max(10 s, 30 s) + 0.5
    res = obj(gains)
    np.testing.assert_allclose(res.costs, [(2.5 + 30.5) / 2, (6.5 + 90.5) / 2])
    paper = np.array([0.5, 0.5])  # sum 1 -> traj1 2.5, traj2 30.5
    norm = obj.with_normaliser(paper)
    assert norm.normaliser["cost"] == (2.5, 30.5)
    res = norm(gains)
    np.testing.assert_allclose(res.costs, [1.0, (6.5 / 2.5 + 90.5 / 30.5) / 2])
    assert res.criteria[1]["per_trajectory"]["cost"] == {"traj1": 6.5, "traj2": 90.5}
    assert res.criteria[0]["n_lanes"] == 8 and res.criteria[0]["n_failed"] == 0
    cvar = dataclasses_replace(norm, over_trajectories="cvar", alpha_trajectories=0.5)
    np.testing.assert_allclose(cvar(gains).costs, [1.0, 90.5 / 30.5])


def dataclasses_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_every_trial_sees_the_same_cells_and_seeds() -> None:
    log: list = []
    obj = _objective(log)
    obj(np.array([[1.0, 0.0], [2.0, 1.0]]))
    first = [(scale, seeds.tolist()) for scale, _, seeds in log]
    log.clear()
    obj(np.array([[5.0, 5.0]]))
    assert [(scale, seeds.tolist()[:2]) for scale, _, seeds in log] == [(s, q[:2]) for s, q in first]
    assert first[0][1] == [0, 1, 0, 1]  # trial-major, the same seeds for each trial
    cfg = RobustConfig(draws=3, seed=5)
    nominal = PlantParams.default()
    a, b = cfg.plants(nominal), RobustConfig(draws=3, seed=5).plants(nominal)
    assert [p.k for p in a] == [p.k for p in b] and len({p.k for p in a}) == 3
    assert all(abs(p.k / nominal.k - 1) <= 0.1 for p in a)
    assert a[0].l1 == nominal.l1  # lengths are not drawn by default
    held = cfg.plants(nominal, 3, held_out=True)
    assert not {p.k for p in held} & {p.k for p in a}


def test_multi_objective_values_and_constraints() -> None:
    log: list = []
    obj = _objective(log, metrics=("tracking", "effort", "chattering"),
                     constraints=(parse_constraint("saturation<=0.01"),))
    res = obj(np.array([[1.0, 0.0]]))
    assert res.costs.shape == (1, 3)
    # tracking: traj1 mean(1.5, 2.5) = 2, traj2 mean(10.5, 30.5) = 20.5 -> 11.25; effort = g0
    np.testing.assert_allclose(res.costs[0], [11.25, 1.0, 0.5])
    np.testing.assert_allclose(res.criteria[0]["constraints"], [0.01])  # 0.02 - 0.01 > 0: infeasible


def test_parsing_and_labels(tmp_path) -> None:
    assert parse_objectives("tracking, effort") == ("tracking", "effort")
    for bad in ("tracking", "tracking,tracking", "tracking,speed"):
        with pytest.raises(ValueError, match="allowed: two or more distinct"):
            parse_objectives(bad)
    assert parse_constraint("saturation <= 0.01").bound == 0.01
    with pytest.raises(ValueError, match="allowed: METRIC<=VALUE"):
        parse_constraint("saturation>0.01")
    assert train_label([1]) == "traj1" and train_label([1, 2]) == "train-1+2"
    assert train_label(["family:sines"]) == "train-family-sines"
    items = resolve_train([1, "family:sines"], 2, 0, 6.0)
    assert [i.label for i in items] == ["traj1", "sines-s0-m0", "sines-s0-m1"]
    with pytest.raises(ValueError, match="repeat one"):
        resolve_train([1, 1], 2, 0, 6.0)
    with pytest.raises(ValueError, match=r"robust.errors.k=1.5 is not allowed"):
        RobustConfig(errors={"k": 1.5})
    with pytest.raises(ValueError, match=r"unknown plant parameter\(s\) in robust.errors \['kk'\]"):
        RobustConfig(errors={"kk": 0.1})
