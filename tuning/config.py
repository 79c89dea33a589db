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
from capri_gym.sim.cores import CORES
from capri_gym.trajectories import make_reference
from capri_gym.trajectories.families import parse_family_spec
from tuning.aggregation import check_aggregation
from tuning.objective import ObjectiveConfig
from tuning.trainset import RobustConfig, parse_constraint, parse_objectives

__all__ = ["TuneConfig", "SAMPLERS", "load_tune_config", "RUNTIME_KEYS"]

SAMPLERS = ("tpe", "cma", "cmaes", "random", "de", "nsga2")
"""Optuna TPE (multi-objective TPE with --objectives), the engine's CMA-ES with a start point and
IPOP restarts (``cma``, :mod:`tuning.engine.cma`), NSGA-II, Optuna's CMA-ES sampler (``cmaes``),
random, scipy DE + local polish."""
MULTI_SAMPLERS = ("tpe", "nsga2", "random")
"""Samplers that take several objectives or constraints (``--objectives``, ``--constraint``)."""
RUNTIME_KEYS = ("trials", "time_budget", "workers", "storage", "batch_size", "progress", "plots",
                "heartbeat_interval", "grace_period", "max_retry", "restarts", "budgets", "restarts_for",
                "test_family_seed")
"""Settings that do not change the study (not part of the run id)."""
_TRANSFER_KEYS = ("train", "test", "members", "family_seed", "train_aggregation", "train_alpha", "robust",
                  "robust_config", "objectives", "constraints")
_SAME_BITS = ("scalar", "exact")
"""Cores whose results are bit-identical (one study)."""


DEFAULT_TRIALS = 192
"""Trials per restart of a controller without an entry in ``budgets``."""
MAX_T = 3600.0
"""Longest episode (s) a study may use."""
MAX_BATCH_GIB = 4.0
"""Most memory (GiB) the traces of one batched call may take."""
_BYTES_PER_LANE_STEP = 40 + 80 / 64  # err (3) and cmd (2) doubles per lane, the shared reference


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
        Each restart's target total of completed trials (a rerun runs only what is missing; 0:
        only report on the trials so far; ``None``: the controller's entry of ``budgets``), or
        seconds of tuning in this invocation (``time_budget`` wins when set).
    budgets
        {controller: trials} defaults for ``trials`` (``results/tuning/convergence``: where
        doubling the budget gains < 2 %); a controller without one gets :data:`DEFAULT_TRIALS`.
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
    train
        Training trajectories (1, 2, 3, user files, ``family:sines``, ``family:steps``); empty:
        the trajectory given to :func:`tuning.tune.tune` alone, as before.
    test
        Held-out trajectories of the transfer matrix (empty: ``transfer_trajectories``).
    test_family_seed
        Seed of the members a ``--test family:NAME`` column draws (``None``: ``family_seed + 1``,
        members the study never trained on); an evaluation setting, not part of the run id.
    members, family_seed
        Members drawn per ``family:`` item and their seed (the same for every trial).
    train_aggregation, train_alpha
        Over the training trajectories, each divided by the paper gains' value on it:
        ``mean``, ``max`` (``worst``) or ``cvar`` at level ``train_alpha``.
    robust, robust_config
        Train on plant draws around the belief (:class:`tuning.trainset.RobustConfig` keys:
        ``errors``, ``draws``, ``seed``, ``aggregation``, ``alpha``).
    objectives
        Two or more of :data:`tuning.trainset.OBJECTIVES` for a multi-objective study (empty:
        the single weighted objective).
    constraints
        ``METRIC<=VALUE`` strings, through Optuna's ``constraints_func``.
    restarts, restarts_for
        Independent searches of the same problem, each with its own sampler seed, run together
        (one batched call per round); the result is the best restart, and every restart's
        best is re-evaluated on held-out seeds for the spread. A budget setting: raising it
        adds restarts to the same run. ``restarts_for`` ({controller: restarts}) replaces
        ``restarts`` for the controllers it names (a ``--restarts`` on the command line
        replaces both), for controllers whose restarts miss the best basin often
        (``results/tuning/convergence/repeat_*.md``).
    cma_sigma0, cma_startup
        ``sampler: cma``: the initial step in unit-cube coordinates (1 = the whole box), and
        the uniform random points each restart evaluates (after the stage-1 and paper gains)
        before CMA-ES starts at the best of them.
    scenario
        Dotted :class:`capri_gym.Scenario` overrides (``--set plant.k=50``) applied to every
        scenario of the run after ``artefacts``, ``T`` and ``substeps``; the controller then
        believes the plant as set unless ``belief.*`` is set (a study cell's convention). The
        trajectory is ``--traj``/``--train``'s. Empty: the run's id is that of a run without it.
    core
        The compiled core that runs the lanes (:data:`capri_gym.sim.tiles.CORES`):
        ``scalar`` (default), ``exact`` (the lane-vector core, bit-identical to it, so the
        same study) or ``fast`` (the lane-vector core with vector trig, statistically equal:
        a study of its own, its id differs).
    """

    sampler: str = "tpe"
    sampler_seed: int = 0
    trials: int | None = None
    budgets: dict[str, int] = field(default_factory=dict)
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
    train: tuple[Any, ...] = ()
    test: tuple[Any, ...] = ()
    members: int = 4
    family_seed: int = 0
    test_family_seed: int | None = None
    train_aggregation: str = "mean"
    train_alpha: float = 0.25
    robust: bool = False
    robust_config: dict[str, Any] = field(default_factory=dict)
    objectives: tuple[str, ...] = ()
    constraints: tuple[str, ...] = ()
    core: str = "scalar"
    restarts: int = 1
    restarts_for: dict[str, int] = field(default_factory=dict)
    cma_sigma0: float = 0.25
    cma_startup: int = 0
    scenario: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; allowed: {', '.join(SAMPLERS)}")
        for name in ("trials", "batch_size", "seeds", "substeps", "workers", "de_popsize",
                     "heartbeat_interval", "grace_period", "restarts", "cma_startup"):
            v, low = getattr(self, name), 0 if name in ("trials", "cma_startup") else 1
            if name in ("substeps", "trials") and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        for key, table in (("budgets", self.budgets), ("restarts_for", self.restarts_for)):
            for name, n in table.items():
                if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                    raise ValueError(f"{key}.{name} must be an integer >= 1, got {n!r}")
        if self.time_budget is not None and not self.time_budget > 0:
            raise ValueError(f"time budget must be > 0 s, got {self.time_budget!r}")
        if isinstance(self.cma_sigma0, bool) or not isinstance(self.cma_sigma0, (int, float)) \
                or not 0 < self.cma_sigma0 <= 1:
            raise ValueError(f"cma_sigma0 must be in (0, 1] (unit-cube coordinates), got {self.cma_sigma0!r}")
        if self.sampler == "cma" and self.workers > self.restarts:
            raise ValueError(f"sampler 'cma' with workers={self.workers} needs restarts >= {self.workers} "
                             f"(each worker runs whole restarts), got restarts={self.restarts}; allowed: "
                             f"--restarts {self.workers} or more, or another sampler (tpe, random) to share "
                             "one study between workers")
        if self.core not in CORES:
            raise ValueError(f"core={self.core!r}; allowed: {', '.join(CORES)}")
        if self.de_polish not in ("powell", "nelder-mead"):
            raise ValueError(f"de_polish={self.de_polish!r}; allowed: powell, nelder-mead")
        if not 0 <= self.de_polish_fraction < 1:
            raise ValueError(f"de_polish_fraction must be in [0, 1), got {self.de_polish_fraction!r}")
        for name in ("seed_base", "sampler_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        if isinstance(self.T, bool) or not isinstance(self.T, (int, float)) or not 0 < self.T <= MAX_T:
            raise ValueError(f"T must be in (0, {MAX_T:g}] s, got {self.T!r}")
        gib = self.batch_size * self.seeds * self.T / 1e-3 * _BYTES_PER_LANE_STEP / 2**30
        if gib > MAX_BATCH_GIB:
            longest = MAX_BATCH_GIB * 2**30 * 1e-3 / (self.batch_size * self.seeds * _BYTES_PER_LANE_STEP)
            raise ValueError(f"T={self.T:g} s with {self.batch_size} trials x {self.seeds} seeds per batch "
                             f"keeps {gib:.1f} GiB of traces; allowed: at most {MAX_BATCH_GIB:g} GiB "
                             f"(T <= {longest:.0f} s, or a smaller --batch-size or --seeds)")
        self._check_transfer_settings()
        self._check_scenario()

    def _check_scenario(self) -> None:
        if not isinstance(self.scenario, Mapping):
            raise ValueError(f"scenario must be a mapping of dotted Scenario fields, got {self.scenario!r}")
        if "trajectory" in self.scenario:
            raise ValueError("scenario: trajectory is set by --traj/--train, not by --set")
        if not self.scenario:
            return
        from capri_gym.scenario import Scenario

        try:
            Scenario().replace(**self.scenario)
        except ValueError as exc:
            raise ValueError(f"scenario: {exc}") from None

    def _check_transfer_settings(self) -> None:
        if isinstance(self.members, bool) or not isinstance(self.members, int) or self.members < 1:
            raise ValueError(f"members must be an integer >= 1, got {self.members!r}")
        seed = self.family_seed
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"family_seed must be an integer >= 0, got {self.family_seed!r}")
        t = self.test_family_seed
        if t is not None and (isinstance(t, bool) or not isinstance(t, int) or t < 0):
            raise ValueError(f"test_family_seed must be an integer >= 0 or None, got {t!r}")
        check_aggregation(self.train_aggregation, self.train_alpha, "train_aggregation")
        for item in self.test:  # before any study runs: a bad test column would cost the whole run
            if parse_family_spec(item) is None:
                try:
                    make_reference(item)
                except (ValueError, OSError) as exc:
                    raise ValueError(f"test item {item!r}: {exc}; allowed: 1, 2, 3, a user trajectory file "
                                     "or family:NAME") from None
        RobustConfig.from_mapping(self.robust_config)
        if self.objectives:
            parse_objectives(self.objectives)
        for c in self.constraints:
            parse_constraint(c)
        if (self.objectives or self.constraints) and self.sampler not in MULTI_SAMPLERS:
            raise ValueError(f"sampler {self.sampler!r} takes neither several objectives nor constraints; "
                             "allowed with --objectives/--constraint: tpe, nsga2, random")
        if self.sampler == "nsga2" and not self.objectives:
            raise ValueError("sampler 'nsga2' is for multi-objective studies; allowed: --objectives A,B")

    @property
    def extended(self) -> bool:
        """A transfer study (several training trajectories, a family, held-out test columns,
        robust, several objectives or constraints) rather than the plain one-trajectory study."""
        return bool(self.train or self.test or self.robust or self.objectives or self.constraints)

    @property
    def seed_list(self) -> tuple[int, ...]:
        """The noise seeds of the objective."""
        return tuple(range(self.seed_base, self.seed_base + self.seeds))

    def for_controller(self, controller: str) -> TuneConfig:
        """These settings resolved for ``controller``: ``trials`` from its ``budgets`` entry
        (else :data:`DEFAULT_TRIALS`) unless ``trials`` was set, ``restarts`` from its
        ``restarts_for`` entry when it has one."""
        trials = int(self.budgets.get(controller, DEFAULT_TRIALS)) if self.trials is None else self.trials
        restarts = int(self.restarts_for.get(controller, self.restarts))
        if (trials, restarts) == (self.trials, self.restarts):
            return self
        return dataclasses.replace(self, trials=trials, restarts=restarts)

    @property
    def startup(self) -> int:
        """Random start points enqueued per restart: ``cma_startup`` with ``cma`` (else 0), at
        most a quarter of each restart's trials (a small budget stays mostly CMA-ES)."""
        if self.sampler != "cma":
            return 0
        return self.cma_startup if self.trials is None else min(self.cma_startup, self.trials // 4)

    @property
    def held_out_seeds(self) -> tuple[int, ...]:
        """As many noise seeds as the study's, after them: every reported number is on these,
        which the search never saw."""
        start = max(self.seed_list) + 1
        return tuple(range(start, start + len(self.seed_list)))

    @property
    def report_core(self) -> str:
        """The core of every reported number: the search's, unless it searched on ``fast``
        (statistically equal), whose winners are re-evaluated on ``exact`` (the spec's bits)."""
        return "exact" if self.core == "fast" else self.core

    def replace(self, **changes: Any) -> TuneConfig:
        """A copy with settings changed (validated)."""
        check_keys(changes, [f.name for f in dataclasses.fields(self)], "tuning setting(s)")
        if isinstance(changes.get("objective"), Mapping):
            changes["objective"] = ObjectiveConfig.from_mapping({**self.objective.to_dict(),
                                                                 **changes["objective"]})
        for key in ("transfer_trajectories", "train", "test", "objectives", "constraints"):
            if key in changes:
                changes[key] = tuple(changes[key])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the run's ``config.json``)."""
        d = dataclasses.asdict(self)
        for key in ("transfer_trajectories", "train", "test"):
            d[key] = [str(t) if isinstance(t, Path) else t for t in getattr(self, key)]
        d["objectives"], d["constraints"] = list(self.objectives), list(self.constraints)
        return d

    def run_id(self, controller: str, traj: Any, extra: Mapping[str, Any] | None = None) -> str:
        """``<sampler>-<8 hex>``: the same for the same study settings.

        The scalar and exact cores give the same bits, so they share a study (and the ids of
        studies run before the core was a setting); ``fast`` is a study of its own.
        """
        plain = not self.extended  # a plain study's id ignores the transfer settings: old ids stay
        key = {k: v for k, v in self.to_dict().items()
               if k not in RUNTIME_KEYS and not (plain and k in _TRANSFER_KEYS)
               and not (k == "core" and v in _SAME_BITS)
               and not (k in ("cma_sigma0", "cma_startup") and self.sampler != "cma")  # of cma only
               and not (k == "scenario" and not v)}  # runs before --set keep their ids
        key.update({"controller": controller, "traj": str(traj), **(extra or {})})
        digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()
        return f"{self.sampler}-{digest[:8]}"


def load_tune_config(path: str | Path | None = None) -> TuneConfig:
    """Defaults updated by ``configs/tuning.yaml`` (or ``path``)."""
    data = load_config("tuning" if path is None else path)
    return TuneConfig().replace(**data)
