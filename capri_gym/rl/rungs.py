"""The ladder's rungs as scoring protocols, and the statistics of a seed set (rliable).

A rung is a registered env variant (:mod:`capri_gym.env.variants`). Its protocol: 20 s
episodes (metrics over 10-20 s) on the variant's evaluation trajectories, in the variant's own
env (its artefacts, plant draws and initial-state spread), on held-out noise seeds
:data:`RUNG_SEEDS`. Training lanes start at the training seed + lane (< 64) and then draw
their run seeds from the env's generator, so a collision with the held-out seeds is possible
only by a draw from [0, 2^31), and the ideal rung has no noise at all. Agents act as they were
trained (their variant's action repeat and observation); controllers act every 1 ms, as
designed, in the same env otherwise.

Every episode gets the leaderboard's score (:func:`capri_gym.rl.score.episode_score`,
1e-4 rad^2 s, lower is better, finite: err2 capped at 1e4, a failure 1e4 x (2 - t_fail / 20 s)).
A seed set is summarised (:mod:`capri_gym.rl.stats`) by rliable's interquartile mean over
(seeds x episodes) of log10 episode scores, with a 95 % stratified-bootstrap interval (the
episodes are the strata);
it is reported back-transformed (``10 ** IQM``, a trimmed geometric mean, the leaderboard's
geometric mean made robust to the best and worst quarter). The performance profile is the
fraction of (seed, episode) pairs scoring at or below tau, with its bootstrap band.

Examples
--------
>>> rung_protocol("CapriArm-Transfer-v0").trajs
(2, 3)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.env.variants import variant
from capri_gym.rl.evaluate import ActFactory, episode_metrics
from capri_gym.rl.score import episode_score

__all__ = ["RUNGS", "RUNG_SEEDS", "TRAINED_ON", "RungProtocol", "rung_protocol", "score_on_rung"]

RUNGS = ("CapriArm-Ideal-v0", "CapriArm-Rig-v0", "CapriArm-Random-v0", "CapriArm-Transfer-v0")
"""The ladder's rungs, easiest first."""
TRAINED_ON = {"CapriArm-Transfer-v0": "CapriArm-Rig-v0"}
"""Rungs whose agents train in another variant's env (Transfer: the Rig env, trajectory 1; the
two variants' keyword arguments are identical, only the scored trajectories differ)."""
RUNG_SEEDS = (1000, 1001, 1002, 1003)
"""Held-out noise seeds of every rung's episodes."""


@dataclass(frozen=True)
class RungProtocol:
    """The episodes a rung scores.

    Attributes
    ----------
    rung
        Variant id (``CapriArm-Rig-v0``).
    trajs
        Evaluation trajectories.
    seeds
        Noise seeds (one lane each).
    episode_length
        Seconds (the paper's 20 s; metrics over 10-20 s).
    """

    rung: str
    trajs: tuple[Any, ...]
    seeds: tuple[int, ...] = RUNG_SEEDS
    episode_length: float = 20.0

    def env_kwargs(self, controller: bool = False) -> dict[str, Any]:
        """The variant's env arguments without trajectory and episode length; a controller's
        with 1 ms actions (``action_repeat`` 1)."""
        kw = {k: v for k, v in variant(self.rung).kwargs.items() if k not in ("trajectory", "episode_length")}
        return {**kw, "action_repeat": 1} if controller else kw

    @property
    def n_episodes(self) -> int:
        """Episodes of one policy: trajectories x seeds."""
        return len(self.trajs) * len(self.seeds)


def rung_protocol(rung: str) -> RungProtocol:
    """The protocol of ``rung`` (with or without the ``capri_gym/`` namespace).

    Raises
    ------
    ValueError
        ``rung`` is not one of :data:`RUNGS`.
    """
    name = rung.removeprefix("capri_gym/")
    if name not in RUNGS:
        raise ValueError(f"rung {rung!r}; allowed: {', '.join(RUNGS)}")
    return RungProtocol(name, tuple(variant(name).eval_trajectories))


def score_on_rung(make_act: ActFactory, protocol: RungProtocol,
                  env_kwargs: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Every episode of ``protocol`` for one policy, with its episode ``score``.

    Parameters
    ----------
    make_act
        Policy factory (:func:`capri_gym.rl.agent_act`, :func:`capri_gym.rl.controller_act`).
    protocol
        The rung's episodes.
    env_kwargs
        The env the policy acts in (default: the rung's env as an agent sees it); a controller
        passes ``protocol.env_kwargs(controller=True)``.

    Returns
    -------
    list of dict
        Per episode (trajectory-major): ``traj``, ``seed``, ``score``, ``failed``, ``t_end``,
        ``err1``, ``err2``, ``sat_frac2``, ``chattering2``, ``violation_frac``, ``reason``.
    """
    kw = dict(protocol.env_kwargs() if env_kwargs is None else env_kwargs)
    keep = ("seed", "failed", "diverged", "t_end", "err1", "err2", "sat_frac2", "chattering2",
            "violation_frac", "reason")
    out = []
    for traj in protocol.trajs:
        for run in episode_metrics(make_act, traj, list(protocol.seeds), kw, protocol.episode_length):
            out.append({"traj": traj, "score": episode_score(run, protocol.episode_length),
                        **{k: _plain(run[k]) for k in keep}})
    return out


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return value
