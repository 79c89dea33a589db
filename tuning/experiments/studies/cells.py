"""The study engine: cells, waves, the content-hash cache and the executors.

A study's unit of work is a *cell*: one point x controller x trajectory x artefact profile.
:func:`run_cell` evaluates it through the batched evaluator (:meth:`Scenario.lane_inputs`,
one compiled ``run_batch`` call per batch of lanes):

1. with ``gains.retune``: the tuning engine (:func:`tuning.engine.run_job`) re-tunes
   the gains at the point on the tuning seeds, starting from the paper's gains and from the
   gains tuned at the nearest point already done (both enqueued as the first trials);
2. the frozen paper gains and the re-tuned gains on the evaluation seeds, in ONE call of
   2 x S lanes (S lanes without re-tuning).

Cells are independent within a *wave*: wave 0 holds the points at the nominal value of each
grid axis, wave w the points w grid steps away, whose nearest tuned neighbour lies in wave
w - 1. Each cell is stored as ``<cache>/<hash>.json`` as soon as it finishes, the hash taken
over everything that defines it (resolved scenario, controller, gains, seeds, tuning budget,
start gains, package and engine versions, and the digest of the code that computes it:
:data:`CELL_CODE`): a killed study resumes where it stopped and an edited study
recomputes only the cells whose settings changed (and the re-tuned cells downstream of them).

Cells run in this process (``workers=1``), on a local process pool (``workers`` > 1) or on a
Dask distributed cluster (``scheduler="tcp://HOST:PORT"``); the numbers are the same.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym import __version__
from capri_gym.metrics import METRIC_NAMES
from capri_gym.provenance import git_commit, to_jsonable
from capri_gym.scenario import Scenario
from capri_gym.sources import code_digest
from tuning.engine import Budget, Job, prepare_restarts, restart_names, run_job
from tuning.experiments.studies.spec import Point, Retune, StudySpec
from tuning.objective import Objective
from tuning.space import SearchSpace
from tuning.storage import open_storage, parse_storage

__all__ = [
    "Cell",
    "CellTask",
    "RunStats",
    "run_cell",
    "plan_cells",
    "run_study_cells",
    "check_points",
    "point_scenario",
    "ENGINE_VERSION",
    "CELL_CODE",
    "log_run",
    "run_log",
    "tune_seeds_for",
]

CELL_CODE = ("tuning.experiments.studies.cells",)
"""The modules whose import closure computes a cell: their code digest is part of every cell
hash, so an edit to the simulator, a controller or the engine recomputes the cells."""

ENGINE_VERSION = 3
"""Bumped when a cell's computation changes meaning; part of every cell hash (2: the re-tuning
goes through the tuning engine, TPE's start-up phase sized to the cell's budget, tuning
seeds apart from the evaluation seeds; 3: restarts, each evaluated on the evaluation seeds)."""

_KEEP = tuple(m for m in METRIC_NAMES)


@dataclass(frozen=True)
class Cell:
    """One point x controller x trajectory x profile of a study (before it runs)."""

    point: Point
    controller: str
    trajectory: Any
    artefacts: str
    wave: int
    neighbour: Point | None
    overrides: dict[str, Any]

    @property
    def key(self) -> tuple[str, str, str, str]:
        """(point key, controller, trajectory, profile)."""
        return (self.point.key, self.controller, str(self.trajectory), self.artefacts)


@dataclass(frozen=True)
class CellTask:
    """What a worker needs to compute a cell (plain, picklable data).

    Attributes
    ----------
    overrides
        Dotted Scenario overrides (absolute values), profile and trajectory included.
    controller
        Registry name.
    frozen
        Gains spec of the frozen gains (``paper:1`` ...).
    seeds
        Evaluation seeds.
    retune
        Re-tuning settings, or ``None``.
    tune_seeds
        Tuning seeds.
    start
        Gains (table units) of the nearest tuned neighbour, enqueued after the paper's.
    name
        A name for the cell's Optuna study (its hash).
    """

    overrides: dict[str, Any]
    controller: str
    frozen: str
    seeds: tuple[int, ...]
    retune: Retune | None
    tune_seeds: tuple[int, ...]
    start: tuple[float, ...] | None
    name: str


@dataclass
class RunStats:
    """What :func:`run_study_cells` did: cells found in the cache, computed, wall time (s)."""

    total: int = 0
    cached: int = 0
    computed: int = 0
    computed_keys: list[tuple[str, str, str, str]] = field(default_factory=list)
    wall_s: float = 0.0


# ---- scenarios --------------------------------------------------------------------------------
def point_scenario(base: Scenario, overrides: Mapping[str, Any]) -> tuple[Scenario, dict[str, Any]]:
    """The scenario of a point and its overrides with relative values made absolute."""
    absolute: dict[str, Any] = {}
    for name, value in overrides.items():
        if isinstance(value, tuple) and len(value) == 2 and value[0] == "relative":
            absolute[name] = float(value[1]) * float(_field_value(base, name))
        else:
            absolute[name] = value
    return base.replace(**absolute), absolute


def _field_value(s: Scenario, name: str) -> Any:
    value = s.value(name) if name in s.fields() else None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"a relative axis needs a numeric scenario field; {name!r} is "
                         f"{'not one' if name not in s.fields() else repr(value)}")
    return value


def _base(spec: StudySpec, trajectory: Any, artefacts: str) -> Scenario:
    return Scenario().replace(artefacts=artefacts, trajectory=trajectory)


def _random(s: Scenario) -> bool:
    a = s.artefacts
    return any(a.random_stages) or a.mismatch is not None


def check_points(spec: StudySpec, points: Sequence[Point]) -> None:
    """Build every point's scenario for every trajectory and profile (strict validation)."""
    for traj in spec.trajectories:
        for art in spec.artefacts:
            base = _base(spec, traj, art)
            for p in points:
                try:
                    point_scenario(base, p.overrides)
                except ValueError as exc:
                    raise ValueError(f"study {spec.name!r}, point {p.key} {p.values}: {exc}") from None


# ---- planning -----------------------------------------------------------------------------------
def _anchors(spec: StudySpec, points: Sequence[Point]) -> dict[str, tuple[int, ...]]:
    """Per sweep, the grid index of the nominal value on each axis (0 when it is off-grid)."""
    out = {}
    for sweep in spec.sweeps:
        idx = []
        for a in sweep.axes:
            nom = spec.nominal.get(a.field)
            hit = [i for i, v in enumerate(a.values) if nom is not None and _same(v, nom)]
            idx.append(hit[0] if hit else 0)
        out[sweep.name] = tuple(idx)
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    return a == b


def _distance(p: Point, anchor: tuple[int, ...]) -> tuple[int, int]:
    d = [abs(i - a) for i, a in zip(p.index, anchor) if i >= 0]
    return (max(d, default=0), sum(d))


def _waves(spec: StudySpec, points: Sequence[Point]) -> dict[str, tuple[int, Point | None]]:
    """point key -> (wave, nearest point of the previous wave in its sweep)."""
    sampled = {s.name for s in spec.sweeps if s.design in ("morris", "sobol", "random")}
    anchors = _anchors(spec, points)
    out: dict[str, tuple[int, Point | None]] = {}
    for p in points:
        if p.sweep in sampled:
            out[p.key] = (0, None)
            continue
        d, _ = _distance(p, anchors[p.sweep])
        prev = [q for q in points if q.sweep == p.sweep and _distance(q, anchors[p.sweep])[0] == d - 1]
        near = min(prev, key=lambda q: sum(abs(i - j) for i, j in zip(p.index, q.index)), default=None)
        out[p.key] = (d, near)
    return out


def plan_cells(spec: StudySpec) -> list[Cell]:
    """Every cell of the study with its wave and neighbour (validates every scenario)."""
    points = spec.points()
    waves = _waves(spec, points)
    cells = []
    for traj in spec.trajectories:
        for art in spec.artefacts:
            base = _base(spec, traj, art)
            for p in points:
                try:
                    _, absolute = point_scenario(base, p.overrides)
                except ValueError as exc:
                    raise ValueError(f"study {spec.name!r}, point {p.key} {p.values}: {exc}") from None
                wave, near = waves[p.key]
                ov = {"artefacts": art, "trajectory": traj, **absolute}
                for c in spec.controllers:
                    cells.append(Cell(p, c, traj, art, wave, near, ov))
    return cells


def _task(spec: StudySpec, cell: Cell, start: np.ndarray | None) -> tuple[CellTask, str]:
    scenario = Scenario().replace(**cell.overrides)
    rnd = _random(scenario)
    seeds = spec.seeds if rnd else (0,)
    tune_seeds = () if spec.retune is None else tune_seeds_for(spec.seeds, spec.retune.seeds) if rnd else (0,)
    describe = {
        "engine": ENGINE_VERSION,
        "package": _version(),
        "code": code_digest(CELL_CODE),
        "scenario": cell.overrides,
        "controller": cell.controller,
        "frozen": spec.frozen,
        "seeds": list(seeds),
        "retune": None if spec.retune is None else asdict(spec.retune),
        "tune_seeds": list(tune_seeds),
        "start": None if start is None else [float(v) for v in start],
    }
    text = json.dumps(to_jsonable(describe), sort_keys=True, default=str)
    digest = hashlib.sha256(text.encode()).hexdigest()
    task = CellTask(
        dict(cell.overrides),
        cell.controller,
        spec.frozen,
        tuple(seeds),
        spec.retune,
        tune_seeds,
        None if start is None else tuple(float(v) for v in start),
        f"{spec.name}-{digest[:16]}",
    )
    return task, digest


def tune_seeds_for(evaluation: tuple[int, ...], n: int) -> tuple[int, ...]:
    """``n`` tuning seeds after every evaluation seed: a cell is re-tuned on seeds it is never
    evaluated on (a deterministic profile has one seed, 0, for both: nothing random to hold out)."""
    start = max(evaluation) + 1
    return tuple(range(start, start + n))


def _version() -> str:
    return __version__


# ---- one cell -----------------------------------------------------------------------------------
def _metrics_lists(m: Mapping[str, np.ndarray], lanes: slice) -> dict[str, list]:
    return {k: to_jsonable(np.asarray(m[k])[lanes]) for k in _KEEP if k in m}


def run_cell(task: CellTask) -> dict[str, Any]:
    """Compute one cell (runs in a worker): re-tune if asked, then evaluate on the seeds.

    Returns
    -------
    dict
        JSON-ready: ``frozen`` and ``retuned`` ({gains, metrics per seed}; ``retuned`` is the
        restart with the best tuning objective), ``restarts`` (with ``retune.restarts`` > 1:
        every restart's gains, tuning objective and metrics per seed, the winner included),
        ``tuning`` (trials, best objective, origin of the best), ``wall_s``.
    """
    t0 = time.perf_counter()
    scenario = Scenario().replace(**task.overrides)
    ctrl = scenario.controller(task.controller)
    frozen = ctrl.gains(task.frozen, scenario.paper_trajectory, False)
    sets = [frozen]
    tuning: dict[str, Any] | None = None
    restarts: list[tuple[np.ndarray, float]] = []
    if task.retune is not None:
        restarts, tuning = _retune(scenario, task)
        sets += [g for g, _ in restarts]
    S = len(task.seeds)
    G = np.repeat(np.array(sets), S, axis=0)
    seeds = np.tile(np.asarray(task.seeds, dtype=np.int64), len(sets))
    lanes = scenario.lane_inputs(ctrl, G, seeds, check_bounds=False)
    m = _metrics(scenario, lanes.run())

    def entry(i: int) -> dict[str, Any]:
        return {"gains": ctrl.spec.as_dict(sets[i]), "metrics": _metrics_lists(m, slice(i * S, (i + 1) * S))}

    out: dict[str, Any] = {"seeds": list(task.seeds), "frozen": entry(0)}
    if restarts:
        winner = int(np.argmin([v for _, v in restarts]))
        out["retuned"] = entry(1 + winner)
        if len(restarts) > 1:
            out["restarts"] = [{**entry(1 + i), "tuning_objective": v} for i, (_, v) in enumerate(restarts)]
    out["tuning"] = tuning
    out["wall_s"] = time.perf_counter() - t0
    return out


def _metrics(scenario: Scenario, res: Any) -> dict[str, np.ndarray]:
    """Metrics of a batch of the scenario (its period, window and current limits)."""
    return scenario.metrics(res.err, res.cmd, res.status, res.t_end)


def _retune(scenario: Scenario, task: CellTask) -> tuple[list[tuple[np.ndarray, float]], dict[str, Any]]:
    """Re-tune at the point through the tuning engine (:func:`tuning.engine.run_job`), from
    the frozen gains and the nearest tuned neighbour (enqueued in every restart).

    Returns
    -------
    list of (gains, tuning objective), one per restart; the tuning record.
    """
    import optuna

    r = task.retune
    assert r is not None
    ctrl = scenario.controller(task.controller)
    space = SearchSpace.from_spec(ctrl.spec)

    def evaluate(gains: np.ndarray, seeds: np.ndarray) -> Mapping[str, np.ndarray]:
        return _metrics(scenario, scenario.lane_inputs(ctrl, gains, seeds, check_bounds=False).run())

    objective = Objective(evaluate, task.tune_seeds, scenario.sim.T, r.objective)
    frozen = ctrl.gains(task.frozen, scenario.paper_trajectory, False)
    initial = [(task.frozen, frozen)]
    if task.start is not None and not np.allclose(space.clip(np.array(task.start)), space.clip(frozen)):
        initial.append(("neighbour", np.array(task.start)))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if r.storage is None:
        spec, storage = None, optuna.storages.InMemoryStorage()
    else:
        spec = parse_storage(r.storage)
        storage = open_storage(spec)
    studies = prepare_restarts(storage, task.name, space, initial, 1, r.restarts)
    left = tuple(max(0, r.trials - len(s.get_trials(deepcopy=False))) for s in studies)
    if any(left):
        job = Job(objective, space, spec, task.name, r.sampler, 0, r.batch_size, restarts=r.restarts,
                  trials=r.trials)
        run_job(job, Budget(left), storage=storage)
    out, info = [], []
    for name in restart_names(task.name, r.restarts):
        study = optuna.load_study(study_name=name, storage=storage)
        best = study.best_trial
        out.append((space.vector(best.params), float(best.value)))
        info.append({
            "trials": len(study.trials),
            "best_objective": float(best.value),
            "origin": best.user_attrs.get("origin", r.sampler),
            "start_objectives": {
                t.user_attrs.get("origin"): t.value
                for t in study.trials
                if t.user_attrs.get("origin") in (task.frozen, "neighbour")
            },
        })
    winner = int(np.argmin([v for _, v in out]))
    record = {**info[winner], "restart": winner}
    if r.restarts > 1:
        record["restarts"] = info
    return out, record


# ---- the cache and the executors ----------------------------------------------------------------
def _read(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _write(path: Path, data: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(to_jsonable(data)) + "\n")
    os.replace(tmp, path)


class _Local:
    """Cells in this process (workers = 1) or on a spawn process pool."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool: ProcessPoolExecutor | None = None
        if workers > 1:
            import multiprocessing

            threads = max(1, (os.cpu_count() or 1) // workers)
            old = os.environ.get("NUMBA_NUM_THREADS")
            os.environ["NUMBA_NUM_THREADS"] = str(threads)
            try:
                self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
            finally:
                if old is None:
                    os.environ.pop("NUMBA_NUM_THREADS", None)
                else:
                    os.environ["NUMBA_NUM_THREADS"] = old

    def map(self, tasks: Sequence[CellTask]) -> Iterable[tuple[int, dict[str, Any]]]:
        if self.pool is None:
            for i, t in enumerate(tasks):
                yield i, run_cell(t)
            return
        futures = {self.pool.submit(run_cell, t): i for i, t in enumerate(tasks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield futures[f], f.result()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


class _Dask:
    """Cells as tasks of a Dask distributed cluster."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ValueError(
                "--scheduler needs the 'distributed' package; allowed: pip install 'capri-gym[dask]'"
            ) from None
        try:
            self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {address!r}: no Dask scheduler answered ({exc})") from None

    def map(self, tasks: Sequence[CellTask]) -> Iterable[tuple[int, dict[str, Any]]]:
        from distributed import as_completed

        futures = self.client.map(run_cell, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f.result()

    def close(self) -> None:
        self.client.close()


def run_study_cells(
    spec: StudySpec,
    cache: Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    on_cell: Callable[[Cell, dict[str, Any]], None] | None = None,
) -> tuple[list[tuple[Cell, dict[str, Any]]], RunStats]:
    """Run (or read from the cache) every cell of ``spec``, wave by wave.

    Parameters
    ----------
    spec
        The validated study.
    cache
        Folder of the cell files (``<hash>.json``).
    workers
        Local processes (1 = this process).
    scheduler
        Address of a Dask scheduler; replaces the local pool.
    progress
        Show a progress bar (cells and points done, time left).
    on_cell
        Called after each computed cell has been stored.

    Returns
    -------
    (cells, stats)
        Every cell with its result, and what was cached or computed.
    """
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    cells = plan_cells(spec)
    stats = RunStats(total=len(cells))
    results: dict[tuple, dict[str, Any]] = {}
    n_points = len({c.point.key for c in cells})
    bar = tqdm(
        total=len(cells),
        desc=f"study {spec.name}",
        unit="cell",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=0.5,
    )
    runner: _Local | _Dask = _Dask(scheduler) if scheduler else _Local(workers)

    def points_done() -> int:
        by_point: dict[str, int] = {}
        for c in cells:
            by_point[c.point.key] = by_point.get(c.point.key, 0) + (c.key in results)
        per = len(cells) // max(n_points, 1)
        return sum(v == per for v in by_point.values())

    try:
        for wave in sorted({c.wave for c in cells}):
            todo: list[tuple[Cell, CellTask, Path]] = []
            same: dict[Path, list[Cell]] = {}  # cells with one hash (the same settings) run once
            for c in (c for c in cells if c.wave == wave):
                start = None
                if spec.retune is not None and c.neighbour is not None:
                    nkey = (c.neighbour.key, c.controller, str(c.trajectory), c.artefacts)
                    start = np.array(list(results[nkey]["retuned"]["gains"].values()))
                task, digest = _task(spec, c, start)
                path = cache / f"{digest}.json"
                hit = _read(path)
                if hit is not None:
                    results[c.key] = hit
                    stats.cached += 1
                    bar.update(1)
                elif path in same:
                    same[path].append(c)
                else:
                    same[path] = [c]
                    todo.append((c, task, path))
            for i, res in runner.map([t for _, t, _ in todo]):
                _, _, path = todo[i]
                _write(path, res)
                for c in same[path]:
                    results[c.key] = res
                    stats.computed += 1
                    stats.computed_keys.append(c.key)
                bar.update(len(same[path]))
                bar.set_postfix(points=f"{points_done()}/{n_points}", refresh=False)
                if on_cell is not None:
                    on_cell(c, res)
    finally:
        runner.close()
        bar.close()
    stats.wall_s = time.perf_counter() - t0
    _log_run(cache, stats)
    return [(c, results[c.key]) for c in cells], stats


def _log_run(cache: Path, stats: RunStats) -> None:
    """Append this invocation to ``<cache>/runs.jsonl`` (the wall time of the runs that
    computed the cells, for the report)."""
    log_run(cache, cells=stats.total, computed=stats.computed, cached=stats.cached,
            wall_s=round(stats.wall_s, 1))


def log_run(cache: Path, **fields: Any) -> None:
    """Append one line to ``<cache>/runs.jsonl``: the UTC time, ``fields``, the git commit."""
    import datetime

    cache.mkdir(parents=True, exist_ok=True)
    line = {"time_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            **fields, "git": git_commit()}
    with (cache / "runs.jsonl").open("a") as fh:
        fh.write(json.dumps(line) + "\n")


def run_log(cache: Path) -> list[dict[str, Any]]:
    """The invocations recorded in ``<cache>/runs.jsonl`` (oldest first)."""
    path = cache / "runs.jsonl"
    if not path.is_file():
        return []
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
