"""Evaluation of agents and classical controllers on the same 20 s episodes and metrics.

Every policy, SB3 agent or :class:`capri_gym.ControllerPolicy`, runs through the native vector
env (:class:`capri_gym.env.CapriArmVectorEnv`), one lane per noise seed, for the paper's
20 s; the metrics are the env's episode-end ``info["metrics"]`` (from
:func:`capri_gym.metrics.compute_metrics`: err1, err2, Ic RMS/peak, chattering, saturation
fraction, failed). A policy is given as a factory ``make_act(venv) -> act`` where ``act``
maps raw observations (N, 18) to env actions (N, 2), so that it can bind to the lanes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from capri_gym.env import CapriArmVectorEnv, ControllerPolicy
from capri_gym.metrics import METRIC_NAMES
from capri_gym.rl.config import EVAL_EPISODE_S
from capri_gym.rl.interface import AgentInterface, Residual

__all__ = ["ActFactory", "episode_metrics", "summarise", "transfer", "agent_act", "controller_act",
           "deterministic_actions", "SUMMARY_KEYS"]

ActFactory = Callable[[CapriArmVectorEnv], Callable[[np.ndarray], np.ndarray]]
SUMMARY_KEYS = ("err1", "err2", "err2_meas", "ic_rms1", "ic_rms2", "ic_peak1", "ic_peak2",
                "chattering1", "chattering2", "sat_frac1", "sat_frac2", "return")


def episode_metrics(make_act: ActFactory, traj: Any, seeds: Sequence[int],
                    env_kwargs: Mapping[str, Any] | None = None,
                    episode_length: float = EVAL_EPISODE_S) -> list[dict[str, Any]]:
    """One episode per seed (lanes stepped together): the metrics of each episode.

    Parameters
    ----------
    make_act
        Policy factory (see the module docstring).
    traj
        Trajectory (1, 2, 3 or a user definition).
    seeds
        Run seeds, one lane each.
    env_kwargs
        Other env arguments (``artefacts``, ``reward_weights``).
    episode_length
        Seconds (default the paper's 20 s; the metrics window is 10-20 s, or the second half
        of a shorter episode).

    Returns
    -------
    list of dict
        Per seed: every metric of ``METRIC_NAMES``, ``return`` (sum of rewards), ``reason``,
        ``seed`` and ``violation_frac`` (fraction of the steps with a constraint violation,
        ``info["cost"] > 0``).
    """
    kwargs = {**dict(env_kwargs or {}), "trajectory": traj, "episode_length": episode_length}
    venv = CapriArmVectorEnv(len(seeds), **kwargs)
    act = make_act(venv)
    obs, _ = venv.reset(seed=[int(s) for s in seeds])
    n = len(seeds)
    ret, done = np.zeros(n), np.zeros(n, dtype=bool)
    steps, violated = np.zeros(n), np.zeros(n)
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    while not done.all():
        obs, reward, terminated, truncated, infos = venv.step(act(obs))
        ret += np.where(done, 0.0, reward)
        steps += ~done
        violated += ~done & (infos["cost"] > 0.0)
        ended = (terminated | truncated) & ~done
        for i in np.flatnonzero(ended):
            m = {k: infos["metrics"][k][i].item() for k in METRIC_NAMES}
            out[i] = {**m, "return": float(ret[i]), "reason": infos["reason"][i], "seed": int(seeds[i]),
                      "violation_frac": float(violated[i] / steps[i])}
        done |= ended
    return out


def summarise(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over the seeds that did not fail (``None`` if all failed), failures counted."""
    ok = [r for r in runs if not r["failed"]]
    summary: dict[str, Any] = {"n": len(runs), "failed": len(runs) - len(ok)}
    for key in SUMMARY_KEYS:
        summary[key] = float(np.mean([r[key] for r in ok])) if ok else None
    return summary


def transfer(make_act: ActFactory, trajs: Sequence[Any], seeds: Sequence[int],
             env_kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The transfer matrix of a policy: per trajectory, the per-seed runs and their summary."""
    out: dict[str, Any] = {}
    for traj in trajs:
        runs = episode_metrics(make_act, traj, seeds, env_kwargs)
        out[str(traj)] = {"summary": summarise(runs), "runs": runs}
    return out


def deterministic_actions(model: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``model.predict(features, deterministic=True)[0]`` for (N, F) float32 features, faster.

    The same computation as SB3's ``predict`` (the policy's ``_predict``, then
    ``unscale_action`` for squashed policies or the clip to the action space) without its
    per-call checks and conversions.
    """
    import torch

    policy = model.policy
    low, high = policy.action_space.low, policy.action_space.high

    def act(features: np.ndarray) -> np.ndarray:
        policy.set_training_mode(False)
        with torch.no_grad():
            a = policy._predict(torch.as_tensor(features), deterministic=True).numpy()
        return policy.unscale_action(a) if policy.squash_output else np.clip(a, low, high)
    return act


def agent_act(model: Any, residual: Residual | None, raw: bool = False) -> ActFactory:
    """Factory for an SB3 model (deterministic actions) under its feature/residual interface."""
    actions = deterministic_actions(model)

    def make(venv: CapriArmVectorEnv) -> Callable[[np.ndarray], np.ndarray]:
        interface = AgentInterface(venv, residual, raw)
        return lambda obs: interface.command(actions(interface.observe(obs)))
    return make


def controller_act(controller: str, gains: Any = "paper") -> ActFactory:
    """Factory for a classical controller (``"paper"``: the column of each trajectory)."""
    def make(venv: CapriArmVectorEnv) -> Callable[[np.ndarray], np.ndarray]:
        policy = ControllerPolicy(controller, gains, env=venv)
        return lambda obs: policy.predict(obs)[0]
    return make
