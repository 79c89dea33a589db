"""Throughput of the two ways to give SB3 N Capri envs: the native adapter and ``DummyVecEnv``.

``python -m capri_gym.bench.sb3_vec`` prints steps per second (agent features and zero actions
included, no learning) for :class:`~capri_gym.rl.CapriSB3VecEnv` and for SB3's
``DummyVecEnv`` over :class:`~capri_gym.rl.AgentEnv` single envs, each behind ``VecMonitor``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from capri_gym.env import ENV_ID
from capri_gym.rl.interface import AgentEnv, Residual
from capri_gym.rl.vec import CapriSB3VecEnv

__all__ = ["vec_env_throughput", "main"]


def _dummy(n: int, env_kwargs: dict, residual: Residual | None) -> VecEnv:
    return DummyVecEnv([lambda: AgentEnv(gym.make(ENV_ID, **env_kwargs).unwrapped, residual)] * n)


def vec_env_throughput(n_envs: Sequence[int] = (1, 8), steps: int = 2000,
                       residual: Residual | None = None) -> list[dict[str, float]]:
    """Env steps per second (lanes x steps / wall time) of both vector envs, per ``n_envs``."""
    env_kwargs = {"episode_length": 2.0}
    rows = []
    for n in n_envs:
        for name, make in (("native", lambda n=n: CapriSB3VecEnv(n, env_kwargs, residual)),
                           ("dummy", lambda n=n: _dummy(n, env_kwargs, residual))):
            env = VecMonitor(make())
            env.seed(0)
            env.reset()
            zeros = np.zeros((n, 2), dtype=np.float32)
            t0 = time.perf_counter()
            for _ in range(steps):
                env.step(zeros)
            rows.append({"vec_env": name, "n_envs": n, "steps_per_s": n * steps / (time.perf_counter() - t0)})
    return rows


def main() -> None:
    """Print the table (plain and residual on C4)."""
    for residual in (None, Residual.resolve("c4")):
        label = "plain" if residual is None else "residual c4"
        for row in vec_env_throughput(residual=residual):
            print(f"{label:>12} {row['vec_env']:>7} n_envs={row['n_envs']}: "
                  f"{row['steps_per_s']:8.0f} steps/s")


if __name__ == "__main__":  # pragma: no cover
    main()
