"""Training of an SB3 agent on the Capri env, with learning curves and a run directory.

:func:`train` writes ``<out>/``:

==================  ======================================================================
``model.zip``       the SB3 model (load with :func:`capri_gym.rl.load_agent`)
``config.json``     the resolved :class:`~capri_gym.rl.RLConfig` (read back strictly)
``command.txt``     the command line as typed
``provenance.json`` version, git commit, library versions (torch, SB3), host
``episodes.csv``    every training episode: timesteps at its end, return, length, metrics
``evals.csv``       periodic 20 s evaluations (deterministic policy, seeds 0..eval_seeds-1)
``curve.png``       training returns and evaluation err1/err2 against timesteps
``summary.json``    wall time, steps per second, machine load, the last evaluation
==================  ======================================================================

Reproducibility: torch runs on one thread with deterministic algorithms; SB3, the action
noise and the env lanes are seeded from ``config.seed``, so the same config gives the same
curves on the same machine.
"""

from __future__ import annotations

import csv
import json
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from capri_gym.provenance import provenance, write_json
from capri_gym.rl.config import RLConfig
from capri_gym.rl.evaluate import agent_act, episode_metrics, summarise
from capri_gym.rl.vec import CapriSB3VecEnv

__all__ = ["train", "make_model", "make_vec_env", "algo_class", "configure_torch", "SeededNormalNoise",
           "zero_actor_output", "EPISODE_COLUMNS", "EVAL_COLUMNS"]

EPISODE_COLUMNS = ("timesteps", "return", "length", "err1", "err2", "failed", "reason")
EVAL_COLUMNS = ("timesteps", "err1", "err2", "failed", "return", "ic_peak2", "chattering2", "sat_frac2")


def algo_class(name: str) -> type[BaseAlgorithm]:
    """The SB3 class of ``sac``, ``td3`` or ``ppo``."""
    classes = {"sac": SAC, "td3": TD3, "ppo": PPO}
    if name not in classes:
        raise ValueError(f"algo {name!r}; allowed: {', '.join(classes)}")
    return classes[name]


def load_agent(path: str | Path) -> tuple[Any, RLConfig, Path]:
    """Load a saved agent: a run directory or its ``model.zip`` (``config.json`` beside it).

    Returns
    -------
    (model, RLConfig, run directory)
    """
    path = Path(path)
    run_dir = path if path.is_dir() else path.parent
    model_file = run_dir / "model.zip" if path.is_dir() else path
    for needed in (model_file, run_dir / "config.json"):
        if not needed.is_file():
            raise FileNotFoundError(f"{needed} not found (expected a run directory of `capri rl train` "
                                    f"or its model.zip)")
    config = RLConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    model = algo_class(config.algo).load(model_file, device="cpu")
    return model, config, run_dir


def configure_torch() -> None:
    """One thread, deterministic kernels: reproducible curves (and no oversubscription)."""
    import torch

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


class SeededNormalNoise(ActionNoise):
    """Gaussian action noise from its own generator (SB3's uses the global ``np.random``)."""

    def __init__(self, sigma: float, size: int, seed: int):
        super().__init__()
        self.sigma, self.size, self._seed = float(sigma), int(size), int(seed)
        self.rng = np.random.default_rng(seed)

    def __call__(self) -> np.ndarray:
        return self.sigma * self.rng.standard_normal(self.size)

    def reset(self) -> None:
        """Noise is white: nothing to reset."""


def make_vec_env(config: RLConfig) -> VecMonitor | VecNormalize:
    """The training env: ``n_envs`` native lanes behind SB3's API, with episode statistics
    (of the env's rewards), rewards normalised if ``config.normalize_reward``."""
    env = VecMonitor(CapriSB3VecEnv(config.n_envs, config.env_kwargs(), config.residual, config.cost_cap,
                                    config.raw_observation))
    if config.normalize_reward:
        return VecNormalize(env, norm_obs=False, norm_reward=True, gamma=config.algo_kwargs()["gamma"])
    return env


def make_model(config: RLConfig, env: Any) -> BaseAlgorithm:
    """The SB3 model of ``config`` on ``env`` (CPU, seeded).

    A residual agent starts from a zero residual: the last layer of its actor (the mean of
    SAC's and PPO's Gaussian, TD3's deterministic output) is zeroed, so that before training
    it is the wrapped controller exactly.
    """
    kw = config.algo_kwargs()
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch)}
    if "log_std_init" in kw:
        policy_kwargs["log_std_init"] = float(kw.pop("log_std_init"))
    if config.algo == "td3":
        kw["action_noise"] = SeededNormalNoise(kw.pop("action_noise_sigma"), 2, config.seed)
    model = algo_class(config.algo)("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0,
                                    policy_kwargs=policy_kwargs, **kw)
    if config.residual is not None:
        zero_actor_output(model)
    return model


def zero_actor_output(model: BaseAlgorithm) -> None:
    """Zero the weights and bias of the actor's last linear layer (and of TD3's target actor)."""
    import torch

    head = model.policy.action_net if isinstance(model, PPO) else model.actor.mu  # the mean
    last = [m for m in head.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    if isinstance(model, TD3):
        model.actor_target.load_state_dict(model.actor.state_dict())


class _Recorder(BaseCallback):
    """Training episodes (from VecMonitor's ``info["episode"]``) and periodic evaluations."""

    def __init__(self, config: RLConfig, log: Callable[[str], None]):
        super().__init__()
        self.config, self.log = config, log
        self.episodes: list[dict[str, Any]] = []
        self.evals: list[dict[str, Any]] = []
        self._next_eval = 0
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                m = info.get("metrics", {})
                self.episodes.append({"timesteps": self.num_timesteps, "return": info["episode"]["r"],
                                      "length": info["episode"]["l"], "err1": m.get("err1"),
                                      "err2": m.get("err2"), "failed": m.get("failed"),
                                      "reason": info.get("reason")})
        if self.num_timesteps >= self._next_eval:
            self.evaluate()
        budget = self.config.wall_budget_s
        return budget is None or time.perf_counter() - self.t0 < budget

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.evaluate()

    def evaluate(self) -> None:
        """One deterministic 20 s evaluation on the training trajectory (``eval_seeds`` lanes)."""
        cfg = self.config
        self._next_eval = self.num_timesteps + cfg.eval_every
        if cfg.eval_seeds == 0:
            return
        act = agent_act(self.model, cfg.residual, cfg.raw_observation)
        runs = episode_metrics(act, cfg.traj, range(cfg.eval_seeds), cfg.env_kwargs())
        s = summarise(runs)
        row = {"timesteps": self.num_timesteps, **{k: s.get(k) for k in EVAL_COLUMNS[1:]}}
        if s["failed"]:  # the failed runs' own values, so the curve shows how far off they are
            row["err1"] = float(np.mean([r["err1"] for r in runs]))
            row["err2"] = float(np.mean([r["err2"] for r in runs]))
            row["return"] = float(np.mean([r["return"] for r in runs]))
        self.evals.append(row)
        self.log(f"  t={self.num_timesteps:>8d}  eval err1={_g(row['err1'])} err2={_g(row['err2'])} "
                 f"failed={s['failed']}/{s['n']}  episodes={len(self.episodes)}")


def train(config: RLConfig, out: str | Path, argv: Sequence[str] | None = None,
          log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train an agent and write its run directory (see the module docstring).

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    configure_torch()
    write_json(out / "config.json", config.to_dict())
    (out / "command.txt").write_text(shlex.join(argv if argv is not None else sys.argv) + "\n")
    write_json(out / "provenance.json", provenance(config=config.to_dict(), seed=config.seed,
                                                   rl_versions=rl_versions()))
    env = make_vec_env(config)
    model = make_model(config, env)
    recorder = _Recorder(config, log)
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    env_kw = config.env_kwargs()
    log(f"training {config.name}: {config.timesteps} steps, {config.n_envs} lane(s) of "
        f"{config.episode_length:g} s, artefacts {env_kw['artefacts']}"
        + (f", wall budget {config.wall_budget_s:g} s" if config.wall_budget_s else ""))
    model.learn(total_timesteps=config.timesteps, callback=recorder)
    wall = time.perf_counter() - t0
    if config.eval_seeds and recorder.evals[-1]["timesteps"] != model.num_timesteps:
        recorder.evaluate()
    model.save(out / "model.zip")
    _write_csv(out / "episodes.csv", EPISODE_COLUMNS, recorder.episodes)
    _write_csv(out / "evals.csv", EVAL_COLUMNS, recorder.evals)
    from capri_gym.rl.plots import learning_curve

    step_ms = env_kw.get("action_repeat", 1) * (env_kw.get("control_period") or 1e-3) * 1e3
    learning_curve(recorder.episodes, recorder.evals, out / "curve.png", title=config.name, step_ms=step_ms)
    summary = {"name": config.name, "timesteps": int(model.num_timesteps), "wall_s": wall,
               "steps_per_s": model.num_timesteps / wall, "episodes": len(recorder.episodes),
               "loadavg_start": load0, "loadavg_end": os.getloadavg()[0], "cpus": os.cpu_count(),
               "torch_threads": 1, "final_eval": recorder.evals[-1] if recorder.evals else None}
    write_json(out / "summary.json", summary)
    log(f"wrote {out} ({wall:.0f} s, {summary['steps_per_s']:.0f} steps/s)")
    return summary


def rl_versions() -> dict[str, str | None]:
    """Versions of torch and stable-baselines3 (not in the package-wide provenance list)."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for lib in ("torch", "stable-baselines3"):
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = None
    return out


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k) for k in columns})


def _g(v: Any) -> str:
    return "-" if v is None else f"{v:.4g}"
