"""Gymnasium front ends of the Capri core: the env, its native vector env, ControllerPolicy.

The variants of :mod:`capri_gym.env.variants` (``capri_gym/CapriArm-Ideal-v0``, ...,
``capri_gym/CapriArm-v0``) are registered as soon as both capri_gym and gymnasium are imported
(:mod:`capri_gym.env.registration`, armed by ``import capri_gym``). The names below load
their modules on first use (PEP 562), so that importing :mod:`capri_gym.env.registration`
loads no gymnasium.
"""

from __future__ import annotations

import importlib
from typing import Any

from capri_gym.env.registration import ENV_ID, register_envs

_LAZY = {
    "CapriArmEnv": "capri_gym.env.capri_env",
    "CapriArmVectorEnv": "capri_gym.env.vector",
    "ControllerPolicy": "capri_gym.env.policy",
    "OBS_FIELDS": "capri_gym.env.layout",
    "OBS_NAMES": "capri_gym.env.layout",
    "NOBS": "capri_gym.env.layout",
    "RewardWeights": "capri_gym.env.layout",
    "VARIANTS": "capri_gym.env.variants",
}

__all__ = [
    "CapriArmEnv", "CapriArmVectorEnv", "ControllerPolicy", "OBS_FIELDS", "OBS_NAMES", "NOBS",
    "RewardWeights", "register_envs", "ENV_ID", "VARIANTS",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'capri_gym.env' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
