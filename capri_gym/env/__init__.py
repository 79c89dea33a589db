"""Gymnasium front ends of the Capri core: the env, its native vector env, ControllerPolicy.

This package is the only place that imports gymnasium. :func:`register_envs` registers
``capri_gym/CapriArm-v0`` (called on ``import capri_gym``).
"""

from __future__ import annotations

from capri_gym.env.capri_env import CapriArmEnv
from capri_gym.env.layout import NOBS, OBS_FIELDS, OBS_NAMES, RewardWeights
from capri_gym.env.policy import ControllerPolicy
from capri_gym.env.vector import CapriArmVectorEnv

__all__ = [
    "CapriArmEnv", "CapriArmVectorEnv", "ControllerPolicy", "OBS_FIELDS", "OBS_NAMES", "NOBS",
    "RewardWeights", "register_envs", "ENV_ID",
]

ENV_ID = "capri_gym/CapriArm-v0"


def register_envs() -> None:
    """Register ``capri_gym/CapriArm-v0`` with Gymnasium (idempotent)."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="capri_gym.env.capri_env:CapriArmEnv",
        vector_entry_point="capri_gym.env.vector:CapriArmVectorEnv",
    )
