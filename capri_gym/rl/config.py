"""The configuration of one RL training run: defaults in code, strict overrides.

:class:`RLConfig` holds everything a run depends on; ``config.json`` of a run directory is
its :meth:`RLConfig.to_dict` and :meth:`RLConfig.from_dict` reads it back (unknown keys are
errors). The SB3 hyperparameters of each algorithm start from :data:`ALGO_DEFAULTS`;
``hyperparams`` holds only what differs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from capri_gym.config import check_keys
from capri_gym.env.variants import variant
from capri_gym.rl.interface import Residual

__all__ = ["RLConfig", "ALGOS", "ALGO_DEFAULTS", "EVAL_EPISODE_S"]

ALGOS = ("sac", "td3", "ppo")
EVAL_EPISODE_S = 20.0
"""Evaluation episodes are the paper's 20 s (metrics window 10-20 s)."""

ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    "sac": {"learning_rate": 3e-4, "buffer_size": 200_000, "batch_size": 256, "learning_starts": 1000,
            "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1},
    "td3": {"learning_rate": 1e-3, "buffer_size": 200_000, "batch_size": 256, "learning_starts": 1000,
            "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "action_noise_sigma": 0.1},
    "ppo": {"learning_rate": 3e-4, "n_steps": 256, "batch_size": 256, "n_epochs": 10, "gamma": 0.99,
            "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0},
}
"""SB3 constructor arguments per algorithm (``action_noise_sigma``: TD3's Gaussian noise)."""


@dataclass(frozen=True)
class RLConfig:
    """One training run.

    Attributes
    ----------
    algo
        ``sac``, ``td3`` or ``ppo``.
    traj
        Training trajectory (1, 2, 3 or a user definition file).
    timesteps
        Environment steps of training (1 step = 1 ms).
    seed
        Seeds torch, SB3 and the env lanes (lane i of the first reset: seed + i).
    artefacts
        Artefact profile of the env (training and evaluation).
    residual
        The controller under a residual agent (frozen gains), or ``None`` for a plain agent.
    episode_length
        Training episode length (s); evaluation episodes last :data:`EVAL_EPISODE_S`.
    n_envs
        Lanes of the vector env (default 1 for SAC/TD3, 8 for PPO).
    eval_every
        Timesteps between periodic evaluations (0: four per run, after the one at 0).
    eval_seeds
        Noise seeds (lanes) of each periodic evaluation: seeds 0 .. eval_seeds-1 (0: no
        periodic evaluation).
    net_arch
        Hidden layers of the actor and critic MLPs.
    reward_weights
        Reward weights of the env (``None``: the env's defaults).
    cost_cap
        Training reward: each tracking term capped at this cost per step
        (:func:`capri_gym.rl.interface.capped_reward`; 2.5 = a 0.5 rad error), ``None``: the
        env's reward. Evaluations report the env's metrics either way.
    hyperparams
        SB3 arguments that differ from :data:`ALGO_DEFAULTS` (``log_std_init`` goes to the
        policy's constructor).
    variant
        A registered env variant (``CapriArm-Ideal-v0``, ...; :mod:`capri_gym.env.variants`):
        its keyword arguments (reward cap, action repeat, scaled observation, artefacts,
        episode length) replace ``artefacts``, ``episode_length`` and ``reward_weights``;
        ``cost_cap`` must then be ``None`` (the env caps its own cost). ``None``: the
        unregistered set-up above.
    env_overrides
        Keyword arguments of the env that differ from the variant's (an ablation, e.g.
        ``{"action_repeat": 1}``).
    wall_budget_s
        Stop training after this many seconds of wall time (periodic evaluations included),
        or ``None``: train for ``timesteps``.
    normalize_reward
        Divide training rewards by a running estimate of the discounted return's standard
        deviation (SB3's ``VecNormalize(norm_obs=False)``); the policy needs no statistics
        afterwards (its observations are not normalised).
    raw_observation
        The agent sees the env's observation unchanged instead of the scaled features (an
        ablation of the scaling, with ``env_overrides={"obs_scaling": None}``).
    scenario
        Dotted Scenario fields of the env (``--set plant.k=50``), its ``scenario_overrides``:
        training, periodic evaluations and ``capri rl eval``/``score`` of the agent use them.
    """

    algo: str = "sac"
    traj: int | str = 1
    timesteps: int = 20_000
    seed: int = 0
    artefacts: str = "paper"
    residual: Residual | None = None
    episode_length: float = 2.0
    n_envs: int = 0
    eval_every: int = 0
    eval_seeds: int = 1
    net_arch: tuple[int, ...] = (64, 64)
    reward_weights: Mapping[str, float] | None = None
    cost_cap: float | None = 2.5
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    variant: str | None = None
    env_overrides: Mapping[str, Any] = field(default_factory=dict)
    wall_budget_s: float | None = None
    normalize_reward: bool = False
    raw_observation: bool = False
    scenario: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo {self.algo!r}; allowed: {', '.join(ALGOS)}")
        _check_int("timesteps", self.timesteps, 1)
        _check_int("eval_seeds", self.eval_seeds, 0)
        _check_int("seed", self.seed, 0)
        _check_int("n_envs", self.n_envs, 0)
        _check_int("eval_every", self.eval_every, 0)
        if not (isinstance(self.episode_length, (int, float)) and math.isfinite(self.episode_length)
                and 0.0 < self.episode_length <= EVAL_EPISODE_S):
            raise ValueError(f"episode_length must be in (0, {EVAL_EPISODE_S}] s, "
                             f"got {self.episode_length!r}")
        if self.cost_cap is not None and not (isinstance(self.cost_cap, (int, float))
                                              and math.isfinite(self.cost_cap) and self.cost_cap > 0):
            raise ValueError(f"cost_cap must be a positive number or None, got {self.cost_cap!r}")
        check_keys(self.hyperparams, tuple(ALGO_DEFAULTS[self.algo]) + _EXTRA_KEYS[self.algo],
                   f"{self.algo} hyperparameter(s)")
        if self.variant is not None:
            object.__setattr__(self, "variant", variant(self.variant).id)
            if self.cost_cap is not None:
                raise ValueError(f"cost_cap must be None with a variant ({self.variant} caps its own "
                                 f"cost), got {self.cost_cap!r}")
            object.__setattr__(self, "episode_length", float(self.env_kwargs()["episode_length"]))
        elif self.env_overrides:
            raise ValueError("env_overrides need a variant")
        if self.scenario:
            from capri_gym.scenario import Scenario

            Scenario().replace(**self.scenario)  # a bad name or value is a one-line ValueError
        if self.n_envs == 0:
            object.__setattr__(self, "n_envs", 8 if self.algo == "ppo" else 1)
        if self.eval_every == 0:
            object.__setattr__(self, "eval_every", max(1, self.timesteps // 4))
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))

    @property
    def name(self) -> str:
        """Short run name: ``sac-traj1-s0`` or ``sac-res-c4-traj1-s0``."""
        res = f"-res-{self.residual.controller}" if self.residual is not None else ""
        if self.variant is not None:
            name = self.variant.split("/")[-1].removeprefix("CapriArm-").removesuffix("-v0").lower()
            return f"{self.algo}{res}-{name}-traj{self.traj}-s{self.seed}"
        return f"{self.algo}{res}-traj{self.traj}-s{self.seed}"

    def algo_kwargs(self) -> dict[str, Any]:
        """SB3 constructor arguments: defaults, overrides, budget-bounded warm-up."""
        kw = {**ALGO_DEFAULTS[self.algo], **dict(self.hyperparams)}
        if "learning_starts" in kw:
            kw["learning_starts"] = min(int(kw["learning_starts"]), self.timesteps // 2)
        return kw

    def env_kwargs(self, episode_length: float | None = None) -> dict[str, Any]:
        """Keyword arguments of the env (training episodes unless ``episode_length`` is given)."""
        if self.variant is not None:
            kw = {**dict(variant(self.variant).kwargs), **dict(self.env_overrides), "trajectory": self.traj}
            if episode_length is not None:
                kw["episode_length"] = episode_length
            return {**kw, **self._scenario_kwargs()}
        kw: dict[str, Any] = {"trajectory": self.traj, "artefacts": self.artefacts,
                              "episode_length": self.episode_length if episode_length is None
                              else episode_length}
        if self.reward_weights is not None:
            kw["reward_weights"] = dict(self.reward_weights)
        return {**kw, **self._scenario_kwargs()}

    def _scenario_kwargs(self) -> dict[str, Any]:
        return {"scenario_overrides": dict(self.scenario)} if self.scenario else {}

    def to_dict(self) -> dict[str, Any]:
        """JSON form (every field, resolved)."""
        d = dataclasses.asdict(self)
        d["residual"] = self.residual.to_dict() if self.residual is not None else None
        d["net_arch"] = list(self.net_arch)
        d["hyperparams"], d["resolved_hyperparams"] = dict(self.hyperparams), self.algo_kwargs()
        d["env_overrides"], d["resolved_env"] = dict(self.env_overrides), self.env_kwargs()
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RLConfig:
        """Read :meth:`to_dict` back; unknown keys are errors."""
        names = [f.name for f in dataclasses.fields(cls)]
        check_keys(data, (*names, "resolved_hyperparams", "resolved_env"), "RL config key(s)")
        kw = {k: v for k, v in data.items() if k in names}
        res = kw.get("residual")
        if isinstance(res, Mapping):
            check_keys(res, ("controller", "gains", "scale"), "residual key(s)")
            kw["residual"] = Residual(res["controller"], dict(res.get("gains", {})),
                                      float(res.get("scale", 0.1)))
        if "net_arch" in kw:
            kw["net_arch"] = tuple(kw["net_arch"])
        return cls(**kw)


_EXTRA_KEYS: dict[str, tuple[str, ...]] = {
    "sac": ("ent_coef", "target_entropy", "use_sde", "log_std_init"),
    "td3": ("policy_delay", "target_policy_noise", "target_noise_clip", "tau"),
    "ppo": ("vf_coef", "max_grad_norm", "target_kl", "use_sde", "normalize_advantage", "log_std_init"),
}


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
