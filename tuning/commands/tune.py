"""``tune`` (also ``capri tune``): automatic gain tuning and gain transfer.

Stage 1 enqueues the cvxpy pole-placement gains and the paper's gains, stage 2 tunes on the
chosen trajectory through the batched evaluator, stage 3 evaluates the frozen best gains on
every trajectory (``--retune``: also re-tunes on each). Rerunning the same command resumes
its study. See :mod:`tuning.run` for the run directory.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capri_gym.controllers import controller_names

if TYPE_CHECKING:
    from tuning.config import TuneConfig

_TYPED: list[str] = []
"""The command line as typed, when started through :func:`main` (the ``tune`` script)."""
HELP = "tune a controller's gains (Optuna or scipy) and evaluate them on every trajectory"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``tune``."""
    parser.add_argument("--controller", default=None, metavar="NAME",
                        help=f"{', '.join(controller_names())} or all")
    parser.add_argument("--traj", default=None, metavar="N",
                        help="trajectory 1, 2, 3 or a user file (default 1); the same as --train N")
    parser.add_argument("--train", nargs="+", default=None, metavar="TRAJ",
                        help="training trajectories: 1, 2, 3, user files, family:sines, family:steps; "
                             "several are aggregated, each divided by the paper gains' value on it")
    parser.add_argument("--test", nargs="+", default=None, metavar="TRAJ",
                        help="held-out trajectories of the transfer matrix (default: 1 2 3 not trained on)")
    parser.add_argument("--members", type=int, default=None, metavar="K",
                        help="members drawn per family:NAME (default 4, the same for every trial)")
    parser.add_argument("--family-seed", type=int, default=None,
                        help="seed of the family members (default 0)")
    parser.add_argument("--train-aggregation", default=None, metavar="HOW",
                        help="over the training trajectories: mean (default), max, cvar")
    parser.add_argument("--robust", action="store_true", default=None,
                        help="train on plant draws around the belief (robust_config of the tuning config)")
    parser.add_argument("--robust-draws", type=int, default=None, metavar="D",
                        help="plant draws per trial with --robust (default 8)")
    parser.add_argument("--objectives", default=None, metavar="A,B[,C]",
                        help="multi-objective study of tracking, effort, chattering, saturation, cost")
    parser.add_argument("--constraint", action="append", default=None, metavar="METRIC<=VALUE",
                        help="e.g. saturation<=0.01 (Optuna constraints); repeatable")
    parser.add_argument("--sampler", default=None,
                        help="tpe (default; multi-objective TPE with --objectives), nsga2, cmaes, random, "
                             "de")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--trials", type=int, default=None,
                        help="the study's target total of trials (default 192): a rerun runs only what is "
                             "missing; 0: only report")
    budget.add_argument("--more", type=int, default=None, metavar="N",
                        help="add N trials to those stored (a complete study goes on)")
    budget.add_argument("--time-budget", type=float, default=None, metavar="S",
                        help="seconds of tuning instead of a trial count")
    parser.add_argument("--seeds", type=int, default=None, metavar="K",
                        help="noise seeds per trial, the same for every trial (default 4)")
    parser.add_argument("--artefacts", default=None, metavar="PROFILE",
                        help="artefact profile (default paper)")
    parser.add_argument("--retune", action="store_true", default=None,
                        help="also re-tune on every other trajectory of the transfer matrix")
    parser.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes")
    parser.add_argument("--storage", default=None, metavar="URL",
                        help="sqlite:///F.db, journal:///F (relative F; sqlite:////ABS.db absolute) or "
                             "postgresql+psycopg://USER@HOST:PORT/DB")
    parser.add_argument("--out", default="results", metavar="DIR", help="results root (default results)")
    parser.add_argument("--resume", nargs="?", const="", default=None, metavar="RUN_DIR",
                        help="continue an existing run (this command's, or RUN_DIR with its saved settings)")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="tuning settings (default configs/tuning.yaml)")
    parser.add_argument("--bound", action="append", default=[], metavar="NAME=LOW:HIGH",
                        help="replace one gain's search bounds (table units); repeatable")
    parser.add_argument("--transfer", action="append", default=None, metavar="TRAJ",
                        help="trajectories of the transfer matrix (default 1 2 3); repeatable")
    parser.add_argument("--T", type=float, default=None, help="episode length (s, default 20)")
    parser.add_argument("--batch-size", type=int, default=None, help="trials per batched call (default 16)")
    parser.add_argument("--sampler-seed", type=int, default=None, help="seed of the sampler (default 0)")
    parser.add_argument("--no-stage1", action="store_true", help="do not enqueue pole-placement gains")
    parser.add_argument("--no-plots", action="store_true", help="do not write PNGs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


_CLI_KEYS = {"sampler": "sampler", "trials": "trials", "time_budget": "time_budget", "seeds": "seeds",
             "artefacts": "artefacts", "retune": "retune", "workers": "workers", "storage": "storage",
             "T": "T", "batch_size": "batch_size", "sampler_seed": "sampler_seed", "members": "members",
             "family_seed": "family_seed", "train_aggregation": "train_aggregation", "robust": "robust"}


def _config(args: argparse.Namespace, saved: dict[str, Any] | None = None) -> TuneConfig:
    """The settings: ``configs/tuning.yaml`` (or ``--config``, or a resumed run's saved
    settings) with the command-line options on top."""
    from tuning.config import RUNTIME_KEYS, TuneConfig, load_tune_config
    from tuning.space import parse_bound

    if saved is not None:
        cfg = TuneConfig().replace(**{k: v for k, v in saved.items() if k not in RUNTIME_KEYS})
        allowed = set(RUNTIME_KEYS)
    else:
        cfg = load_tune_config(args.config)
        allowed = set(_CLI_KEYS.values())
    changes: dict[str, Any] = {}
    for attr, key in _CLI_KEYS.items():
        value = getattr(args, attr)
        if value is not None:
            if key not in allowed:
                raise ValueError(f"--{attr.replace('_', '-')} cannot change a resumed run's settings; "
                                 "allowed with --resume RUN_DIR: --trials, --time-budget, --workers, "
                                 "--storage")
            changes[key] = value
    if args.time_budget is not None:
        changes["time_budget"] = args.time_budget
    elif args.trials is not None:
        changes["time_budget"] = None
    if saved is None:
        if args.bound:
            bounds = {k: dict(v) for k, v in cfg.bounds.items()}
            for item in args.bound:
                name, rng = parse_bound(item)
                for c in _controllers(args.controller):
                    bounds.setdefault(c, {})[name] = list(rng)
            changes["bounds"] = bounds
        if args.transfer is not None:
            changes["transfer_trajectories"] = tuple(args.transfer)
        if args.no_stage1:
            changes["stage1"] = False
        changes.update(_transfer_changes(args, cfg))
    changes["progress"] = not args.no_progress
    changes["plots"] = not args.no_plots
    return cfg.replace(**changes)


def _train_specs(args: argparse.Namespace) -> tuple[Any, list[Any]]:
    """(trajectory of a plain run, training items of a transfer study or [])."""
    from capri_gym.trajectories.families import parse_family_spec
    from tuning.run import resolve_traj

    if args.traj is not None and args.train is not None:
        raise ValueError("--traj N is --train N: give one of them")
    items = args.train or [args.traj or "1"]
    resolved = [f"family:{parse_family_spec(i)}" if parse_family_spec(i) else resolve_traj(i) for i in items]
    if len(resolved) == 1 and not str(resolved[0]).startswith("family:"):
        return resolved[0], []
    return resolved[0], resolved


def _transfer_changes(args: argparse.Namespace, cfg: TuneConfig) -> dict[str, Any]:
    from tuning.trainset import parse_objectives

    changes: dict[str, Any] = {}
    _, train = _train_specs(args)
    if train:
        changes["train"] = tuple(train)
    if args.test is not None:
        changes["test"] = tuple(args.test)
    if args.robust_draws is not None:
        changes["robust_config"] = {**cfg.robust_config, "draws": args.robust_draws}
    if args.objectives is not None:
        changes["objectives"] = parse_objectives(args.objectives)
    if args.constraint is not None:
        changes["constraints"] = tuple(args.constraint)
    return changes


def _command(args: argparse.Namespace) -> list[str]:
    """The command line as typed (the ``tune`` script, ``capri tune``), or rebuilt from the
    parsed options when ``capri_gym.cli.main`` was called with an argument list."""
    if _TYPED:
        return list(_TYPED)
    if sys.argv[1:2] == ["tune"]:
        return [Path(sys.argv[0]).name, *sys.argv[1:]]
    out = ["capri", "tune"]
    for key, value in vars(args).items():
        flag = "--" + key.replace("_", "-")
        if key.startswith("_") or key == "command" or value is None or value is False or value == []:
            continue
        if value is True:
            out.append(flag)
        elif isinstance(value, list):
            for v in value:
                out += [flag, str(v)]
        else:
            out += [flag, str(value)] if value != "" else [flag]
    return out


def _more(args: argparse.Namespace) -> int | None:
    if args.more is not None and args.more < 0:
        raise ValueError(f"--more {args.more}: expected N >= 0 trials to add")
    return args.more


def _controllers(name: str) -> tuple[str, ...]:
    key = name.strip().lower()
    if key == "all":
        return controller_names()
    if key not in controller_names():
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(controller_names())}, all")
    return (key,)


def run(args: argparse.Namespace) -> int:
    """Tune, write the run directories, print the summary table."""
    import optuna

    from capri_gym.commands.checks import writable_dir
    from tuning.run import resolve_traj, tune
    from tuning.setrun import tune_set
    from tuning.summary import print_run_summary, write_all_summary, write_run_summary

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    command = _command(args)
    _more(args)
    if args.resume:
        return _resume_dir(args, command)
    if args.controller is None:
        raise ValueError(f"--controller is required; allowed: {', '.join(controller_names())}, all")
    controllers = _controllers(args.controller)
    traj, _ = _train_specs(args)
    cfg = _config(args)
    for t in cfg.transfer_trajectories:  # before any run starts
        if not str(t).startswith("family:"):
            resolve_traj(t)
    for name in controllers:  # validate every controller's bounds before the first run starts
        _check_bounds(name, traj if not cfg.extended or not cfg.train else 1, cfg)
    writable_dir(args.out, "--out")
    results = {}
    runner = tune_set if cfg.extended else tune
    for name in controllers:
        results[name] = runner(name, traj, cfg, Path(args.out), command, resume=args.resume == "",
                               more=_more(args))
        print_run_summary(results[name])
        write_run_summary(results[name], command)
    if len(controllers) > 1:
        path = write_all_summary(results, traj, cfg, Path(args.out), command)
        print(f"\nsummary of every controller: {path}")
    return 0


def _check_bounds(name: str, traj: Any, cfg: Any) -> None:
    from capri_gym.controllers import get_controller
    from tuning.run import paper_gains
    from tuning.space import SearchSpace

    ctrl = get_controller(name)
    label, paper = paper_gains(ctrl, traj)
    space = SearchSpace.from_spec(ctrl.spec, cfg.bounds.get(name))
    space.check_contains(paper, f"the paper's gain ({label})")


def _resume_dir(args: argparse.Namespace, command: Sequence[str]) -> int:
    from tuning.run import tune
    from tuning.setrun import tune_set
    from tuning.summary import print_run_summary, write_run_summary

    run_dir = Path(args.resume)
    path = run_dir / "config.json"
    if not path.is_file():
        raise ValueError(f"--resume {str(run_dir)!r}: not a run directory (no config.json); allowed: "
                         f"a directory <out>/<controller>/traj<N>/<run-id> written by tune")
    saved = json.loads(path.read_text())
    name = saved["controller"]
    if args.controller is not None and args.controller.strip().lower() != name:
        raise ValueError(f"--resume {str(run_dir)!r} is a run of controller {name!r}, "
                         f"not {args.controller!r}")
    cfg = _config(args, saved["tune"])
    extra = [(o, g) for o, g in saved.get("extra_initial", [])]
    if cfg.extended:
        result = tune_set(name, saved["train"][0], cfg, run_dir.parent.parent.parent, command, resume=True,
                          more=_more(args))
    else:
        result = tune(name, saved["trajectory"], cfg, run_dir.parent.parent.parent, command, extra,
                      resume=True, more=_more(args))
    if result.run_dir.resolve() != run_dir.resolve():
        raise ValueError(f"--resume {str(run_dir)!r}: its settings give run {result.run_dir}")
    print_run_summary(result)
    write_run_summary(result, command)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``tune`` console script: ``capri tune`` with ``argv``."""
    from capri_gym.cli import main as capri_main
    from tuning.commands import tune as registered  # the module the registry runs, even
                                                    # when this one is __main__ (python -m)
    argv = list(sys.argv[1:] if argv is None else argv)
    registered._TYPED[:] = ["tune", *argv]
    try:
        return capri_main(["tune", *argv])
    finally:
        registered._TYPED.clear()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
