"""How an agent drives a Capri env: features in, actions (plain or residual) out.

:class:`AgentInterface` is written once for N lanes and serves the single-env wrapper
:class:`AgentEnv` (N = 1), the SB3 vector adapter (:mod:`capri_gym.rl.vec`) and the
evaluation of saved agents. A residual agent's action a in [-1, 1]^2 is added, times
``scale``, to the command of a classical controller computed exactly as
:class:`capri_gym.ControllerPolicy` computes it (it *is* a bound ControllerPolicy), so a zero
residual reproduces the controller bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from capri_gym.controllers import get_controller
from capri_gym.env import ControllerPolicy
from capri_gym.rl.features import FEATURE_BOUND, agent_features, n_features

__all__ = ["Residual", "AgentInterface", "AgentEnv", "capped_reward"]


def capped_reward(info: Any, cap: float) -> Any:
    """The env's reward with each tracking term capped at ``cap`` per step (training only).

    ``info`` holds the reward terms (``reward_e11``, ``reward_e12``, ``reward_input``,
    ``reward_termination``; scalars of a single env or arrays of the vector env). Uncapped, an
    error of several rad costs up to 8000 per step, far more than the one-off divergence
    penalty (1e4): an agent then learns to diverge as early as it can. With ``cap`` = 2.5 (a
    0.5 rad error) and the default penalty, diverging never costs less than staying for the
    rest of a 2 s training episode (2 x 2.5 x 2000 = 1e4).
    """
    return (np.maximum(info["reward_e11"], -cap) + np.maximum(info["reward_e12"], -cap)
            + info["reward_input"] + info["reward_termination"])


@dataclass(frozen=True)
class Residual:
    """A classical controller under a residual agent.

    Attributes
    ----------
    controller
        Registry name (``pd``, ``sli``, ``spb``, ``c1`` ... ``c4``).
    gains
        Named gains in table units (frozen: the same on every trajectory), see
        :meth:`Residual.resolve` to get them from ``"paper"``, ``"paper:N"`` or a file.
    scale
        Action units per unit of agent action: the correction is ``scale * a`` (2.4 A).
    """

    controller: str
    gains: Mapping[str, float] = field(default_factory=dict)
    scale: float = 0.1

    def __post_init__(self) -> None:
        if not (isinstance(self.scale, (int, float)) and 0.0 < self.scale <= 2.0):
            raise ValueError(f"residual scale must be in (0, 2] (units of 2.4 A), got {self.scale!r}")

    @classmethod
    def resolve(cls, controller: str, gains: Any = "paper", traj: int = 1, scale: float = 0.1) -> Residual:
        """Freeze ``gains`` (``"paper"`` = trajectory ``traj``'s column, ``"paper:N"``, a file)."""
        ctrl = get_controller(controller)
        vector = ctrl.gains(gains, traj, check_bounds=False)
        return cls(ctrl.name, dict(zip(ctrl.spec.names, map(float, vector))), float(scale))

    def to_dict(self) -> dict[str, Any]:
        """JSON form (for the run's config)."""
        return {"controller": self.controller, "gains": dict(self.gains), "scale": self.scale}


class AgentInterface:
    """Features of the raw observations and env actions of agent actions, for N lanes.

    Parameters
    ----------
    env
        A Capri env, single or vector (wrappers allowed).
    residual
        The controller under a residual agent, or ``None`` for a plain agent.
    raw
        Give the agent the env's observation unchanged (an ablation of the scaling).

    Notes
    -----
    Call order: :meth:`observe` after every reset and step (it computes the controller's
    command at the new sample), then :meth:`command` with the agent's actions.
    """

    def __init__(self, env: Any, residual: Residual | None = None, raw: bool = False):
        self.residual, self.raw = residual, raw
        self.policy = (ControllerPolicy(residual.controller, dict(residual.gains), env=env)
                       if residual is not None else None)
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        self.scaled = base.task.obs_scaling == "fixed"  # the env gives the features itself
        if raw:  # an ablation: the env's observation as it is
            if residual is not None:
                raise ValueError("raw observations are for plain agents only (residual given)")
            self.observation_space = base.single_observation_space if hasattr(
                base, "single_observation_space") else base.observation_space
        else:
            nf = n_features(residual is not None)
            self.observation_space = gym.spaces.Box(-FEATURE_BOUND, FEATURE_BOUND, (nf,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._base: np.ndarray | None = None

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """(N, F) features of the env's observations; stores the controller's command."""
        if self.raw:
            return np.asarray(obs, dtype=np.float32).copy()
        if self.policy is not None:
            self._base = self.policy.predict(obs)[0]
        return agent_features(obs, self._base, self.scaled)

    def command(self, actions: np.ndarray) -> np.ndarray:
        """(N, 2) float64 env actions for agent actions (N, 2) (units of 2.4 A)."""
        a = np.asarray(actions, dtype=np.float64)
        if self.residual is None:
            return a.copy()
        if self._base is None:
            raise RuntimeError("observe() must be called after reset before command()")
        return self._base + self.residual.scale * np.clip(a, -1.0, 1.0)


class AgentEnv(gym.Wrapper):
    """A single Capri env as an agent sees it: features and (residual) actions.

    Parameters
    ----------
    env
        A :class:`capri_gym.env.CapriArmEnv` (e.g. from ``gymnasium.make``).
    residual
        The controller under a residual agent, or ``None``.
    cost_cap
        Cap of each tracking term of the reward per step (:func:`capped_reward`), or ``None``
        for the env's reward.

    Termination, truncation and ``info`` (with ``info["metrics"]`` at the end) are the env's
    own; ``info["action_env"]`` is the command the env received.
    """

    def __init__(self, env: gym.Env, residual: Residual | None = None, cost_cap: float | None = None):
        super().__init__(env)
        self.cost_cap = cost_cap
        self.interface = AgentInterface(env, residual)
        self.observation_space = self.interface.observation_space
        self.action_space = self.interface.action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env; the features of its first observation."""
        obs, info = self.env.reset(seed=seed, options=options)
        return self.interface.observe(obs[None])[0], info

    def step(self, action: Any):
        """One control period under the agent's action."""
        u = self.interface.command(np.asarray(action)[None])[0]
        obs, reward, terminated, truncated, info = self.env.step(u)
        info["action_env"] = u
        if self.cost_cap is not None:
            reward = float(capped_reward(info, self.cost_cap))
        return self.interface.observe(obs[None])[0], reward, terminated, truncated, info
