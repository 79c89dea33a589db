"""Step-time benchmark of the Capri env against Gymnasium's CartPole-v1 in the same process.

:func:`env_step_benchmark` returns the median time of one ``env.step`` (resets excluded) for
``capri_gym/CapriArm-v0`` and ``CartPole-v1``, both through ``gymnasium.make`` (with its
checker wrappers) and unwrapped, the per-lane step time of the native vector env, and
(:func:`reset_benchmark`) the median ``env.reset`` and the mean step of a loop with resets of
CartPole, CapriArm-v0 and the ladder's Ideal and Rig variants, side by side.
``python -m capri_gym.bench.env_step [steps] [lanes]`` prints the table.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from capri_gym.env import ENV_ID, register_envs

__all__ = ["env_step_benchmark", "reset_benchmark", "format_benchmark", "LADDER_IDS"]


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


LADDER_IDS = ("capri_gym/CapriArm-Ideal-v0", "capri_gym/CapriArm-Rig-v0")
"""Variants whose resets and steps-with-resets are measured beside CapriArm-v0."""


def _median_reset_us(env: Any, n: int) -> float:
    """Median wall time (us) of a seedless ``env.reset()`` (a new episode, run seed drawn)."""
    env.reset(seed=0)
    times = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        env.reset()
        times[i] = clock() - t0
    return float(np.median(times)) * 1e-3


def _step_with_resets_us(env: Any, actions: list[Any], seed: int = 0) -> tuple[float, int]:
    """Mean wall time (us) per step of a loop that resets after every episode end, resets
    included (an RL rollout early in training), and the number of resets."""
    env.reset(seed=seed)
    resets = 0
    t0 = time.perf_counter_ns()
    for a in actions:
        out = env.step(a)
        if out[2] or out[3]:
            env.reset()
            resets += 1
    return (time.perf_counter_ns() - t0) * 1e-3 / len(actions), resets


def reset_benchmark(steps: int = 20_000, resets: int = 2_000, seed: int = 0) -> dict[str, Any]:
    """env.reset and env.step with resets of CartPole-v1 and the Capri variants, side by side.

    Each env is measured through ``gymnasium.make`` (checker wrappers included). Steps with
    resets: ``steps`` uniform random actions in the action space (CartPole: random pushes,
    episodes of about 20 steps; Capri: currents up to 2.4 A, which diverge the arm within
    0.5-1 s), the resets after each end counted in the time; the ratio is against
    CartPole's same loop.

    Returns
    -------
    dict
        ``reset_us`` and ``step_with_resets_us`` per env id, the resets run, and the ratios
        ``reset_vs_cartpole``, ``step_with_resets_vs_cartpole`` per Capri id.
    """
    register_envs()
    rng = np.random.default_rng(seed)
    ids = ("CartPole-v1", ENV_ID, *LADDER_IDS)
    envs = {i: gym.make(i) for i in ids}
    actions = {i: ([int(a) for a in rng.integers(0, 2, steps)] if i == "CartPole-v1"
                   else list(rng.uniform(-1, 1, (steps, 2)).astype(np.float32))) for i in ids}
    for i, env in envs.items():  # compile / load the cache
        _step_with_resets_us(env, actions[i][:300], seed)
    out: dict[str, Any] = {"reset_us": {}, "step_with_resets_us": {}, "resets": {}, "steps": steps}
    for _ in range(2):  # interleaved twice; the second round is kept (warm caches, same load)
        for i, env in envs.items():
            out["reset_us"][i] = _median_reset_us(env, resets)
            out["step_with_resets_us"][i], out["resets"][i] = _step_with_resets_us(env, actions[i], seed)
    cart = "CartPole-v1"
    out["reset_vs_cartpole"] = {i: out["reset_us"][i] / out["reset_us"][cart] for i in ids[1:]}
    out["step_with_resets_vs_cartpole"] = {i: out["step_with_resets_us"][i] / out["step_with_resets_us"][cart]
                                           for i in ids[1:]}
    return out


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
    out["resets"] = reset_benchmark(steps, max(steps // 10, 200), seed)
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
        *[f"  {i}: reset {r['reset_us'][i]:6.2f} us, step with resets {r['step_with_resets_us'][i]:6.2f} us "
          f"({r['resets'][i]} resets)" for r in [result["resets"]] for i in r["reset_us"]],
    ])


if __name__ == "__main__":  # python -m capri_gym.bench.env_step [steps] [lanes]
    import sys

    print(format_benchmark(env_step_benchmark(*[int(a) for a in sys.argv[1:3]])))
