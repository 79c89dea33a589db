"""The registered env variants: a difficulty ladder, each with its episode limit and threshold.

=========================  ======================================================================
``CapriArm-Ideal-v0``      exact sensors and actuator (``ideal``), trajectory 1, 2 s episodes,
                           action repeat 5 (the agent acts every 5 ms), capped cost, scaled
                           observation: the first rung, where plain PPO learns
``CapriArm-Rig-v0``        the rig's sensor and actuator artefacts (``paper``), otherwise as Ideal
``CapriArm-Random-v0``     the rig's artefacts, a reference drawn per reset (``family:sines``, inside
                           the envelope of trajectories 1-3), a plant drawn per reset
                           (``mismatch``: J22, k, m2, I2 within +-10 %) and a random initial state
``CapriArm-Transfer-v0``   as Rig (train on trajectory 1); scored on trajectories 2 and 3
``CapriArm-v0``            the env as first published: 20 s, one action per 1 ms period, raw
                           observation, the paper's uncapped cost (kept for its users)
=========================  ======================================================================

Every variant's keyword arguments can be overridden in ``gymnasium.make(id, **kwargs)``
(e.g. ``episode_length=20.0`` to evaluate on the paper's 20 s). ``reward_threshold`` is the
return of PD with the paper's gains run through the same env (seed 0, the agent's action
period): a policy above it tracks better than PD.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Variant", "VARIANTS", "RL_DEFAULTS", "variant", "register_variants", "ENTRY_POINT",
           "VECTOR_ENTRY_POINT"]

ENTRY_POINT = "capri_gym.env.capri_env:CapriArmEnv"
VECTOR_ENTRY_POINT = "capri_gym.env.vector:CapriArmVectorEnv"

RL_DEFAULTS: dict[str, Any] = {
    "trajectory": 1, "episode_length": 2.0, "action_repeat": 5, "cost_cap": 10.0,
    "obs_scaling": "fixed", "reward_weights": {"termination": 100.0},
}
"""The RL-ready defaults shared by the ladder: capped cost (10 per period and joint, an error
of 1 rad), divergence penalty 100 + n_periods x max period cost, 5 ms actions, scaled
observation, 2 s episodes (about three periods of trajectory 1 after its ramp)."""


@dataclass(frozen=True)
class Variant:
    """One registered env id.

    Attributes
    ----------
    id
        The Gymnasium id (``capri_gym/<name>``).
    kwargs
        The env's keyword arguments of this variant.
    reward_threshold
        The return of PD with the paper's gains on this variant (seed 0).
    eval_trajectories
        The trajectories a score of this variant evaluates on.
    """

    id: str
    kwargs: Mapping[str, Any]
    reward_threshold: float | None
    eval_trajectories: tuple[Any, ...] = (1, 2, 3)
    summary: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def max_episode_steps(self) -> int:
        """Agent steps of an episode: ceil(episode_length / (control_period x action_repeat))."""
        kw = self.kwargs
        periods = round(kw.get("episode_length", 20.0) / kw.get("control_period", 1e-3))
        return math.ceil(periods / kw.get("action_repeat", 1))


def _v(name: str, threshold: float | None, summary: str, evals: tuple[Any, ...] = (1, 2, 3),
       **kwargs: Any) -> Variant:
    return Variant(f"capri_gym/{name}", kwargs, threshold, evals, summary)


VARIANTS: dict[str, Variant] = {v.id: v for v in (
    _v("CapriArm-Ideal-v0", -75.67837860663025, "exact sensors, trajectory 1, 2 s, 5 ms actions",
       artefacts="ideal", **RL_DEFAULTS),
    _v("CapriArm-Rig-v0", -98.09436071029708, "the rig's sensor and actuator artefacts",
       artefacts="paper", **RL_DEFAULTS),
    _v("CapriArm-Random-v0", -7.8448191741296185, "rig artefacts, plant and initial state drawn per reset",
       **{**RL_DEFAULTS, "trajectory": "family:sines"},
       artefacts={"base": "paper", "mismatch": {"spread": 0.1}}, x0_spread=(0.05, 0.0)),
    _v("CapriArm-Transfer-v0", -98.09436071029708, "train on trajectory 1, scored on 2 and 3", (2, 3),
       artefacts="paper", **RL_DEFAULTS),
    _v("CapriArm-v0", None, "as first published: 20 s, 1 ms actions, raw observation, uncapped cost"),
)}
"""The ladder, easiest first (``reward_threshold`` None: the uncapped v0 has no meaningful one)."""


def variant(env_id: str) -> Variant:
    """The variant of ``env_id`` (with or without the ``capri_gym/`` namespace)."""
    key = env_id if env_id.startswith("capri_gym/") else f"capri_gym/{env_id}"
    if key not in VARIANTS:
        raise ValueError(f"unknown env variant {env_id!r}; allowed: {', '.join(VARIANTS)}")
    return VARIANTS[key]


def register_variants() -> None:
    """Register every variant with Gymnasium (idempotent; what ``import capri_gym`` calls)."""
    import gymnasium

    for v in VARIANTS.values():
        if v.id in gymnasium.registry:
            continue
        gymnasium.register(id=v.id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                           max_episode_steps=v.max_episode_steps, reward_threshold=v.reward_threshold,
                           kwargs=dict(v.kwargs))
