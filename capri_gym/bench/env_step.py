"""Step-time benchmark of the Capri env against Gymnasium's CartPole-v1 in the same process.

:func:`env_step_benchmark` returns the median time of one ``env.step`` (resets excluded) for
``capri_gym/CapriArm-v0`` and ``CartPole-v1``, both through ``gymnasium.make`` (with its
checker wrappers) and unwrapped, and the per-lane step time of the native vector env.
``python -m capri_gym.bench.env_step [steps] [lanes]`` prints the table.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from capri_gym.env import ENV_ID, register_envs

__all__ = ["env_step_benchmark", "format_benchmark"]


def _median_step_us(env: Any, actions: list[Any], seed: int = 0) -> float:
    """Median wall time (us) of ``env.step`` over ``actions``; resets are not timed."""
    env.reset(seed=seed)
    times = np.empty(len(actions))
    clock = time.perf_counter_ns
    for i, a in enumerate(actions):
        t0 = clock()
        out = env.step(a)
        times[i] = clock() - t0
        if out[2] is True or out[3] is True:
            env.reset()
    return float(np.median(times)) * 1e-3


def env_step_benchmark(steps: int = 20_000, lanes: int = 64, artefacts: str = "paper",
                       seed: int = 0) -> dict[str, Any]:
    """Median step times (us) of the Capri env and CartPole-v1, measured in this process.

    Parameters
    ----------
    steps
        Timed steps per env (after a warm-up that compiles and caches the kernels).
    lanes
        Lanes of the vector-env measurement.
    artefacts
        Artefact profile of the Capri env.
    seed
        Reset seed.

    Returns
    -------
    dict
        ``capri_make_us``, ``capri_unwrapped_us``, ``cartpole_make_us``,
        ``cartpole_unwrapped_us``, ``capri_vector_us`` (one step of all lanes),
        ``capri_vector_per_lane_us``, ``ratio_unwrapped`` (Capri / CartPole) and the settings.
    """
    register_envs()
    rng = np.random.default_rng(seed)
    capri = gym.make(ENV_ID, artefacts=artefacts)
    cartpole = gym.make("CartPole-v1")
    capri_actions = list(rng.uniform(-1, 1, (steps, 2)).astype(np.float32))
    cart_actions = [int(a) for a in rng.integers(0, 2, steps)]
    _median_step_us(capri, capri_actions[:200], seed)  # compile / load the cache
    out: dict[str, Any] = {
        "capri_make_us": _median_step_us(capri, capri_actions, seed),
        "capri_unwrapped_us": _median_step_us(capri.unwrapped, capri_actions, seed),
        "cartpole_make_us": _median_step_us(cartpole, cart_actions, seed),
        "cartpole_unwrapped_us": _median_step_us(cartpole.unwrapped, cart_actions, seed),
    }
    venv = gym.make_vec(ENV_ID, num_envs=lanes, vectorization_mode="vector_entry_point",
                        artefacts=artefacts)
    vec_actions = list(rng.uniform(-1, 1, (max(steps // 10, 100), lanes, 2)))
    out["capri_vector_us"] = _median_step_us(venv, vec_actions, seed)
    out["capri_vector_per_lane_us"] = out["capri_vector_us"] / lanes
    out["ratio_unwrapped"] = out["capri_unwrapped_us"] / out["cartpole_unwrapped_us"]
    out.update({"steps": steps, "lanes": lanes, "artefacts": artefacts})
    return out


def format_benchmark(result: dict[str, Any]) -> str:
    """One line per measurement."""
    return "\n".join([
        f"env.step median (us), {result['steps']} steps, artefacts={result['artefacts']}:",
        f"  CapriArm-v0  make {result['capri_make_us']:7.2f}   "
        f"unwrapped {result['capri_unwrapped_us']:7.2f}",
        f"  CartPole-v1  make {result['cartpole_make_us']:7.2f}   "
        f"unwrapped {result['cartpole_unwrapped_us']:7.2f}",
        f"  CapriArm / CartPole (unwrapped): {result['ratio_unwrapped']:.2f}",
        f"  CapriArm vector env, {result['lanes']} lanes: {result['capri_vector_us']:.1f} us per step, "
        f"{result['capri_vector_per_lane_us']:.2f} us per lane",
    ])


if __name__ == "__main__":  # python -m capri_gym.bench.env_step [steps] [lanes]
    import sys

    print(format_benchmark(env_step_benchmark(*[int(a) for a in sys.argv[1:3]])))
