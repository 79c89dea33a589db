"""Setting up a study: the trial budget, the samplers and their seeds, the study with its
enqueued initial gains."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import optuna

from tuning.space import SearchSpace

__all__ = ["Budget", "derived_seed", "make_sampler", "prepare_study", "trial_constraints",
           "STORES_CONSTRAINTS"]


@dataclass(frozen=True)
class Budget:
    """New trials and/or seconds for one worker (whichever ends first)."""

    trials: int | None = None
    seconds: float | None = None
    start: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        if self.trials is None and self.seconds is None:
            raise ValueError("a budget needs trials or seconds")

    def next_batch(self, done: int, batch_size: int) -> int:
        """How many trials to ask now (0 = stop)."""
        if self.seconds is not None and time.monotonic() - self.start >= self.seconds:
            return 0
        return batch_size if self.trials is None else max(0, min(batch_size, self.trials - done))

    def split(self, workers: int) -> list[Budget]:
        """Shares for ``workers`` processes (trial counts add up exactly)."""
        if self.trials is None:
            return [Budget(None, self.seconds) for _ in range(workers)]
        q, r = divmod(self.trials, workers)
        return [Budget(q + (i < r), self.seconds) for i in range(workers)]


def derived_seed(base: int, *keys: int) -> int:
    """A 32-bit seed from ``base`` and ``keys`` (trials already done, worker index)."""
    return int(np.random.SeedSequence([int(base), *map(int, keys)]).generate_state(1)[0])


STORES_CONSTRAINTS = hasattr(optuna.trial.Trial, "set_constraint")
"""Optuna >= 5 stores constraints with the trial (``constraints_func`` is deprecated there)."""


def trial_constraints(trial: optuna.trial.FrozenTrial) -> list[float]:
    """Optuna's ``constraints_func``: the trial's ``criteria["constraints"]`` (<= 0 feasible)."""
    return list((trial.user_attrs.get("criteria") or {}).get("constraints", []))


def make_sampler(name: str, seed: int, batch_size: int,
                 constrained: bool = False) -> optuna.samplers.BaseSampler:
    """The Optuna sampler of ``name`` (``de`` records through a random sampler); ``constrained``
    passes :func:`trial_constraints` to the samplers that take constraints (TPE, NSGA-II).

    CMA-ES gets no start point (Optuna deprecated ``CmaEsSampler(x0=...)`` in 4.9): a new
    study's sampler is made before any trial is complete, so CMA-ES always started at the
    centre of the (log-scaled) box anyway; a resumed study restores CMA-ES's own state from
    the trials it stored. The stage-1 and paper gains are enqueued trials either way.
    """
    cons = trial_constraints if constrained and not STORES_CONSTRAINTS else None
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=max(10, batch_size), constraints_func=cons)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(batch_size, 16),
                                             constraints_func=cons)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=max(batch_size, 4),
                                            n_startup_trials=0, warn_independent_sampling=False)
    if name in ("random", "de"):
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {name!r}; allowed: tpe, cmaes, random, de, nsga2")


def prepare_study(storage: optuna.storages.BaseStorage, study_name: str, space: SearchSpace,
                  initial: Sequence[tuple[str, np.ndarray]], n_objectives: int = 1) -> optuna.Study:
    """Create or load the study (``n_objectives`` minimised values); a new study gets the
    ``initial`` gains enqueued (in order)."""
    study = optuna.create_study(storage=storage, study_name=study_name,
                                directions=["minimize"] * n_objectives,
                                load_if_exists=True, sampler=optuna.samplers.RandomSampler(0))
    if not study.user_attrs.get("initialized") and not study.get_trials(deepcopy=False):
        for origin, gains in initial:
            study.enqueue_trial(space.params(space.clip(gains)), user_attrs={"origin": origin})
        study.set_user_attr("initialized", True)
        study.set_user_attr("gain_names", list(space.names))
    return study
