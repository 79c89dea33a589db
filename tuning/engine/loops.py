"""The optimisation loops: rounds of batch ask/tell over the restarts' studies (Optuna
samplers and the engine's CMA-ES), the background writer, scipy DE + polish.

Every loop records its evaluations as trials of its restart's study; enqueued trials go first.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from tuning.engine.cma import CmaLane
from tuning.engine.setup import STORES_CONSTRAINTS, Budget
from tuning.objective import Objective, ObjectiveResult
from tuning.space import SearchSpace
from tuning.storage import WORKER, add_trials

__all__ = ["OnBatch", "CmaStart", "Heartbeat", "optimize", "optimize_de", "best_unit_points"]

OnBatch = Callable[[int, Sequence[float]], None]
"""Called after each round with (trials told, their single-objective costs: empty for several
objectives). The caller keeps the best so far: reading it back from the storage every round
would read every trial through the ORM, O(trials) per round."""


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
        self.flush_later()()

    def flush_later(self) -> Callable[[], None]:
        """The trials told since the last flush, taken now; adding them to the study is the
        returned call (the engine's writer makes it in the background)."""
        trials = self.memory.get_trials(deepcopy=False)[self._copied:]
        self._copied += len(trials)
        study = self.study
        return lambda: add_trials(study, trials)


_FINISHED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
_WAITING = (TrialState.WAITING,)


def _tell(target: optuna.Study, trial: optuna.Trial, cost: Any, crit: dict) -> None:
    trial.set_user_attr("criteria", crit)
    if STORES_CONSTRAINTS:
        for i, c in enumerate(crit.get("constraints", ())):
            trial.set_constraint(f"c{i}", c)
    target.tell(trial, cost.tolist() if np.ndim(cost) else float(cost))


def _single(costs: Any) -> list[float]:
    c = np.asarray(costs, dtype=float)
    return c.tolist() if c.ndim == 1 else []


class _Lane:
    """One restart inside a round: its study, and where it samples from (Optuna, possibly
    on an in-memory mirror, or the engine's CMA-ES)."""

    def __init__(self, study: optuna.Study, restart: int, sampler: Callable[[], Any] | None,
                 cma: CmaStart | None) -> None:
        self.study, self.restart, self.done = study, restart, 0
        self._sampler, self._cma_start = sampler, cma
        self.mirror: _Mirror | None = None
        self.cma: CmaLane | None = None
        self.pending: list[Any] = []
        self.kind = ""
        # enqueued trials exist only from the study's preparation or a recovery at start, so
        # they are counted once (reading the study every round costs O(trials) on SQLite)
        self.waiting = len(study.get_trials(deepcopy=False, states=_WAITING))

    def ask(self, k: int, space: SearchSpace, distributions: dict) -> np.ndarray:
        """``k`` (or, for CMA-ES, at most a generation of) gain vectors to evaluate now."""
        waiting = self.waiting
        if waiting or (self._sampler is None and self._cma_start is None):
            # the enqueued trials first, from the study (with an Optuna sampler the rest of
            # the batch too, as the study's own sampler draws it); CMA-ES starts after them
            self.kind = "study"
            n = min(k, waiting) if self._cma_start is not None and waiting else k
            self.pending = [_ask(self.study, distributions) for _ in range(n)]
            self.waiting = max(0, waiting - n)
            return np.array([space.vector(t.params) for t in self.pending])
        if self._cma_start is not None:
            if self.cma is None:
                self.cma = CmaLane.load(self.study) or self._cma_start(self.study)
            self.kind = "cma"
            self.pending = list(self.cma.ask(min(k, self.cma.popsize)))
            return space.from_unit(np.array(self.pending))
        if self.mirror is None:
            self.mirror = _Mirror(self.study, self._sampler())
        self.kind = "mirror"
        self.pending = [_ask(self.mirror.memory, distributions) for _ in range(k)]
        return np.array([space.vector(t.params) for t in self.pending])

    def tell(self, gains: np.ndarray, costs: np.ndarray, criteria: Sequence[dict],
             space: SearchSpace, distributions: dict) -> Callable[[], None] | None:
        """Tell the evaluated batch to the sampler; returns what is left to write to the study
        (the trials, then the CMA-ES state), or ``None`` when it is written already."""
        self.done += len(gains)
        if self.kind == "cma":
            trials = [optuna.trial.create_trial(params=space.params(g), distributions=distributions,
                                                value=float(c), user_attrs={"criteria": cr,
                                                                            "origin": f"cma:{self.cma.runs}"})
                      for g, c, cr in zip(gains, costs, criteria)]
            self.cma.tell(np.array(self.pending), costs)
            state, lane, study = self.cma.state(), self.cma, self.study

            def write() -> None:
                add_trials(study, trials)
                lane.save(study, state)

            return write
        target = self.mirror.memory if self.kind == "mirror" else self.study
        for trial, cost, crit in zip(self.pending, costs, criteria):
            _tell(target, trial, cost, crit)
        return self.mirror.flush_later() if self.kind == "mirror" else None


class _Writer:
    """Writes each round's trials to the study storage in one background thread while the
    next round is evaluated.

    On SQLite, Optuna's ``add_trial`` costs about 20 ms of ORM work per trial (profile of the
    main job: 11 s of 35 s for 512 trials), as long as the simulation of a 16-trial batch. The
    simulation threads release the GIL, so the writes overlap them. Rounds are written in
    order, one at a time: a killed run loses at most the round being written and the round
    being evaluated; its CMA-ES state is stored after the trials it has seen.
    """

    def __init__(self, enabled: bool) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="capri-writer") if enabled else None
        self._future: Any = None

    def submit(self, jobs: Sequence[Callable[[], None]]) -> None:
        """Write ``jobs`` (in order) after the previous round's."""
        if not jobs:
            return
        if self._pool is None:
            for job in jobs:
                job()
            return
        self.wait()

        def run() -> None:
            for job in jobs:
                job()

        self._future = self._pool.submit(run)

    def wait(self) -> None:
        """Until every round is written (re-raises a write's error)."""
        if self._future is not None:
            future, self._future = self._future, None
            future.result()

    def close(self) -> None:
        """Wait, then stop the thread."""
        try:
            self.wait()
        finally:
            if self._pool is not None:
                self._pool.shutdown()


CmaStart = Callable[[optuna.Study], CmaLane]
"""Starts a restart's CMA-ES lane from its study (at the best completed trial)."""


def optimize(studies: optuna.Study | Sequence[optuna.Study], objective: Objective, space: SearchSpace,
             budget: Budget, batch_size: int, on_batch: OnBatch | None = None, heartbeat: bool = False,
             in_memory: Sequence[Callable[[], optuna.samplers.BaseSampler]] | None = None,
             cma: Sequence[CmaStart] | None = None, background: bool = False) -> int:
    """Rounds of batch ask/tell over every restart's study until the budget ends; returns the
    number of trials told.

    In each round every restart with budget left asks its batch, and ALL of them are
    evaluated in one call of the objective (restarts x batch x seeds lanes), then told.
    Enqueued trials are asked from the study itself; after them a restart samples with
    ``in_memory[r]()`` from an in-memory mirror of its study (:class:`_Mirror`; a sampler
    serves one study only, hence the factory), or with its CMA-ES lane (``cma[r]``, one
    generation per batch); with neither, from the study (shared storages, where the other
    workers' trials must be seen). ``background``: write each round's trials in a background
    thread while the next round is evaluated (:class:`_Writer`; a study one process owns).
    """
    studies = [studies] if isinstance(studies, optuna.Study) else list(studies)
    distributions = space.distributions()
    lanes = [_Lane(s, r, None if in_memory is None else in_memory[r], None if cma is None else cma[r])
             for r, s in enumerate(studies)]
    writer = _Writer(background)
    try:
        return _rounds(lanes, writer, objective, space, budget, batch_size, on_batch, heartbeat,
                       distributions, studies)
    finally:
        writer.close()


def _rounds(lanes: Sequence[_Lane], writer: _Writer, objective: Objective, space: SearchSpace,
            budget: Budget, batch_size: int, on_batch: OnBatch | None, heartbeat: bool, distributions: dict,
            studies: Sequence[optuna.Study]) -> int:
    while True:
        asked: list[tuple[_Lane, np.ndarray]] = []
        for lane in lanes:
            k = budget.next_batch(lane.done, batch_size, lane.restart)
            if k <= 0:
                continue
            if heartbeat:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    optuna.storages.fail_stale_trials(lane.study)
            asked.append((lane, lane.ask(k, space, distributions)))
        if not asked:
            break
        gains = np.concatenate([g for _, g in asked])
        trials = [t for lane, _ in asked if lane.kind != "cma" for t in lane.pending]
        with Heartbeat(studies[0], trials, heartbeat):
            result = objective(gains)
        i, writes = 0, []
        for lane, g in asked:
            n = len(g)
            write = lane.tell(g, np.asarray(result.costs[i:i + n]), result.criteria[i:i + n], space,
                              distributions)
            if write is not None:
                writes.append(write)
            i += n
        writer.submit(writes)
        if on_batch is not None:
            on_batch(len(gains), _single(result.costs))
    return sum(lane.done for lane in lanes)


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
        add_trials(study, [
            optuna.trial.create_trial(params=space.params(g), distributions=distributions, value=float(c),
                                      user_attrs={"criteria": cr, "worker": WORKER, "origin": origin})
            for g, c, cr in zip(gains, result.costs, result.criteria)])
        done += len(gains)
        if on_batch is not None:
            on_batch(len(gains), _single(result.costs))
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
