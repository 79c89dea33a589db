"""Reinforcement learning on the Capri env: agents, residual agents, evaluation, comparison.

The env, for an RL user
-----------------------
``gymnasium.make("capri_gym/CapriArm-Ideal-v0")``: the first rung of the ladder of
:mod:`capri_gym.env.variants` (capped cost, 5 ms actions, scaled observation, 2 s episodes;
registered on ``import capri_gym``, or ``gymnasium.make("capri_gym:capri_gym/CapriArm-Ideal-v0")``
without the import). ``capri_gym/CapriArm-v0`` is the env as first published, described
below; the full spec is the docstring of :class:`capri_gym.env.CapriArmEnv`. The benchmark
score and leaderboard: :mod:`capri_gym.rl.score`, ``capri rl score``.

* **Control period** 1 ms: one ``step`` holds the action for 1 ms (RK4 with 2 substeps of
  0.5 ms, 6 with friction); the registered RL variants hold it for 5 ms (``action_repeat=5``).
* **Action** ``Box(-1, 1, (2,), float32)``: motor current commands Ic1, Ic2 in units of
  2.4 A (1 = the software limit, 7.5 N m link side); values beyond +-1 are clipped by the
  current limit (and count in the saturation metric).
* **Observation** ``Box((18,), float32)``, what the rig's sensors give, never the true state:
  [0:6] measured p11, p12, p22 (rad) and their speeds (rad/s, tachometers and a filtered
  difference), [6:11] the link-1 reference and its derivatives of order 1-4, [11:16] the same
  for link 2, [16:18] the previous action clipped to [-1, 1]. Scales differ by ten orders of
  magnitude (reference derivatives reach 1e5 rad/s^4): scale them before an MLP (below).
* **Reward** per step: -(e11^2 + e12^2) Ts / 1e-4 - 1e-3 |u|^2 - 1e4 [diverged], with
  e = true link angle - reference; summed over 10-20 s the tracking part is the paper's
  err1 + err2 (unit 1e-4 rad^2 s). A tracking error of 0.01 rad costs 1e-3 per step.
* **Episode**: starts at rest on the reference at t = 0; terminated on divergence
  (|angle| > 20 rad, |speed| > 500 rad/s); truncated at ``episode_length`` (20 s = 20 000
  steps by default). ``info["metrics"]`` at the end: err1, err2, Ic RMS/peak, chattering,
  saturation fraction, failed (over 10-20 s, or the second half of a shorter episode).
* **Vector env**: ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` steps
  N lanes in one compiled call (next-step autoreset).

Recommended set-up (what ``capri rl train`` does)
-------------------------------------------------
* **Short training episodes**: ``episode_length=2.0`` (2000 steps, about three periods of
  trajectories 1-2 after the 0.4 s ramp) instead of a ``TimeLimit`` wrapper: the env's own
  truncation keeps its metrics window consistent. Evaluate on the paper's 20 s episodes.
* **Fixed feature scaling**, no running normalisation: :class:`AgentEnv` (single env) and
  :class:`CapriSB3VecEnv` (SB3 vector env) give :func:`agent_features`: every entry divided
  by a fixed scale, plus the measured tracking errors and the spring deflection (23
  features). Being fixed, a saved model needs no normaliser statistics.
* **Bounded training cost**: with the env's reward an error of several rad costs up to 8000
  per step, far more than the one-off divergence penalty (1e4), and a plain agent learns to
  diverge early (measured: SAC's training episodes shrank from 1948 to about 500 steps in
  8000 steps). ``capri rl train`` caps each tracking term at ``cost_cap`` = 2.5 per step (a
  0.5 rad error; :func:`capri_gym.rl.interface.capped_reward`), so that diverging never
  pays within a 2 s episode. Evaluations report the env's metrics, uncapped.
* **Residual RL**: ``Residual("c4", gains, scale=0.1)``: the env receives the controller's
  command (computed exactly as :class:`capri_gym.ControllerPolicy`) plus ``scale`` x the
  agent's action; the agent also sees the controller's command (25 features). A zero
  residual reproduces the controller bit for bit, and residual agents start from a zeroed
  actor output.
* **Vector training env**: :class:`CapriSB3VecEnv` steps N native lanes in one call behind
  SB3's ``VecEnv`` API (same-step autoreset, ``terminal_observation``,
  ``TimeLimit.truncated``, ``metrics``); wrap it in ``VecMonitor`` for episode statistics.
* **Reproducibility**: one torch thread, deterministic kernels, ``seed`` for SB3 and the
  lanes (:func:`configure_torch`).

Command line: ``capri rl train``, ``capri rl eval``, ``capri rl compare`` (see
``capri_gym/commands/rl.py`` and ``results/rl/README.md``). Everything that imports torch or
SB3 (``train``, ``make_model``, ``load_agent``, ``CapriSB3VecEnv``) needs the ``rl`` extra.
"""

from __future__ import annotations

from typing import Any

from capri_gym.rl.config import ALGO_DEFAULTS, ALGOS, EVAL_EPISODE_S, RLConfig
from capri_gym.rl.evaluate import agent_act, controller_act, episode_metrics, summarise, transfer
from capri_gym.rl.features import FEATURE_NAMES, agent_features, feature_names
from capri_gym.rl.interface import AgentEnv, AgentInterface, Residual

__all__ = [
    "RLConfig", "ALGOS", "ALGO_DEFAULTS", "EVAL_EPISODE_S", "Residual", "AgentEnv", "AgentInterface",
    "agent_features", "feature_names", "FEATURE_NAMES", "episode_metrics", "summarise", "transfer",
    "agent_act", "controller_act", "load_agent", "train", "make_model", "configure_torch",
    "CapriSB3VecEnv",
]

_NEEDS_SB3 = {"train": "capri_gym.rl.training", "load_agent": "capri_gym.rl.training",
              "make_model": "capri_gym.rl.training", "configure_torch": "capri_gym.rl.training",
              "CapriSB3VecEnv": "capri_gym.rl.vec"}


def __getattr__(name: str) -> Any:  # the SB3/torch parts load on first use
    if name in _NEEDS_SB3:
        import importlib

        return getattr(importlib.import_module(_NEEDS_SB3[name]), name)
    raise AttributeError(f"module 'capri_gym.rl' has no attribute {name!r}")
