"""CMA-ES on the unit cube of a search space, with IPOP restarts, resumable from its study.

Optuna's ``CmaEsSampler`` deprecated its start point, its step size and its restart strategy
(4.4 and 4.9), the three things a tuner that starts from the paper's gains needs. The engine
therefore runs the ``cmaes`` library's :class:`cmaes.CMA` itself (the library Optuna's
sampler wraps) and records every evaluation as a trial of the study, like scipy DE:

- the first run of a lane starts at the best completed trial (the enqueued stage-1 or paper
  gains) with step ``sigma0`` (unit-cube coordinates; log-scaled gains are uniform in their
  logarithm there, :meth:`tuning.space.SearchSpace.to_unit`);
- when CMA-ES has converged (:meth:`cmaes.CMA.should_stop`), the lane restarts at a uniform
  random point with twice the population (IPOP-CMA-ES, Auger and Hansen 2005);
- after each generation the optimiser's state (``pickle``, base64) is a user attribute of
  the study, so a killed run resumes with the generation it was on, its random state included:
  ``cmaes.CMA`` leaves its generator out of its pickle (an unpickled one samples from fresh OS
  entropy), so the generator's state is stored beside it and put back on load.
"""

from __future__ import annotations

import base64
import pickle
from dataclasses import dataclass

import numpy as np
import optuna

__all__ = ["CmaLane", "STATE_ATTR", "default_popsize"]

STATE_ATTR = "capri:cma_state"
"""Study user attribute holding the lane's pickled state."""


def _cma(mean: np.ndarray, sigma: float, seed: int, popsize: int) -> object:
    """A :class:`cmaes.CMA` run on the unit cube."""
    import cmaes

    return cmaes.CMA(mean=np.clip(np.asarray(mean, dtype=float), 1e-6, 1 - 1e-6), sigma=sigma,
                     bounds=np.tile([0.0, 1.0], (len(mean), 1)), seed=int(seed) % 2**31,
                     population_size=popsize)


def default_popsize(dim: int) -> int:
    """CMA-ES's default population, 4 + floor(3 ln n) (Hansen's tutorial)."""
    return 4 + int(3 * np.log(dim))


@dataclass
class CmaLane:
    """One restart's CMA-ES (with its IPOP restarts inside) on the unit cube of ``dim`` gains.

    Attributes
    ----------
    optimizer
        The current :class:`cmaes.CMA` run.
    runs
        IPOP runs started so far (1 = the first).
    rng
        Draws the start points of IPOP restarts.
    sigma0
        Initial step of every run (unit-cube coordinates).
    """

    optimizer: object
    runs: int
    rng: np.random.Generator
    sigma0: float

    @classmethod
    def start(cls, mean: np.ndarray, seed: int, sigma0: float = 0.25, popsize: int | None = None) -> CmaLane:
        """A new lane at ``mean`` (unit cube), seeded."""
        opt = _cma(mean, sigma0, seed, popsize or default_popsize(len(mean)))
        return cls(opt, 1, np.random.default_rng([int(seed), 1]), sigma0)

    @property
    def popsize(self) -> int:
        """Population of the current run (one generation = one batch)."""
        return int(self.optimizer.population_size)

    def ask(self, k: int) -> np.ndarray:
        """(k, dim) candidates of the current generation (k <= popsize)."""
        return np.array([self.optimizer.ask() for _ in range(k)])

    def tell(self, points: np.ndarray, values: np.ndarray) -> None:
        """Finish a generation with ``popsize`` evaluated points, restarting (IPOP) when
        converged. A partial generation (the budget's last) is not told."""
        if len(points) != self.popsize:
            return
        self.optimizer.tell([(np.asarray(p), float(v)) for p, v in zip(points, values)])
        if self.optimizer.should_stop():  # IPOP: a random start, twice the population
            self.runs += 1
            self.optimizer = _cma(self.rng.uniform(0.05, 0.95, self.optimizer.dim), self.sigma0,
                                  int(self.rng.integers(2**31)), 2 * self.popsize)

    def state(self) -> str:
        """The state now, as the text :meth:`save` stores (taken at once: the lane goes on)."""
        sampler = self.optimizer._rng.get_state()  # not in cmaes.CMA's own pickle
        blob = pickle.dumps((self.optimizer, sampler, self.runs, self.rng, self.sigma0))
        return base64.b64encode(blob).decode("ascii")

    def save(self, study: optuna.Study, state: str | None = None) -> None:
        """Store the state (or one taken earlier by :meth:`state`) as the study's user
        attribute :data:`STATE_ATTR`."""
        study.set_user_attr(STATE_ATTR, self.state() if state is None else state)

    @classmethod
    def load(cls, study: optuna.Study) -> CmaLane | None:
        """The state stored in ``study`` (``None``: no generation was told yet)."""
        text = study.user_attrs.get(STATE_ATTR)
        if not text:
            return None
        optimizer, sampler, runs, rng, sigma0 = pickle.loads(base64.b64decode(text))
        optimizer._rng.set_state(sampler)
        return cls(optimizer, runs, rng, sigma0)
