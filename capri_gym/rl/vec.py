"""``CapriSB3VecEnv``: the native Capri vector env behind Stable-Baselines3's ``VecEnv`` API.

SB3 cannot take a Gymnasium ``VectorEnv``; its own ``DummyVecEnv`` steps N Python envs one
after the other. This adapter steps all N lanes of :class:`capri_gym.env.CapriArmVectorEnv`
in one compiled call and converts the two conventions:

* autoreset: the native env resets a finished lane on the *next* step; SB3 wants it reset in
  the same step, with the last observation in ``info["terminal_observation"]``. The adapter
  resets the finished lanes at once (``options={"reset_mask": ...}``), so lane i's sequence of
  run seeds is the one the native env would draw.
* infos: a list of per-lane dicts; ``TimeLimit.truncated`` marks truncations (SB3's
  replay buffers then bootstrap), ``metrics`` holds the section-5 metrics at an episode's end.

Observations and actions go through :class:`capri_gym.rl.interface.AgentInterface` (features,
residual controller), the same code as the single-env :class:`~capri_gym.rl.AgentEnv`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from capri_gym.env import CapriArmVectorEnv
from capri_gym.rl.interface import AgentInterface, Residual, capped_reward

__all__ = ["CapriSB3VecEnv"]


class CapriSB3VecEnv(VecEnv):
    """N Capri lanes as one SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs
        Number of lanes.
    env_kwargs
        Keyword arguments of the env (``trajectory``, ``artefacts``, ``episode_length``, ...).
    residual
        The controller under a residual agent, or ``None``.
    cost_cap
        Cap of each tracking term of the reward (:func:`~capri_gym.rl.interface.capped_reward`),
        or ``None`` for the env's reward.
    raw
        The agent sees the env's observation unchanged (no feature scaling; an ablation).
    """

    def __init__(self, num_envs: int, env_kwargs: Mapping[str, Any] | None = None,
                 residual: Residual | None = None, cost_cap: float | None = None, raw: bool = False):
        self.cost_cap = cost_cap
        self.venv = CapriArmVectorEnv(num_envs, **dict(env_kwargs or {}))
        self.interface = AgentInterface(self.venv, residual, raw)
        self._actions: np.ndarray | None = None
        super().__init__(num_envs, self.interface.observation_space, self.interface.action_space)

    # ---- VecEnv API ---------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every lane with the seeds of :meth:`seed` (then lanes draw their own)."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self.interface.observe(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the agent's actions (N, 2)."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every lane; reset the finished ones at once (SB3 convention)."""
        u = self.interface.command(self._actions)
        obs, rewards, terminated, truncated, infos = self.venv.step(u)
        if self.cost_cap is not None:
            rewards = capped_reward(infos, self.cost_cap)
        feats = self.interface.observe(obs)
        dones = terminated | truncated
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            out[i] = {"terminal_observation": feats[i], "TimeLimit.truncated": bool(truncated[i]),
                      "reason": infos["reason"][i], "t_end": float(infos["t_end"][i])}
            if "metrics" in infos:
                out[i]["metrics"] = {k: v[i].item() for k, v in infos["metrics"].items()
                                     if not k.startswith("_")}
        if dones.any():
            obs, _ = self.venv.reset(options={"reset_mask": dones})
            feats = self.interface.observe(obs)
        return feats, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The native vector env's attribute, once per lane."""
        value = getattr(self.venv, attr_name, None)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the lanes share one configuration."""
        raise AttributeError(f"CapriSB3VecEnv does not set attributes ({attr_name!r})")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the native vector env (once, repeated per lane)."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No Gymnasium wrappers inside: always False."""
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices) if isinstance(indices, Sequence) else indices
