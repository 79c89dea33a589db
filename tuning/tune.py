"""One ``tune`` run: stage 1 (pole placement), stage 2 (the study), stage 3 (transfer).

:func:`tune` tunes one controller on one trajectory and writes its run directory
``<out>/<controller>/traj<N>/<run-id>/``:

=================  ===========================================================================
``config.json``    the resolved configuration (tuning settings, search space, seeds, setting)
``command.txt``    every command line that ran in this directory, with its time
``provenance.json`` package version, git commit, library versions, host, seeds
``study.db``       the Optuna study (SQLite; ``journal.log`` with ``--workers``)
``trials.csv``     every trial: gains, objective, criteria
``best.json``      named gains, ``objective``, each criterion, ``paper_objective``, both on
                   held-out noise seeds, the search ``bounds`` and the gains ``at_bounds``
``transfer.json``  the transfer matrix (frozen gains on every trajectory, the tuning one first)
``summary.md``     the run in words and tables (written by :mod:`tuning.summary`)
``*.png``          history, transfer heatmap, time series of tuned vs paper gains
=================  ===========================================================================

``cfg.trials`` is the study's target total: a rerun completes what is missing, ``more``
adds trials beyond what is stored (:func:`plan_budget`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import importlib.util
import json
import multiprocessing
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from capri_gym import _numba_cache
from capri_gym.artefacts import get_profile
from capri_gym.controllers import Controller, controller_entry, get_controller
from capri_gym.provenance import provenance, write_json
from capri_gym.scenario import Scenario
from capri_gym.sim import SimConfig
from capri_gym.trajectories import make_reference, paper_trajectory
from tuning import report
from tuning.config import TuneConfig
from tuning.engine import Budget, Job, prepare_restarts, run_study
from tuning.evaluator import CompileAhead, Setting
from tuning.objective import Objective
from tuning.restarts import plot_restarts, restart_bests, restart_spread
from tuning.space import SearchSpace
from tuning.storage import (
    StorageSpec,
    check_nothing_lost,
    check_study_file,
    exclusive,
    parse_storage,
    run_lock,
)
from tuning.transfer import traj_label, transfer_matrix

__all__ = ["tune", "RunResult", "best_tail", "resolve_traj", "make_setting", "paper_gains", "stage1_gains",
           "stage1_line", "storage_for", "evaluate_gains", "write_command", "plan_budget", "n_complete",
           "make_job"]


COMPILE_NOTICE = ("compiling the simulation kernels (first run only: about 15 s for the fast and exact "
                  "lane kernels on a 2-core machine; later runs load them from the cache in seconds)")
"""Said before the first batch when the numba cache holds no compiled core yet."""


@dataclass
class RunResult:
    """What a run produced (also written to its directory).

    Attributes
    ----------
    run_dir
        The run directory.
    best
        Content of ``best.json``.
    transfer
        {traj label: {gain set: cell}} (empty without transfer trajectories).
    trials_added
        Trials told in this invocation.
    stage1
        The stage-1 report (pole placement), as in ``config.json``.
    """

    run_dir: Path
    best: dict[str, Any]
    transfer: dict[str, Any] = field(default_factory=dict)
    trials_added: int = 0
    stage1: dict[str, Any] = field(default_factory=dict)


def resolve_traj(text: Any) -> int | str:
    """``"1"``/``1`` .. ``3`` -> int; an existing user trajectory file -> its path.

    Raises
    ------
    ValueError
        Anything else, naming the value and what is allowed.
    """
    n = paper_trajectory(text) if isinstance(text, (int, np.integer, str)) else None
    if n is not None:
        return n
    s = str(text).strip()
    if Path(s).suffix.lower() in (".yaml", ".yml", ".json") and Path(s).is_file():
        make_reference(s)
        return s
    raise ValueError(f"unknown trajectory {text!r}; allowed: 1, 2, 3 or a user trajectory file "
                     f"(.yaml/.json)")


def make_setting(controller: str | Controller, traj: Any, cfg: TuneConfig,
                 core: str | None = None) -> Setting:
    """The controller on ``traj`` with the configured artefacts, sampling and ``--set``
    overrides (``cfg.scenario``), on ``core`` (default: the search core ``cfg.core``; reported
    numbers use ``cfg.report_core``)."""
    scenario = Scenario(artefacts=get_profile(cfg.artefacts), sim=SimConfig(T=cfg.T, substeps=cfg.substeps),
                        trajectory=traj)
    ctrl = get_controller(controller)
    if cfg.scenario:  # the controller believes the scenario as set (its plant, or belief.*)
        scenario = scenario.replace(**cfg.scenario)
        ctrl = scenario.controller(ctrl)
    return Setting.create(ctrl, scenario, cfg.core if core is None else core)


def paper_gains(controller: Controller, traj: Any) -> tuple[str, np.ndarray]:
    """The paper's gains to compare with on ``traj``: its own column, ``paper:1`` otherwise."""
    column = paper_trajectory(traj) or 1
    return f"paper:{column}", controller.spec.paper_values(column)


def _complex_list(values: Any) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.ravel(np.asarray(values))]


def stage1_gains(controller: Controller, cfg: TuneConfig,
                 space: SearchSpace) -> tuple[list[tuple[str, np.ndarray]], dict[str, Any]]:
    """Stage 1: the cvxpy pole-placement gains (``tuning.poles``), clipped into the box.

    Returns
    -------
    (initial, report)
        ``[("stage1", gains)]`` when the controller's linearisation supports it (else
        empty) and a JSON-ready report: target and achieved poles ([re, im]), relative error.
    """
    if not cfg.stage1:
        return [], {"enabled": False}
    if controller_entry(controller.name).poles is None:
        return [], {"enabled": True, "supported": False,
                    "why": f"controller {controller.name} is registered without a pole structure"}
    if importlib.util.find_spec("tuning.poles") is None:
        return [], {"enabled": True, "supported": False, "why": "tuning.poles is not installed"}
    from tuning import poles

    box = {n: (float(lo), float(hi)) for n, lo, hi in zip(space.names, space.low, space.high)}
    p = poles.initial_gains(controller.name, speed=cfg.stage1_speed, plant=controller.belief,
                            gain_scale=controller.gain_scale, bounds=box)
    info: dict[str, Any] = {"enabled": True, "supported": bool(p.supported), "report": poles.format_report(p)}
    if not p.supported:
        info["why"] = p.reason
        return [], info
    gains = space.vector(p.gains)
    info.update(gains=space.params(gains), clipped=space.params(space.clip(gains)),
                target_poles={k: _complex_list(v) for k, v in p.target_poles.items()},
                achieved_poles={k: _complex_list(v) for k, v in p.achieved_poles.items()},
                max_rel_pole_error=float(p.max_rel_pole_error))
    return [("stage1", space.clip(gains))], info


def stage1_line(controller: str, info: Mapping[str, Any], paper_label: str) -> str:
    """Stage 1 in one plain line (the full report is in ``config.json``, ``stage1.report``)."""
    name = controller.upper()
    if not info.get("enabled", True):
        return f"stage 1 off (--no-stage1): the study of {name} starts from the paper's gains ({paper_label})"
    if not info.get("supported", False):
        return (f"stage 1: no pole-placement stage for {name} (its closed-loop polynomial is trilinear in "
                f"the gains, not convex): the study starts from the paper's gains ({paper_label})")
    err = float(info.get("max_rel_pole_error", float("nan")))
    clipped = info.get("clipped") != info.get("gains")
    return (f"stage 1: pole placement for {name}, placed poles up to {100 * err:.0f} % off their targets"
            f"{' (gains clipped into the bounds)' if clipped else ''}; the study starts from these gains, "
            f"then the paper's ({paper_label})")


def needs_lock(cfg: TuneConfig, storage: StorageSpec) -> bool:
    """One process at a time on the run directory: a SQLite study (one process by design), and
    any local study of the ``cma`` sampler, whose lanes keep their state per process (its
    ``--workers`` share the restarts out from the one process that holds the lock)."""
    return not storage.shared or cfg.sampler == "cma"


def storage_for(cfg: TuneConfig, run_dir: Path) -> StorageSpec:
    """``--storage`` validated, or the default file in the run directory."""
    if cfg.storage:
        spec = parse_storage(cfg.storage)
        if spec.kind == "postgresql" and cfg.sampler == "cma":
            raise ValueError(f"--sampler cma keeps each restart's CMA-ES state in one process, so "
                             f"processes on other machines cannot share its study {spec.redacted()!r}; "
                             "allowed: --sampler tpe (or random) on a shared PostgreSQL study, or cma with "
                             "--workers N on one machine")
        if cfg.workers > 1 and not spec.shared:
            raise ValueError(f"--workers {cfg.workers} needs a journal or postgresql storage, not "
                             f"{cfg.storage!r}; allowed: journal:///PATH, postgresql+psycopg://...")
        return spec
    journal, sqlite = run_dir / "journal.log", run_dir / "study.db"
    if cfg.workers > 1 and sqlite.is_file() and not journal.is_file():
        raise ValueError(f"--workers {cfg.workers}: this run's study is in {sqlite} (SQLite, one process); "
                         "allowed: rerun without --workers, or --storage journal:///PATH for a new study")
    if cfg.workers > 1 or journal.is_file():
        return parse_storage(f"journal:///{journal.resolve()}")
    return parse_storage(f"sqlite:///{sqlite.resolve()}")


def evaluate_gains(objective: Objective, sets: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """{label: {objective, criteria}} of gain sets, in one batched call."""
    labels = list(sets)
    res = objective(np.array([sets[k] for k in labels]))
    return {k: {"objective": float(c), "criteria": cr} for k, c, cr in zip(labels, res.costs, res.criteria)}


def write_command(run_dir: Path, command: Sequence[str]) -> None:
    """Append the command line and its UTC time to ``command.txt``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    with (run_dir / "command.txt").open("a") as fh:
        fh.write(f"# {stamp}\n{shlex.join(command)}\n")


def tune(
    controller: str,
    traj: int | str,
    cfg: TuneConfig,
    out: Path,
    command: Sequence[str] = ("tune",),
    extra_initial: Sequence[tuple[str, np.ndarray]] = (),
    resume: bool = False,
    log: Any = print,
    more: int | None = None,
) -> RunResult:
    """Tune ``controller`` on ``traj`` (stages 1-3) and write the run directory.

    Parameters
    ----------
    controller
        Registry name.
    traj
        1, 2, 3 or a user trajectory file (:func:`resolve_traj`).
    cfg
        Settings (budget, sampler, seeds, objective, storage, ...).
    out
        Results root; the run goes to ``out/<controller>/<traj label>/<run id>``.
    command
        The command line as typed (appended to ``command.txt``).
    extra_initial
        More (origin, gains) to enqueue after stage 1 and the paper's gains (re-tuning
        starts from the frozen gains this way).
    resume
        Require an existing run directory.
    log
        Where progress messages go.
    more
        Add this many trials to those stored, instead of completing ``cfg.trials`` (the
        study's target total: a rerun only runs what is missing).

    Raises
    ------
    ValueError
        Bad input (bounds excluding the paper's gains, malformed storage, ...): exit code 2.
    """
    setting = make_setting(controller, traj, cfg)
    ctrl = setting.controller
    cfg = cfg.for_controller(ctrl.name)
    space = SearchSpace.from_spec(ctrl.spec, cfg.bounds.get(ctrl.name))
    paper_label, paper = paper_gains(ctrl, traj)
    space.check_contains(paper, f"the paper's gain ({paper_label})")
    extra = [(o, np.asarray(g, dtype=float)) for o, g in extra_initial]
    run_id = cfg.run_id(ctrl.name, traj, {"initial": [(o, list(map(float, g))) for o, g in extra]})
    run_dir = Path(out) / ctrl.name / traj_label(traj) / run_id
    if resume and not (run_dir / "config.json").is_file():
        raise ValueError(f"--resume: no run to resume at {run_dir}; allowed: an existing run "
                         f"(run the same command without --resume to start it)")
    storage_spec = storage_for(cfg, run_dir)
    check_run_storage(storage_spec, run_dir)
    with run_lock(run_dir) if needs_lock(cfg, storage_spec) else contextlib.nullcontext():
        run_dir.mkdir(parents=True, exist_ok=True)
        ahead = _compile_report_core_ahead(setting, cfg)
        stage1, stage1_info = stage1_gains(ctrl, cfg, space)
        log(stage1_line(ctrl.name, stage1_info, paper_label))
        study_name = f"{ctrl.name}-{traj_label(traj)}-{run_id}"
        config = {"run_id": run_id, "controller": ctrl.name, "trajectory": traj, "tune": cfg.to_dict(),
                  "search_space": space.describe(), "seeds": list(cfg.seed_list),
                  "setting": setting.describe(), "stage1": stage1_info, "storage": storage_spec.redacted(),
                  "study_name": study_name, "paper_gains": {paper_label: space.params(paper)},
                  "initial": [o for o, _ in stage1] + [paper_label] + [o for o, _ in extra],
                  "extra_initial": [(o, [float(v) for v in g]) for o, g in extra]}
        objective = Objective(setting.evaluate, cfg.seed_list, cfg.T, cfg.objective)
        reported = Objective(setting.with_core(cfg.report_core).evaluate, cfg.seed_list, cfg.T, cfg.objective)
        job = make_job(cfg, objective, space, storage_spec, study_name)
        storage = open_run_storage(job, run_dir)
        write_command(run_dir, command)
        with exclusive(storage_spec):  # one worker enqueues the initial trials of a new shared study
            prepare_restarts(storage, study_name, space, [*stage1, (paper_label, paper), *extra], 1,
                             cfg.restarts, cfg.startup, cfg.sampler_seed)
        write_json(run_dir / "config.json", config)  # after the study exists: config.json marks a run
        write_json(run_dir / "provenance.json", provenance(run_id=run_id, seeds=list(cfg.seed_list),
                                                           command=list(command)))
        what = f"{ctrl.name} on {traj_label(traj)}"
        added, studies = run_budget(job, storage, cfg, more, run_dir, what, log)
        failed = None if ahead is None else ahead.wait()  # the kernel is then in the cache
        if failed is not None:
            log(f"note: compiling the {cfg.report_core} core ahead failed ({failed}); compiling it here")
        best = _write_best(run_dir, studies, space, reported, ctrl, cfg, traj, (paper_label, paper), run_id)
        for line in bound_warnings(best):
            log(line)
        report.write_trials_csv(studies, space.names, run_dir / "trials.csv")
        result = RunResult(run_dir, best, trials_added=added, stage1=stage1_info)
        if cfg.plots:
            winner = studies[best["restarts"]["winner"]]
            report.plot_history(winner, best["paper_objective"], run_dir / "history.png",
                                f"{ctrl.name} {traj_label(traj)}: {len(winner.trials)} trials of the best "
                                "restart")
            plot_restarts(studies, best["paper_objective"], run_dir / "restarts.png",
                          f"{ctrl.name} {traj_label(traj)}: {len(studies)} restart(s)")
        if cfg.transfer_trajectories:
            result.transfer = _transfer(setting, cfg, reported, space, best, paper_label, paper, out, command,
                                        run_dir, log)
        return result


def make_job(cfg: TuneConfig, objective: Any, space: SearchSpace, storage: StorageSpec, study_name: str,
             constrained: bool = False) -> Job:
    """The engine's job of a run: the problem (objective, space) with the settings' search."""
    return Job(objective, space, storage, study_name, cfg.sampler, cfg.sampler_seed, cfg.batch_size,
               (cfg.de_popsize, cfg.de_polish, cfg.de_polish_fraction), cfg.heartbeat_interval,
               cfg.grace_period, cfg.max_retry, constrained=constrained, restarts=cfg.restarts,
               trials=cfg.trials, sigma0=cfg.cma_sigma0)


def plan_budget(cfg: TuneConfig, more: int | None,
                n_stored: int | Sequence[int]) -> tuple[Budget | None, str]:
    """This invocation's budget and the line that says it.

    ``cfg.trials`` is each restart's target total of completed trials: a new study runs all
    of them, a resumed one what is missing (a restart added by a larger ``restarts`` runs all
    of its own), a complete one nothing (``None``: only report) unless ``more`` asks for
    more; ``cfg.time_budget`` (s) runs for that long in any case. ``n_stored``: completed
    trials of each restart (one number: one restart).
    """
    stored = [int(n_stored)] if isinstance(n_stored, (int, np.integer)) else [int(n) for n in n_stored]
    total = sum(stored)
    each = "" if len(stored) == 1 else " per restart"
    many = "" if len(stored) == 1 else f"{len(stored)} restarts, "
    resumed = f"{many}resumes {total} stored trials" if total else f"{many}new study"
    if cfg.time_budget is not None:
        return Budget(None, cfg.time_budget), f"{resumed}, tuning for {cfg.time_budget:g} s"
    if more is not None:
        target = f"target {stored[0] + more}" if len(stored) == 1 else f"{more} more each"
        return (Budget(more) if more > 0 else None), f"{resumed}, {more} more{each} ({target})"
    missing = [max(0, cfg.trials - n) for n in stored]
    if not any(missing):
        done = f"{stored[0]}/{cfg.trials}" if len(stored) == 1 else f"{total}/{cfg.trials * len(stored)}"
        return None, (f"complete: {done} trials, use --more N to add N trials{each}; "
                      "reporting on the stored study")
    return (Budget(missing[0] if len(missing) == 1 else tuple(missing)),
            f"{resumed}, {sum(missing)} to run (target {cfg.trials}{each})")


def bound_warnings(best: Mapping[str, Any]) -> list[str]:
    """One warning per tuned gain that ended at its search bound (``best["at_bounds"]``)."""
    return [f"warning: tuned {b['gain']} = {b['value']:.4g} is at its {b['side']} search bound "
            f"{b['bound']:g}: the optimum may lie beyond it; widen the box with {b['suggest']} and rerun"
            for b in best.get("at_bounds", ())]


def n_complete(storage: optuna.storages.BaseStorage, study_name: str) -> int:
    """Completed trials of ``study_name``."""
    study_id = storage.get_study_id_from_name(study_name)
    trials = storage.get_all_trials(study_id, deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    return len(trials)


def check_run_storage(storage_spec: StorageSpec, run_dir: Path) -> None:
    """Checks of a run's study storage before anything is written: a damaged study file is
    refused, and so is a missing or empty one beside a run directory that reports trials.

    Raises
    ------
    ValueError
        Naming the study file and what is wrong with it.
    """
    check_study_file(storage_spec)
    study_file = storage_spec.path
    if study_file is not None and (not study_file.exists() or study_file.stat().st_size == 0):
        check_nothing_lost(0, run_dir, study_file)  # before Optuna writes its tables into it


def open_run_storage(job: Job, run_dir: Path) -> optuna.storages.BaseStorage:
    """``job``'s storage, opened; refused when its study holds no trials but ``run_dir``
    reports some (an emptied or replaced study)."""
    storage = job.open()
    check_nothing_lost(_n_stored(storage, job.study_name), run_dir, job.storage.path)
    return storage


def _compile_report_core_ahead(setting: Setting, cfg: TuneConfig) -> CompileAhead | None:
    """On a cold kernel cache, the report core's first compile in another process while this
    one compiles and runs the search core (:meth:`tuning.evaluator.Setting.compile_ahead`);
    ``None`` when the search reports on its own core or the lane kernels are cached."""
    if cfg.report_core == cfg.core or not _numba_cache.is_cold(cfg.report_core):
        return None
    if multiprocessing.current_process().daemon:  # a pool's worker may not start a process
        return None
    return setting.with_core(cfg.report_core).compile_ahead()


def run_budget(job: Job, storage: optuna.storages.BaseStorage, cfg: TuneConfig, more: int | None,
               run_dir: Path, what: str, log: Any = print) -> tuple[int, list[optuna.Study]]:
    """Run what the budget asks for (:func:`plan_budget`), saying so first.

    Parameters
    ----------
    job
        The study job (objective, space, storage, sampler).
    storage
        Its opened storage.
    cfg
        The settings (trials or time budget, workers, progress).
    more
        ``--more N``: trials to add to those stored.
    run_dir
        The run directory (named in the messages).
    what
        What is tuned, e.g. ``"sli on traj1"``.
    log
        Where the lines go.

    Returns
    -------
    (added, studies)
        Trials added now, and every restart's study (at least one completed trial in all).

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C, saying how many trials are saved and how to go on.
    ValueError
        The study has no completed trial to report on.
    """
    budget, plan = plan_budget(cfg, more, [n_complete(storage, name) for name in job.study_names()])
    log(f"{what}: run {run_dir}: {plan}")
    if budget is not None and _numba_cache.is_cold(cfg.core):
        log(COMPILE_NOTICE)
    try:
        added = 0 if budget is None else run_study(job, budget, cfg.workers, cfg.progress,
                                                   desc=f"tune {what}")
    except KeyboardInterrupt:
        n = sum(n_complete(storage, name) for name in job.study_names())
        raise KeyboardInterrupt(f"{n} trials saved in {run_dir}; rerun the same command to resume") from None
    studies = [optuna.load_study(study_name=name, storage=storage) for name in job.study_names()]
    if not any(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)) for s in studies):
        raise ValueError(f"no completed trial in {run_dir} to report on; allowed: --trials N with N > 0")
    return added, studies


def _n_stored(storage: optuna.storages.BaseStorage, study_name: str) -> int:
    """Trials stored in ``study_name`` (0 when the study does not exist yet)."""
    try:
        study_id = storage.get_study_id_from_name(study_name)
    except KeyError:
        return 0
    return len(storage.get_all_trials(study_id, deepcopy=False))


def best_tail(cfg: TuneConfig, ctrl: Controller, restarts: dict[str, Any], trajectory: Any,
              run_id: str) -> dict[str, Any]:
    """The keys every best.json ends with (a plain run's and a transfer study's): the restart
    spread, the cores, the run's setting and provenance."""
    return {"restarts": restarts, "cores": {"search": cfg.core, "reported": cfg.report_core},
            "trajectory": trajectory, "artefacts": cfg.artefacts, "T": cfg.T, "run_id": run_id,
            "controller_options": ctrl.describe(),
            "provenance": provenance(run_id=run_id, seeds=list(cfg.seed_list))}


def _lowest(done: Sequence[optuna.trial.FrozenTrial]) -> tuple[optuna.trial.FrozenTrial, str]:
    return min(done, key=lambda t: t.value), "lowest objective"


def _write_best(run_dir: Path, studies: Sequence[optuna.Study], space: SearchSpace, objective: Objective,
                ctrl: Controller, cfg: TuneConfig, traj: Any, paper_set: tuple[str, np.ndarray],
                run_id: str) -> dict[str, Any]:
    """The winning restart's best gains re-evaluated beside the paper's on the same seeds, on
    the reporting core, and every restart's best on held-out seeds (the spread) -> best.json."""
    paper_label, paper = paper_set
    bests = restart_bests(studies, _lowest)
    winner = min((r for r, b in enumerate(bests) if b is not None), key=lambda r: bests[r][0].value)
    trial = bests[winner][0]
    gains = space.vector(trial.params)
    ev = evaluate_gains(objective, {"tuned": gains, paper_label: paper})
    tuned, pap = ev["tuned"], ev[paper_label]
    held = cfg.held_out_seeds
    held_objective = dataclasses.replace(objective, seeds=held)
    restarts, hv = restart_spread(space, bests, winner, lambda sets: evaluate_gains(held_objective, sets),
                                  {paper_label: paper})
    best = {
        "controller": ctrl.name, "gain_scale": ctrl.gain_scale, "gains": space.params(gains),
        "objective": tuned["objective"], "criteria": tuned["criteria"],
        "bounds": {n: [float(lo), float(hi)] for n, lo, hi in zip(space.names, space.low, space.high)},
        "at_bounds": space.at_bounds(gains),
        "paper_gains": space.params(paper), "paper_label": paper_label,
        "paper_objective": pap["objective"], "paper_criteria": pap["criteria"],
        "improvement": 1.0 - tuned["objective"] / pap["objective"],
        "trial": trial.number, "trial_value": trial.value,
        "origin": trial.user_attrs.get("origin", cfg.sampler),
        "n_trials": sum(len(s.trials) for s in studies),
        "n_complete": sum(len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
                          for s in studies),
        "seeds": list(cfg.seed_list), "objective_config": cfg.objective.to_dict(),
        "held_out": {"seeds": list(held), "objective": hv[f"restart {winner}"]["objective"],
                     "paper_objective": hv[paper_label]["objective"],
                     "note": "the same objective on noise seeds the study never saw"},
        **best_tail(cfg, ctrl, restarts, traj, run_id),
    }
    text = json.dumps(_jsonable(best), indent=2) + "\n"
    report.atomic_write_text(run_dir / "best.json", text)
    return best


def _jsonable(data: Any) -> Any:
    from capri_gym.provenance import to_jsonable

    return to_jsonable(data)


def _transfer(setting: Setting, cfg: TuneConfig, objective: Objective, space: SearchSpace,
              best: Mapping[str, Any], paper_label: str, paper: np.ndarray, out: Path,
              command: Sequence[str], run_dir: Path, log: Any) -> dict[str, Any]:
    """Stage 3: frozen gains on every trajectory, optionally re-tuned on the others, on the
    held-out noise seeds (``objective`` is the reporting one)."""
    objective = dataclasses.replace(objective, seeds=cfg.held_out_seeds)
    ctrl, traj = setting.controller, setting.scenario.trajectory
    tuned = space.vector(best["gains"])
    trajs = [resolve_traj(t) for t in cfg.transfer_trajectories]
    if traj not in trajs:  # the matrix always shows the tuning trajectory itself
        trajs.insert(0, traj)
    per_traj: dict[Any, dict[str, np.ndarray]] = {}
    retuned: dict[str, str] = {}
    for t in trajs:
        own = {}
        column = paper_trajectory(t)
        if column is not None and not np.array_equal(ctrl.spec.paper_values(column), paper):
            own["paper"] = ctrl.spec.paper_values(column)  # the paper's re-tuned gains differ
        if cfg.retune and t != traj:
            sub_cfg = cfg.replace(transfer_trajectories=(), retune=False)
            log(f"re-tuning {ctrl.name} on {traj_label(t)} from the {traj_label(traj)} gains")
            sub = tune(ctrl.name, t, sub_cfg, out, command, [(f"tuned:{traj_label(traj)}", tuned)], log=log)
            own["retuned"] = space.vector(sub.best["gains"])
            retuned[traj_label(t)] = str(sub.run_dir)
        per_traj[t] = own
    matrix = transfer_matrix(setting.with_core(cfg.report_core), {"tuned": tuned, paper_label: paper}, trajs,
                             objective, per_traj)
    data = {"controller": ctrl.name, "tuned_on": traj_label(traj), "seeds": list(cfg.held_out_seeds),
            "note": "noise seeds the study never saw",
            "rows": {"tuned": "best gains of this run, frozen", paper_label: "the paper's gains, frozen",
                     "paper": "the paper's gains for that trajectory",
                     "retuned": "re-tuned on that trajectory (--retune)"},
            "matrix": matrix, "retune_runs": retuned,
            "provenance": provenance(seeds=list(cfg.held_out_seeds), run_dir=str(run_dir))}
    write_json(run_dir / "transfer.json", data)
    if cfg.plots:
        title = f"{ctrl.name}: objective of frozen gains (tuned on {traj_label(traj)})"
        report.plot_transfer(matrix, run_dir / "transfer.png", title)
        sets = report.time_series_sets(ctrl, trajs, tuned, paper_label, paper)
        seed = cfg.held_out_seeds[0]
        report.plot_time_series(setting.with_core(cfg.report_core), sets, seed, run_dir / "time_series.png",
                                f"{ctrl.name}: tuned ({traj_label(traj)}) vs paper gains, seed {seed}")
    return matrix

