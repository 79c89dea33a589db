"""The env's bits, pinned: digests of observations, rewards and infos of the single and the
vector env on every registered variant, under small, large and constant (diverging) actions,
with resets and noise refills (2.5 s episodes: more than one noise chunk).

They pin the env's reset and action repeat in the compiled lane step (issue 26) to the
observations and rewards of the Python loops they replaced: the committed values in
``tests/data/env_digests.json`` were written by the code before that change. A change meant
to change the env regenerates them (``python tests/test_capri_gym/env/test_env_digests.py
--write``) and says why in its commit message.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

DIGESTS = Path(__file__).resolve().parents[2] / "data" / "env_digests.json"
VARIANT_IDS = ("capri_gym/CapriArm-v0", "capri_gym/CapriArm-Ideal-v0", "capri_gym/CapriArm-Rig-v0",
               "capri_gym/CapriArm-Random-v0")
ACTIONS = ("small", "large", "const")
EPISODE_S = 2.5


def _update(acc, *arrays) -> None:
    for a in arrays:
        acc.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())


def _action(kind: str, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    if kind == "const":
        return np.ones(shape)
    return (0.05 if kind == "small" else 1.0) * rng.uniform(-1, 1, shape)


def single_digest(env_id: str, kind: str, steps: int = 1500) -> str:
    """SHA-256 (16 hex digits) of a single env's run: reset(seed=3), then seedless resets."""
    import gymnasium as gym

    import capri_gym  # noqa: F401  (registers the variants)

    env = gym.make(env_id, episode_length=EPISODE_S)
    rng, acc = np.random.default_rng(1), hashlib.sha256()
    obs, info = env.reset(seed=3)
    _update(acc, obs)
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(_action(kind, rng, (2,)).astype(np.float32))
        _update(acc, obs, [reward, term, trunc])
        _update(acc, [v for _, v in sorted(info.items()) if isinstance(v, (float, int, np.floating))])
        if "metrics" in info:
            _update(acc, [info["metrics"][k] for k in sorted(info["metrics"])])
        if term or trunc:
            obs, info = env.reset()
            _update(acc, obs, [info["run_seed"]])
    return acc.hexdigest()[:16]


def vector_digest(env_id: str, kind: str, steps: int = 600, lanes: int = 4) -> str:
    """SHA-256 (16 hex digits) of a native vector env's run (autoresets)."""
    import gymnasium as gym

    from capri_gym.env import CapriArmVectorEnv

    venv = CapriArmVectorEnv(lanes, **{**dict(gym.spec(env_id).kwargs), "episode_length": EPISODE_S})
    rng, acc = np.random.default_rng(2), hashlib.sha256()
    obs, _ = venv.reset(seed=5)
    _update(acc, obs)
    for _ in range(steps):
        obs, reward, term, trunc, infos = venv.step(_action(kind, rng, (lanes, 2)))
        _update(acc, obs, reward, term, trunc)
        for key in sorted(infos):
            v = infos[key]
            if isinstance(v, np.ndarray) and v.dtype.kind in "fbiu":
                _update(acc, v)
    return acc.hexdigest()[:16]


def all_digests() -> dict[str, str]:
    out = {}
    for env_id in VARIANT_IDS:
        for kind in ACTIONS:
            out[f"{env_id} single {kind}"] = single_digest(env_id, kind)
            out[f"{env_id} vector {kind}"] = vector_digest(env_id, kind)
    return out


@pytest.mark.parametrize("env_id", VARIANT_IDS)
def test_env_runs_are_bit_identical_to_the_committed_digests(env_id):
    committed = json.loads(DIGESTS.read_text())
    for kind in ACTIONS:
        assert single_digest(env_id, kind) == committed[f"{env_id} single {kind}"], (env_id, "single", kind)
        assert vector_digest(env_id, kind) == committed[f"{env_id} vector {kind}"], (env_id, "vector", kind)


if __name__ == "__main__":  # python tests/test_capri_gym/env/test_env_digests.py --write
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_capri_gym/env/test_env_digests.py --write")
    DIGESTS.write_text(json.dumps(all_digests(), indent=1) + "\n")
    print(f"wrote {DIGESTS}")
