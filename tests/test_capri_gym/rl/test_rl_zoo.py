"""Hyper-parameters as data (configs/rl/hyperparams/<algo>.yml, the RL Zoo's layout), read by
``capri rl train`` (no SB3 needed: the config is built, not trained)."""

from __future__ import annotations

import argparse

import pytest
import yaml

from capri_gym.cli import UsageError
from capri_gym.commands import rl
from capri_gym.rl.zoo import hyperparams_dir, policy_kwargs, to_rl_options, zoo_entry


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    rl.add_arguments(parser)
    return parser.parse_args(["train", *argv])


def test_the_ideal_rung_entry_is_the_published_command():
    """The Zoo entry gives the config the README's PPO command gave by hand."""
    by_file = rl.train_config(_args("--algo", "ppo", "--variant", "CapriArm-Ideal-v0"))
    by_hand = rl.train_config(_args("--algo", "ppo", "--variant", "CapriArm-Ideal-v0", "--hyperparams",
                                    "none", "--timesteps", "20000000", "--n-envs", "32",
                                    "--hyper", "n_steps=64",
                                    "--hyper", "log_std_init=-1", "--hyper", "max_grad_norm=1e9",
                                    "--hyper", "target_kl=0.02"))
    assert by_file.to_dict()["resolved_hyperparams"] == by_hand.to_dict()["resolved_hyperparams"]
    assert (by_file.timesteps, by_file.n_envs, by_file.net_arch) == (20_000_000, 32, (64, 64))
    assert (by_hand.timesteps, by_hand.n_envs) == (by_file.timesteps, by_file.n_envs)


def test_the_command_line_wins_over_the_file():
    config = rl.train_config(_args("--algo", "ppo", "--variant", "CapriArm-Ideal-v0", "--timesteps", "5000",
                                   "--n-envs", "4", "--net", "32,32", "--hyper", "n_steps=128"))
    assert (config.timesteps, config.n_envs, config.net_arch) == (5000, 4, (32, 32))
    assert config.hyperparams["n_steps"] == 128 and config.hyperparams["target_kl"] == 0.02


def test_an_env_without_an_entry_keeps_the_defaults():
    config = rl.train_config(_args("--algo", "td3", "--variant", "CapriArm-Rig-v0"))
    assert config.timesteps == 20_000 and config.hyperparams == {}
    assert zoo_entry("td3", "CapriArm-Rig-v0") is None and zoo_entry("a2c", "CapriArm-v0") is None


def test_every_committed_entry_is_valid_zoo_and_readable():
    for path in sorted(hyperparams_dir().glob("*.yml")):
        for env_id, entry in yaml.safe_load(path.read_text()).items():
            assert env_id.startswith("capri_gym/CapriArm-") and entry["policy"] == "MlpPolicy"
            assert isinstance(entry["policy_kwargs"], str)  # the Zoo's own form: a python dict(...) string
            options = to_rl_options(entry, f"{path.name}: {env_id}")
            assert options["timesteps"] == int(float(entry["n_timesteps"]))


def test_the_noisy_rungs_share_the_ideal_recipe_by_yaml_merge():
    ideal, rig = zoo_entry("ppo", "CapriArm-Ideal-v0"), zoo_entry("ppo", "CapriArm-Rig-v0")
    assert {k: v for k, v in rig.items() if k != "n_timesteps"} == {
        k: v for k, v in ideal.items() if k != "n_timesteps"}
    assert int(float(rig["n_timesteps"])) == 1_000_000


def test_bad_entries_are_named(tmp_path):
    with pytest.raises(ValueError, match="policy_kwargs"):
        policy_kwargs("__import__('os').system('true')")
    with pytest.raises(ValueError, match="allowed: MlpPolicy"):
        to_rl_options({"policy": "CnnPolicy"}, "x")
    with pytest.raises(ValueError, match="normalize"):
        to_rl_options({"normalize": True}, "x")
    with pytest.raises(UsageError, match="no entry for CapriArm-Rig-v0"):
        rl.train_config(_args("--algo", "ppo", "--variant", "CapriArm-Rig-v0",
                              "--hyperparams", str(tmp_path)))
