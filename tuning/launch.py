"""What a ``tune`` or ``transfer`` command asks for, carried out.

The command lines (:mod:`tuning.commands`) only parse and print; this module turns their
options into runs:

- :func:`merged_config`: ``configs/tuning.yaml`` (or ``--config``, or a resumed run's saved
  settings) with the command-line options on top; a resumed run's study settings are fixed;
- :func:`check_paper_gains_in_bounds`: every controller's comparison gains lie in its search
  box, checked for all controllers before the first run starts;
- :func:`tune_controllers`: the runs of one or every controller (and the summary of all);
- :func:`resume_run`: continue a run directory with its saved settings;
- :func:`frozen_transfer`: frozen gains (a gains file or the paper's) on every trajectory.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capri_gym.artefacts import get_profile
from capri_gym.controllers import controller_names, get_controller
from capri_gym.provenance import provenance
from capri_gym.trajectories import paper_trajectory
from capri_gym.trajectories.families import parse_family_spec
from tuning.config import MULTI_SAMPLERS, RUNTIME_KEYS, TuneConfig, load_tune_config
from tuning.objective import Objective
from tuning.space import SearchSpace, parse_bound
from tuning.summary import write_all_summary, write_run_summary
from tuning.trainset import parse_objectives
from tuning.transfer import transfer_matrix
from tuning.tune import RunResult, make_setting, paper_gains, resolve_traj, tune
from tuning.tune_set import tune_set

__all__ = ["TuneOptions", "OPTION_KEYS", "controllers_named", "train_specs", "merged_config",
           "check_more", "check_paper_gains_in_bounds", "tune_controllers", "resume_run",
           "FrozenTransfer", "frozen_transfer"]

OPTION_KEYS = ("sampler", "trials", "time_budget", "seeds", "artefacts", "retune", "workers", "storage",
               "T", "batch_size", "sampler_seed", "members", "family_seed", "test_family_seed",
               "train_aggregation", "robust",
               "core", "restarts", "scenario")
"""Settings of :class:`tuning.config.TuneConfig` that a command line may set directly."""
_RESUMED_BUDGET = ("trials", "restarts")
"""Runtime settings a resumed run keeps from its saved config unless the command line gives
them: its trials and restarts as resolved for its controller (not TuneConfig's defaults)."""


@dataclass(frozen=True)
class TuneOptions:
    """The options of one ``tune`` command, as given (``None`` = not given).

    Attributes
    ----------
    settings
        ``{key: value}`` for keys of :data:`OPTION_KEYS` that were given.
    traj, train
        The trajectory of a plain run (default 1), or the training trajectories (1, 2, 3,
        user files, ``family:NAME``) of a transfer study; ``--traj N`` is ``--train N``.
    test
        Held-out trajectories of a transfer study.
    robust_draws
        Plant draws per trial with ``robust``.
    objectives, constraints
        A multi-objective study's objectives (``A,B[,C]``) and ``METRIC<=VALUE`` constraints.
    config
        A tuning settings file instead of ``configs/tuning.yaml``.
    bounds
        ``NAME=LOW:HIGH`` search-bound replacements (table units), for every tuned controller.
    transfer
        Trajectories of the transfer matrix.
    more
        Trials to add to those stored (``--more N``), instead of the target total.
    stage1, progress, plots
        Enqueue the pole-placement gains; show a progress bar; write PNGs.
    """

    settings: Mapping[str, Any]
    traj: str | None = None
    train: Sequence[str] | None = None
    test: Sequence[str] | None = None
    robust_draws: int | None = None
    objectives: str | None = None
    constraints: Sequence[str] | None = None
    config: str | None = None
    bounds: Sequence[str] = ()
    transfer: Sequence[str] | None = None
    more: int | None = None
    stage1: bool = True
    progress: bool = True
    plots: bool = True

    def __post_init__(self) -> None:
        unknown = sorted(set(self.settings) - set(OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown tune option(s) {unknown}; allowed: {list(OPTION_KEYS)}")


def check_more(more: int | None) -> int | None:
    """``--more N`` as given, checked (N >= 0).

    Raises
    ------
    ValueError
        A negative N.
    """
    if more is not None and more < 0:
        raise ValueError(f"--more {more}: expected N >= 0 trials to add")
    return more


def controllers_named(name: str | None) -> tuple[str, ...]:
    """``all`` -> every registered controller, a registered name -> that one.

    Raises
    ------
    ValueError
        No name, or an unknown one (the message lists the allowed names).
    """
    if name is None:
        raise ValueError(f"--controller is required; allowed: {', '.join(controller_names())}, all")
    key = name.strip().lower()
    if key == "all":
        return controller_names()
    if key not in controller_names():
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(controller_names())}, all")
    return (key,)


def train_specs(options: TuneOptions) -> tuple[Any, list[Any]]:
    """(trajectory of a plain run, training items of a transfer study or []).

    Raises
    ------
    ValueError
        Both ``traj`` and ``train`` given, or an unknown trajectory.
    """
    if options.traj is not None and options.train is not None:
        raise ValueError("--traj N is --train N: give one of them")
    items = options.train or [options.traj or "1"]
    resolved = [f"family:{parse_family_spec(i)}" if parse_family_spec(i) else resolve_traj(i) for i in items]
    if len(resolved) == 1 and not str(resolved[0]).startswith("family:"):
        return resolved[0], []
    return resolved[0], resolved


def _transfer_changes(options: TuneOptions, cfg: TuneConfig) -> dict[str, Any]:
    """The settings of a transfer study (training and test sets, robustness, objectives)."""
    changes: dict[str, Any] = {}
    _, train = train_specs(options)
    if train:
        changes["train"] = tuple(train)
    if options.test is not None:
        changes["test"] = tuple(options.test)
    if options.robust_draws is not None:
        changes["robust_config"] = {**cfg.robust_config, "draws": options.robust_draws}
    if options.objectives is not None:
        changes["objectives"] = parse_objectives(options.objectives)
    if options.constraints is not None:
        changes["constraints"] = tuple(options.constraints)
    return changes


def merged_config(options: TuneOptions, controllers: Sequence[str] = (),
                  saved: Mapping[str, Any] | None = None) -> TuneConfig:
    """The settings of a run: a settings file (or a resumed run's ``saved`` settings) with
    ``options`` on top.

    Parameters
    ----------
    options
        The command's options.
    controllers
        The controllers that ``options.bounds`` apply to.
    saved
        The ``tune`` settings of a run being resumed: then only its runtime settings
        (trials, time budget, workers, storage) may change.

    Raises
    ------
    ValueError
        An option that would change a resumed run's study, a malformed bound.
    """
    if saved is not None:  # the run's study settings and its budget; the rest from the command line
        cfg = TuneConfig().replace(**{k: v for k, v in saved.items()
                                      if k not in RUNTIME_KEYS or k in _RESUMED_BUDGET})
        allowed = set(RUNTIME_KEYS)
    else:
        cfg = load_tune_config(options.config)
        allowed = set(OPTION_KEYS)
    changes: dict[str, Any] = {}
    for key, value in options.settings.items():
        if key not in allowed:
            raise ValueError(f"--{key.replace('_', '-')} cannot change a resumed run's settings; "
                             "allowed with --resume RUN_DIR: --trials, --more, --time-budget, --restarts, "
                             "--workers, --storage")
        changes[key] = value
    if "restarts" in options.settings:
        changes["restarts_for"] = {}  # --restarts R is every controller's
    if options.settings.get("time_budget") is None and options.settings.get("trials") is not None:
        changes["time_budget"] = None
    if saved is None:
        if options.bounds:
            bounds = {k: dict(v) for k, v in cfg.bounds.items()}
            for item in options.bounds:
                name, rng = parse_bound(item)
                for c in controllers:
                    bounds.setdefault(c, {})[name] = list(rng)
            changes["bounds"] = bounds
        if options.transfer is not None:
            changes["transfer_trajectories"] = tuple(options.transfer)
        if not options.stage1:
            changes["stage1"] = False
        changes.update(_transfer_changes(options, cfg))
        several = changes.get("objectives", cfg.objectives) or changes.get("constraints", cfg.constraints)
        if several and "sampler" not in options.settings and cfg.sampler not in MULTI_SAMPLERS:
            changes["sampler"] = "tpe"  # the default cma takes one objective and no constraints
    changes["progress"] = options.progress
    changes["plots"] = options.plots
    return cfg.replace(**changes)


def check_paper_gains_in_bounds(controllers: Sequence[str], traj: Any, cfg: TuneConfig) -> None:
    """Every controller's paper gains (the comparison) lie inside its search box.

    Raises
    ------
    ValueError
        The first gain outside, named with its bound.
    """
    for name in controllers:
        ctrl = get_controller(name)
        label, paper = paper_gains(ctrl, traj)
        space = SearchSpace.from_spec(ctrl.spec, cfg.bounds.get(name))
        space.check_contains(paper, f"the paper's gain ({label})")


def tune_controllers(name: str | None, options: TuneOptions, out: Path, command: Sequence[str],
                     resume: bool = False, log: Any = print,
                     check_out: Callable[[Path], Any] | None = None,
                     on_result: Callable[[RunResult], None] | None = None,
                     ) -> tuple[dict[str, RunResult], Path | None]:
    """Tune one controller or ``all`` (on one trajectory, or a transfer study on a training
    set: :func:`tuning.tune_set.tune_set`); write every run's summary.

    Every input is checked before the first run starts: the controllers, the trajectories
    (training and transfer), every controller's paper gains against its search box, then
    ``check_out(out)``.

    Parameters
    ----------
    name
        A registered controller or ``all``.
    options
        The command's options (:func:`merged_config`).
    out
        Results root.
    command
        The command line as typed.
    resume
        Continue this command's existing run directories.
    log
        Where progress lines go.
    check_out
        Checks that ``out`` can be written (raises otherwise).
    on_result
        Called with each run's result as soon as it is done (the command prints it).

    Returns
    -------
    (results, summary)
        The run of each controller, and the path of the summary of all (``None`` for one).
    """
    controllers = controllers_named(name)
    traj, _ = train_specs(options)
    cfg = merged_config(options, controllers)
    for t in cfg.transfer_trajectories:
        if not str(t).startswith("family:"):
            resolve_traj(t)
    check_paper_gains_in_bounds(controllers, traj if not cfg.extended or not cfg.train else 1, cfg)
    if check_out is not None:
        check_out(out)
    runner = tune_set if cfg.extended else tune
    results = {}
    for c in controllers:
        results[c] = runner(c, traj, cfg, Path(out), command, resume=resume, log=log,
                            more=check_more(options.more))
        if on_result is not None:
            on_result(results[c])
        write_run_summary(results[c], command)
    summary = write_all_summary(results, traj, cfg, Path(out), command) if len(controllers) > 1 else None
    return results, summary


def resume_run(run_dir: Path, options: TuneOptions, command: Sequence[str], controller: str | None = None,
               log: Any = print) -> RunResult:
    """Continue the run in ``run_dir`` with its saved settings (runtime options may change).

    Raises
    ------
    ValueError
        Not a run directory, a run of another ``controller``, or settings that no longer
        give this run.
    """
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.is_file():
        raise ValueError(f"--resume {str(run_dir)!r}: not a run directory (no config.json); allowed: "
                         f"a directory <out>/<controller>/traj<N>/<run-id> written by tune")
    saved = json.loads(path.read_text())
    name = saved["controller"]
    if controller is not None and controller.strip().lower() != name:
        raise ValueError(f"--resume {str(run_dir)!r} is a run of controller {name!r}, not {controller!r}")
    cfg = merged_config(options, (name,), saved["tune"])
    root = run_dir.parent.parent.parent
    more = check_more(options.more)
    if cfg.extended:
        result = tune_set(name, saved["train"][0], cfg, root, command, resume=True, log=log, more=more)
    else:
        extra = [(o, g) for o, g in saved.get("extra_initial", [])]
        result = tune(name, saved["trajectory"], cfg, root, command, extra, resume=True, log=log, more=more)
    if result.run_dir.resolve() != run_dir.resolve():
        raise ValueError(f"--resume {str(run_dir)!r}: its settings give run {result.run_dir}")
    write_run_summary(result, command)
    return result


@dataclass(frozen=True)
class FrozenTransfer:
    """The result of :func:`frozen_transfer`: frozen gains on every trajectory.

    Attributes
    ----------
    controller
        Registry name.
    gains
        The gains as given (``paper``, ``paper:N`` or a file).
    trajectories
        The trajectories of the matrix.
    config
        The settings in force (objective, seeds, artefacts, T).
    matrix
        ``transfer_matrix`` output: per trajectory, per gain set, objective and criteria.
    """

    controller: str
    gains: str
    trajectories: tuple[Any, ...]
    config: TuneConfig
    matrix: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """``transfer.json``: the matrix with settings and provenance."""
        seeds = list(self.config.seed_list)
        return {"controller": self.controller, "gains": self.gains, "seeds": seeds, "matrix": self.matrix,
                "config": self.config.to_dict(), "provenance": provenance(seeds=seeds)}


def frozen_transfer(controller: str, gains: str, trajectories: Sequence[Any] | None = None,
                    settings: Mapping[str, Any] | None = None, config: str | None = None) -> FrozenTransfer:
    """Evaluate frozen gains (``capri transfer``) with ``tune``'s objective and seeds.

    Parameters
    ----------
    controller
        A registered controller.
    gains
        ``paper`` (each trajectory's own column; trajectories 1-3 only), ``paper:N`` or a
        gains file of this controller (checked against the bounds it records, as
        ``simulate`` does).
    trajectories
        Trajectory specs (1, 2, 3, user files); default: the settings' transfer trajectories.
    settings
        ``seeds``, ``artefacts``, ``T`` and/or ``scenario`` (``--set``) over the settings file
        (``None`` = not given).
    config
        A tuning settings file instead of ``configs/tuning.yaml``.
    Raises
    ------
    ValueError
        An unknown profile or trajectory, unusable gains (the message says what is allowed),
        ``paper`` on a user trajectory.
    """
    cfg = load_tune_config(config)
    cfg = cfg.replace(**{k: v for k, v in (settings or {}).items() if v is not None})
    get_profile(cfg.artefacts)
    ctrl = get_controller(controller)
    trajs = tuple(resolve_traj(t) for t in (trajectories or cfg.transfer_trajectories))
    per_traj = {}
    if gains == "paper":
        if not all(paper_trajectory(t) is not None for t in trajs):
            raise ValueError("--gains paper needs trajectories 1-3 (the paper's columns); for a user "
                             "trajectory use --gains paper:1")
        gain_sets = {}
        per_traj = {t: {"paper": ctrl.gains("paper", t)} for t in trajs}
    else:
        try:
            vector = ctrl.gains(gains, 1)  # the same check as simulate's
        except ValueError as exc:
            raise ValueError(f"--gains {gains!r}: {exc}; allowed: a gains file of controller "
                             f"{ctrl.name}, paper or paper:N") from None
        gain_sets = {Path(gains).name if Path(gains).suffix else gains: vector}
    setting = make_setting(ctrl.name, trajs[0], cfg)
    objective = Objective(setting.evaluate, cfg.seed_list, cfg.T, cfg.objective)
    matrix = transfer_matrix(setting, gain_sets, trajs, objective, per_traj)
    return FrozenTransfer(ctrl.name, gains, trajs, cfg, matrix)
