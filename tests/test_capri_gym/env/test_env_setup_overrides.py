"""The env's ``scenario_overrides`` (``capri rl train --set``): dotted Scenario fields."""

from __future__ import annotations

import gymnasium
import pytest

import capri_gym  # noqa: F401  (registers the envs)
from capri_gym.rl.config import RLConfig


def test_scenario_overrides_set_the_envs_scenario_last():
    env = gymnasium.make("capri_gym/CapriArm-v0", artefacts="ideal",
                         scenario_overrides={"plant.k": 20.0, "artefacts.dac.bits": 10})
    s = env.unwrapped.setup.scenario
    assert s.plant.k == 20.0 and s.belief_params.k == 20.0 and s.artefacts.dac.bits == 10
    env.close()
    with pytest.raises(ValueError, match="unknown scenario field 'plant.kk'"):
        gymnasium.make("capri_gym/CapriArm-v0", scenario_overrides={"plant.kk": 1.0})


def test_an_rl_config_carries_its_set_into_every_env_it_makes():
    config = RLConfig(algo="ppo", scenario={"plant.k": 20.0})
    assert config.env_kwargs()["scenario_overrides"] == {"plant.k": 20.0}
    assert RLConfig.from_dict(config.to_dict()).scenario == {"plant.k": 20.0}
    ideal = RLConfig(algo="ppo", variant="CapriArm-Ideal-v0", cost_cap=None, scenario={"plant.k": 20.0})
    assert ideal.env_kwargs()["scenario_overrides"] == {"plant.k": 20.0}
    assert "scenario_overrides" not in RLConfig(algo="ppo").env_kwargs()
    with pytest.raises(ValueError, match="PlantParams.k must be > 0"):
        RLConfig(algo="ppo", scenario={"plant.k": -1.0})
