"""Setting up a study: the trial budget, the samplers and their seeds, the study with its
enqueued initial gains."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import optuna

from tuning.space import SearchSpace

__all__ = ["Budget", "restart_names", "startup_trials", "derived_seed", "make_sampler", "prepare_study",
           "prepare_restarts", "trial_constraints", "STORES_CONSTRAINTS"]


@dataclass(frozen=True)
class Budget:
    """New trials and/or seconds for one worker (whichever ends first).

    Attributes
    ----------
    trials
        New trials of every restart (one number), or of each restart (a tuple, restart 0
        first), or ``None`` (seconds only).
    seconds
        Wall time (s) from ``start``, shared by the restarts.
    """

    trials: int | tuple[int, ...] | None = None
    seconds: float | None = None
    start: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        if self.trials is None and self.seconds is None:
            raise ValueError("a budget needs trials or seconds")

    def for_restart(self, restart: int) -> int | None:
        """New trials of ``restart`` (``None``: no trial limit)."""
        if self.trials is None or isinstance(self.trials, int):
            return self.trials
        return self.trials[restart]

    def only(self, restart: int) -> Budget:
        """The budget of one restart, as a budget of its own (same clock)."""
        return Budget(self.for_restart(restart), self.seconds, self.start)

    def next_batch(self, done: int, batch_size: int, restart: int = 0) -> int:
        """How many trials ``restart`` asks now, having done ``done`` (0 = stop)."""
        if self.seconds is not None and time.monotonic() - self.start >= self.seconds:
            return 0
        n = self.for_restart(restart)
        return batch_size if n is None else max(0, min(batch_size, n - done))

    def split(self, workers: int) -> list[Budget]:
        """Shares for ``workers`` processes (trial counts add up exactly, per restart)."""
        if self.trials is None:
            return [Budget(None, self.seconds) for _ in range(workers)]

        def share(n: int, i: int) -> int:
            q, r = divmod(n, workers)
            return q + (i < r)

        if isinstance(self.trials, int):
            return [Budget(share(self.trials, i), self.seconds) for i in range(workers)]
        return [Budget(tuple(share(n, i) for n in self.trials), self.seconds) for i in range(workers)]


def restart_names(study_name: str, restarts: int) -> list[str]:
    """The study of each restart: restart 0 is ``study_name`` itself (a run tuned before
    restarts existed is its restart 0), restart r >= 1 is ``<study_name>:r<r>``."""
    return [study_name if r == 0 else f"{study_name}:r{r}" for r in range(restarts)]


def startup_trials(batch_size: int, trials: int | None) -> int:
    """TPE's random start-up trials, sized to the budget: ``max(10, batch_size)`` as Optuna
    advises, but at most a quarter of a small budget (at least 4), so that a 16-trial cell is
    not random search by accident."""
    n = max(10, batch_size)
    return n if trials is None else max(4, min(n, trials // 4))


def derived_seed(base: int, *keys: int) -> int:
    """A 32-bit seed from ``base`` and ``keys`` (trials already done, worker index)."""
    return int(np.random.SeedSequence([int(base), *map(int, keys)]).generate_state(1)[0])


STORES_CONSTRAINTS = hasattr(optuna.trial.Trial, "set_constraint")
"""Optuna >= 5 stores constraints with the trial (``constraints_func`` is deprecated there)."""


def trial_constraints(trial: optuna.trial.FrozenTrial) -> list[float]:
    """Optuna's ``constraints_func``: the trial's ``criteria["constraints"]`` (<= 0 feasible)."""
    return list((trial.user_attrs.get("criteria") or {}).get("constraints", []))


def make_sampler(name: str, seed: int, batch_size: int, constrained: bool = False,
                 trials: int | None = None) -> optuna.samplers.BaseSampler:
    """The Optuna sampler of ``name`` (``de`` records through a random sampler); ``constrained``
    passes :func:`trial_constraints` to the samplers that take constraints (TPE, NSGA-II).

    CMA-ES gets no start point (Optuna deprecated ``CmaEsSampler(x0=...)`` in 4.9): a new
    study's sampler is made before any trial is complete, so CMA-ES always started at the
    centre of the (log-scaled) box anyway; a resumed study restores CMA-ES's own state from
    the trials it stored. The stage-1 and paper gains are enqueued trials either way. The
    engine's own CMA-ES with a start point and IPOP restarts is ``cma`` (:mod:`tuning.engine.cma`,
    not an Optuna sampler: its trials are recorded through a random sampler, like ``de``).
    ``trials`` (the restart's total) sizes TPE's start-up phase (:func:`startup_trials`).
    """
    cons = trial_constraints if constrained and not STORES_CONSTRAINTS else None
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=startup_trials(batch_size, trials),
                                          constraints_func=cons)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(batch_size, 16),
                                             constraints_func=cons)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=max(batch_size, 4),
                                            n_startup_trials=0, warn_independent_sampling=False)
    if name in ("random", "de", "cma"):
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {name!r}; allowed: tpe, cma, cmaes, random, de, nsga2")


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


def prepare_restarts(storage: optuna.storages.BaseStorage, study_name: str, space: SearchSpace,
                     initial: Sequence[tuple[str, np.ndarray]], n_objectives: int = 1,
                     restarts: int = 1, startup: int = 0, seed: int = 0) -> list[optuna.Study]:
    """:func:`prepare_study` for every restart (:func:`restart_names`): each restart is an
    independent study that starts from the same enqueued ``initial`` gains, then (``startup``
    > 0) from ``startup`` points drawn uniformly in the unit cube from the stream
    ``default_rng([seed, r])`` of restart r (origin ``startup``): the engine's CMA-ES starts at
    the best of them all, so restarts do not all begin in the basin nearest the paper's gains."""
    out = []
    for r, name in enumerate(restart_names(study_name, restarts)):
        drawn = space.from_unit(np.random.default_rng([int(seed), r]).uniform(size=(startup, space.size)))
        out.append(prepare_study(storage, name, space, [*initial, *(("startup", g) for g in drawn)],
                                 n_objectives))
    return out
