"""The optimisation loops on one study: batch ask/tell (Optuna samplers), scipy DE + polish.

Every loop records its evaluations as trials of the study; enqueued trials go first.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np
import optuna
from optuna.trial import TrialState

from tuning.objective import Objective, ObjectiveResult
from tuning.space import SearchSpace
from tuning.storage import WORKER
from tuning.study.setup import STORES_CONSTRAINTS, Budget

__all__ = ["OnBatch", "Heartbeat", "optimize", "optimize_de", "best_unit_points"]

OnBatch = Callable[[int, optuna.Study], None]
"""Called after each batch with (trials told, the study they went to)."""


class Heartbeat:
    """Records heartbeats of a batch of running trials while it is evaluated (the batch
    ask/tell loop runs outside ``Study.optimize``, whose heartbeat thread handles one trial)."""

    def __init__(self, study: optuna.Study, trials: Sequence[optuna.Trial], enabled: bool) -> None:
        storage = study._storage
        self._interval = storage.get_heartbeat_interval() if enabled else None
        self._storage, self._ids = storage, [t._trial_id for t in trials]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _beat(self) -> None:
        while True:
            for trial_id in self._ids:
                self._storage.record_heartbeat(trial_id)
            if self._stop.wait(self._interval):
                return

    def __enter__(self) -> Heartbeat:
        if self._interval:
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def _ask(study: optuna.Study, distributions: dict) -> optuna.Trial:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Heartbeat of storage")
        trial = study.ask(distributions)
    trial.set_user_attr("worker", WORKER)
    return trial


class _Mirror:
    """An in-memory copy of a study that the loop samples from; each batch is then copied in.

    Optuna's samplers read every trial of the study at each ``ask``; on SQLite that read goes
    through the ORM and cost three times the batch's simulation (py-spy profile of ``tune
    --sampler cmaes``, issue 5). Sampling from an in-memory copy removes it. The copy starts
    with the study's finished trials and the batch's told trials are added to the study right
    after its ``tell`` (one ``add_trials``), so a killed run loses only its running batch, as
    before. Only for a study that one process owns (SQLite); shared storages keep the direct
    loop, where the other workers' trials must be seen.
    """

    def __init__(self, study: optuna.Study, sampler: optuna.samplers.BaseSampler) -> None:
        self.study = study
        self.memory = optuna.create_study(storage=optuna.storages.InMemoryStorage(),
                                          sampler=sampler, directions=study.directions)
        self.memory.add_trials(study.get_trials(deepcopy=False, states=_FINISHED))
        self._copied = len(self.memory.get_trials(deepcopy=False))

    def flush(self) -> None:
        """Add the trials told since the last flush to the study."""
        trials = self.memory.get_trials(deepcopy=False)[self._copied:]
        self.study.add_trials(trials)
        self._copied += len(trials)


_FINISHED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
_WAITING = (TrialState.WAITING,)


def optimize(study: optuna.Study, objective: Objective, space: SearchSpace, budget: Budget,
             batch_size: int, on_batch: OnBatch | None = None, heartbeat: bool = False,
             in_memory: Callable[[], optuna.samplers.BaseSampler] | None = None) -> int:
    """Batch ask/tell until the budget ends; returns the number of trials told.

    ``in_memory``: a sampler factory; once no enqueued trial waits in the study (those are
    asked from the study itself), sample with a new sampler from an in-memory mirror of the
    study (:class:`_Mirror`). A sampler serves one study only, hence the factory.
    """
    distributions = space.distributions()
    done = 0
    mirror: _Mirror | None = None
    while (k := budget.next_batch(done, batch_size)) > 0:
        if heartbeat:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
        if in_memory is not None and mirror is None and not study.get_trials(deepcopy=False,
                                                                             states=_WAITING):
            mirror = _Mirror(study, in_memory())
        target = study if mirror is None else mirror.memory
        trials = [_ask(target, distributions) for _ in range(k)]
        gains = np.array([space.vector(t.params) for t in trials])
        with Heartbeat(study, trials, heartbeat):
            result = objective(gains)
        for trial, cost, crit in zip(trials, result.costs, result.criteria):
            trial.set_user_attr("criteria", crit)
            if STORES_CONSTRAINTS:
                for i, c in enumerate(crit.get("constraints", ())):
                    trial.set_constraint(f"c{i}", c)
            target.tell(trial, cost.tolist() if np.ndim(cost) else float(cost))
        if mirror is not None:
            mirror.flush()
        done += k
        if on_batch is not None:
            on_batch(k, target)
    return done


class _Stop(Exception):
    """The budget ended inside scipy."""


def best_unit_points(study: optuna.Study, space: SearchSpace, n: int) -> np.ndarray:
    """Unit-cube coordinates of the best ``n`` distinct completed trials (best first; none for
    a multi-objective study)."""
    if len(study.directions) > 1:
        return np.empty((0, space.size))
    trials = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.value)
    points: list[np.ndarray] = []
    for t in trials:
        u = space.to_unit(space.vector(t.params))
        if not any(np.allclose(u, p) for p in points):
            points.append(u)
        if len(points) == n:
            break
    return np.array(points).reshape(-1, space.size)


def optimize_de(study: optuna.Study, objective: Objective, space: SearchSpace, budget: Budget,
                popsize: int, polish: str, polish_fraction: float, seed: int,
                on_batch: OnBatch | None = None) -> int:
    """Enqueued trials, then scipy DE (vectorized) and a local polish; returns trials added."""
    from scipy.optimize import differential_evolution, minimize

    waiting = len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
    done = optimize(study, objective, space, Budget(min(waiting, budget.trials or waiting), budget.seconds,
                                                    budget.start), max(waiting, 1), on_batch)
    distributions = space.distributions()
    G, npop = space.size, popsize * space.size
    seconds = budget.seconds
    de_end = None if seconds is None else budget.start + (1 - polish_fraction) * seconds
    left = None if budget.trials is None else budget.trials - done
    n_polish = None if left is None else int(round(polish_fraction * left))

    def evaluate(gains: np.ndarray, origin: str, limit: int | None, deadline: float | None) -> np.ndarray:
        nonlocal done
        if (limit is not None and done + len(gains) > limit) or (deadline and time.monotonic() > deadline):
            raise _Stop
        result: ObjectiveResult = objective(gains)
        study.add_trials([
            optuna.trial.create_trial(params=space.params(g), distributions=distributions, value=float(c),
                                      user_attrs={"criteria": cr, "worker": WORKER, "origin": origin})
            for g, c, cr in zip(gains, result.costs, result.criteria)])
        done += len(gains)
        if on_batch is not None:
            on_batch(len(gains), study)
        return result.costs

    total = None if budget.trials is None else budget.trials
    de_limit = None if total is None else total - (n_polish or 0)
    if de_limit is None or de_limit - done >= npop:
        maxiter = 10**6 if de_limit is None else max(0, (de_limit - done) // npop - 1)
        best = best_unit_points(study, space, npop)
        init: str | np.ndarray = best if len(best) == npop else "latinhypercube"
        x0 = best[0] if len(best) and isinstance(init, str) else None
        try:
            differential_evolution(lambda U: evaluate(space.from_unit(U.T), "de", de_limit, de_end),
                                   [(0.0, 1.0)] * G, vectorized=True, updating="deferred",
                                   polish=False, maxiter=maxiter, popsize=popsize, init=init, x0=x0,
                                   seed=seed, tol=0.0)
        except _Stop:
            pass
    start = best_unit_points(study, space, 1)
    if len(start) and (total is None or done < total):
        method = "Powell" if polish == "powell" else "Nelder-Mead"
        end = None if seconds is None else budget.start + seconds

        def fun(u: np.ndarray) -> float:
            return float(evaluate(space.from_unit(u)[None, :], "polish", total, end)[0])

        try:
            minimize(fun, start[0], method=method, bounds=[(0.0, 1.0)] * G,
                     options={"maxfev": 10**9 if total is None else total - done, "xtol": 1e-4})
        except _Stop:
            pass
    return done
