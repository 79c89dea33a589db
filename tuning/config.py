"""Settings of a tuning run: defaults in code, ``configs/tuning.yaml`` on top, then the CLI.

Unknown keys are errors. The run id is a hash of every setting that changes what is being
optimised (controller, trajectory, sampler and its seed, noise seeds, artefacts, objective,
bounds, sampling); budget and runtime settings (trials, time budget, workers, storage,
batch size) are left out, so rerunning the same command resumes the same study.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from capri_gym.config import check_keys, load_config
from tuning.objective import ObjectiveConfig

__all__ = ["TuneConfig", "SAMPLERS", "load_tune_config", "RUNTIME_KEYS"]

SAMPLERS = ("tpe", "cmaes", "random", "de")
"""Optuna TPE (default), Optuna CMA-ES (``cmaes`` package), random, scipy DE + local polish."""
RUNTIME_KEYS = ("trials", "time_budget", "workers", "storage", "batch_size", "progress", "plots",
                "heartbeat_interval", "grace_period", "max_retry")
"""Settings that do not change the study (not part of the run id)."""


@dataclass(frozen=True)
class TuneConfig:
    """Everything a tuning run needs besides controller and trajectory.

    Attributes
    ----------
    sampler
        One of :data:`SAMPLERS`.
    sampler_seed
        Seed of the sampler (re-derived on resume from it and the trials already done).
    trials, time_budget
        Budget of this invocation: new trials (0: only report on the trials so far), or
        seconds (``time_budget`` wins when set).
    batch_size
        Trials asked at once and evaluated in one batched call (x ``seeds`` lanes).
    seeds, seed_base
        Number S of noise seeds and the first: seeds ``seed_base .. seed_base + S - 1``,
        the same for every trial.
    artefacts
        Artefact profile (``capri_gym.artefacts.get_profile``).
    T, substeps
        Episode length (s) and RK4 substeps per 1 ms period (``None``: the simulator's
        automatic choice, 2 or 6 with friction; 10 is the spec's reference).
    objective
        Weights and aggregation (:class:`tuning.objective.ObjectiveConfig`).
    bounds
        {controller: {gain: [low, high]}} replacing the gain spec's bounds (table units).
    stage1, stage1_speed
        Enqueue the cvxpy pole-placement gains (``tuning.poles``) with this speed (``None``:
        its default).
    transfer_trajectories
        Trajectories of the transfer matrix (1, 2, 3 and user files).
    retune
        Also re-tune on every other trajectory of the transfer matrix.
    de_popsize, de_polish, de_polish_fraction
        scipy DE: population per gain, the local method (``powell`` or ``nelder-mead``) and
        the share of the budget it gets.
    workers
        Local processes sharing the study.
    storage
        Storage URL (``None``: SQLite in the run directory, a journal file for workers > 1).
    heartbeat_interval, grace_period, max_retry
        PostgreSQL heartbeats (s) and retries of trials whose worker died.
    progress, plots
        Show a progress bar; write the PNGs.
    """

    sampler: str = "tpe"
    sampler_seed: int = 0
    trials: int = 192
    time_budget: float | None = None
    batch_size: int = 16
    seeds: int = 4
    seed_base: int = 0
    artefacts: str = "paper"
    T: float = 20.0
    substeps: int | None = None
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    bounds: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    stage1: bool = True
    stage1_speed: float | None = None
    transfer_trajectories: tuple[Any, ...] = (1, 2, 3)
    retune: bool = False
    de_popsize: int = 4
    de_polish: str = "powell"
    de_polish_fraction: float = 0.2
    workers: int = 1
    storage: str | None = None
    heartbeat_interval: int = 10
    grace_period: int = 60
    max_retry: int = 2
    progress: bool = True
    plots: bool = True

    def __post_init__(self) -> None:
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; allowed: {', '.join(SAMPLERS)}")
        for name in ("trials", "batch_size", "seeds", "substeps", "workers", "de_popsize",
                     "heartbeat_interval", "grace_period"):
            v, low = getattr(self, name), 0 if name == "trials" else 1
            if name == "substeps" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        if self.time_budget is not None and not self.time_budget > 0:
            raise ValueError(f"time budget must be > 0 s, got {self.time_budget!r}")
        if self.de_polish not in ("powell", "nelder-mead"):
            raise ValueError(f"de_polish={self.de_polish!r}; allowed: powell, nelder-mead")
        if not 0 <= self.de_polish_fraction < 1:
            raise ValueError(f"de_polish_fraction must be in [0, 1), got {self.de_polish_fraction!r}")
        if self.seed_base < 0 or self.sampler_seed < 0:
            raise ValueError("seed_base and sampler_seed must be >= 0")

    @property
    def seed_list(self) -> tuple[int, ...]:
        """The noise seeds of the objective."""
        return tuple(range(self.seed_base, self.seed_base + self.seeds))

    def replace(self, **changes: Any) -> TuneConfig:
        """A copy with settings changed (validated)."""
        check_keys(changes, [f.name for f in dataclasses.fields(self)], "tuning setting(s)")
        if isinstance(changes.get("objective"), Mapping):
            changes["objective"] = ObjectiveConfig.from_mapping({**self.objective.to_dict(),
                                                                 **changes["objective"]})
        if "transfer_trajectories" in changes:
            changes["transfer_trajectories"] = tuple(changes["transfer_trajectories"])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the run's ``config.json``)."""
        d = dataclasses.asdict(self)
        d["transfer_trajectories"] = [str(t) if isinstance(t, Path) else t
                                      for t in self.transfer_trajectories]
        return d

    def run_id(self, controller: str, traj: Any, extra: Mapping[str, Any] | None = None) -> str:
        """``<sampler>-<8 hex>``: the same for the same study settings."""
        key = {k: v for k, v in self.to_dict().items() if k not in RUNTIME_KEYS}
        key.update({"controller": controller, "traj": str(traj), **(extra or {})})
        digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()
        return f"{self.sampler}-{digest[:8]}"


def load_tune_config(path: str | Path | None = None) -> TuneConfig:
    """Defaults updated by ``configs/tuning.yaml`` (or ``path``)."""
    data = load_config("tuning" if path is None else path)
    return TuneConfig().replace(**data)
