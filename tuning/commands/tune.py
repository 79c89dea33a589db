"""``tune`` (also ``capri tune``): automatic gain tuning and gain transfer.

Stage 1 enqueues the cvxpy pole-placement gains and the paper's gains, stage 2 tunes on the
chosen trajectory through the batched evaluator, stage 3 evaluates the frozen best gains on
every trajectory (``--retune``: also re-tunes on each). Rerunning the same command resumes
its study. See :mod:`tuning.tune` for the run directory.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capri_gym.commands.checks import SET_HELP, scenario_sets
from capri_gym.controllers import controller_names
from capri_gym.sim.cores import CORES

if TYPE_CHECKING:
    from tuning.launch import TuneOptions

_TYPED: list[str] = []
"""The command line as typed, when started through :func:`main` (the ``tune`` script)."""
TUNE_RESERVED = {"trajectory": "--traj/--train", "sim.T": "--T", "sim.substeps": "the config's substeps",
                 "artefacts": "--artefacts"}
"""Scenario fields that a tune or transfer command sets with its own option, not ``--set``."""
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
    parser.add_argument("--test-family-seed", type=int, default=None, metavar="S",
                        help="seed of the members a --test family:NAME column draws (default: the training "
                             "family seed + 1, members no study trained on)")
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
                        help="tpe (multi-objective TPE with --objectives), cma (CMA-ES from the start gains "
                             "with IPOP restarts), nsga2, cmaes (Optuna's), random, de")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--trials", type=int, default=None,
                        help="the study's target total of trials (default 192): a rerun runs only what is "
                             "missing; 0: only report")
    budget.add_argument("--more", type=int, default=None, metavar="N",
                        help="add N trials to those stored (a complete study goes on)")
    budget.add_argument("--time-budget", type=float, default=None, metavar="S",
                        help="seconds of tuning instead of a trial count")
    parser.add_argument("--restarts", type=int, default=None, metavar="R",
                        help="independent searches with their own sampler seeds, run together; the result "
                             "is the best, with the spread of all on held-out seeds (more adds restarts)")
    parser.add_argument("--seeds", type=int, default=None, metavar="K",
                        help="noise seeds per trial, the same for every trial (default 4)")
    parser.add_argument("--artefacts", default=None, metavar="PROFILE",
                        help="artefact profile (default paper)")
    parser.add_argument("--retune", action="store_true", default=None,
                        help="also re-tune on every other trajectory of the transfer matrix")
    parser.add_argument("--core", default=None, choices=CORES,
                        help="compiled core: scalar (default), exact (lane vectors, the same bits) or "
                             "fast (lane vectors with vector trig: statistically equal, a study of its own)")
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
    parser.add_argument("--set", dest="scenario", action="append", default=None, metavar="DOTTED=VALUE",
                        help=SET_HELP)
    parser.add_argument("--batch-size", type=int, default=None, help="trials per batched call (default 16)")
    parser.add_argument("--sampler-seed", type=int, default=None, help="seed of the sampler (default 0)")
    parser.add_argument("--pick", default=None, metavar="knee|N",
                        help="a multi-objective run: write Pareto-front row N of pareto.csv (or the knee) "
                             "as a gains file pick-N.json in the run directory (best.json form), e.g. with "
                             "--resume RUN_DIR --more 0")
    parser.add_argument("--no-stage1", action="store_true", help="do not enqueue pole-placement gains")
    parser.add_argument("--no-plots", action="store_true", help="do not write PNGs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def options(args: argparse.Namespace) -> TuneOptions:
    """The parsed command line as :class:`tuning.launch.TuneOptions`."""
    from tuning.launch import OPTION_KEYS, TuneOptions

    settings = {k: getattr(args, k) for k in OPTION_KEYS if getattr(args, k) is not None}
    if "scenario" in settings:
        settings["scenario"] = scenario_sets(settings["scenario"], reserved=TUNE_RESERVED)
    return TuneOptions(settings=settings, traj=args.traj, train=args.train, test=args.test,
                       robust_draws=args.robust_draws, objectives=args.objectives,
                       constraints=args.constraint, config=args.config, bounds=tuple(args.bound),
                       transfer=args.transfer, more=args.more, stage1=not args.no_stage1,
                       progress=not args.no_progress, plots=not args.no_plots)


def _command(args: argparse.Namespace) -> list[str]:
    """The command line as typed (the ``tune`` script, ``capri tune``), or rebuilt from the
    parsed options when ``capri_gym.cli.main`` was called with an argument list."""
    if _TYPED:
        return list(_TYPED)
    if sys.argv[1:2] == ["tune"]:
        return [Path(sys.argv[0]).name, *sys.argv[1:]]
    out = ["capri", "tune"]
    for key, value in vars(args).items():
        flag = "--set" if key == "scenario" else "--" + key.replace("_", "-")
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


def run(args: argparse.Namespace) -> int:
    """Tune (:mod:`tuning.launch`), print each run's summary table."""
    import optuna

    from capri_gym.commands.checks import writable_dir
    from tuning.launch import check_more, resume_run, tune_controllers
    from tuning.summary import print_run_summary

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    command = _command(args)
    check_more(args.more)
    if args.pick is not None and args.pick != "knee" and not args.pick.isdigit():
        raise ValueError(f"--pick {args.pick!r}: allowed: knee or a row number of pareto.csv (0, 1, ...)")
    if args.resume:
        result = resume_run(Path(args.resume), options(args), command, args.controller)
        print_run_summary(result)
        _pick(args.pick, [result])
        return 0
    results, summary = tune_controllers(args.controller, options(args), Path(args.out), command,
                                        resume=args.resume == "",
                                        check_out=lambda out: writable_dir(out, "--out"),
                                        on_result=print_run_summary)
    _pick(args.pick, list(results.values()))
    if summary is not None:
        print(f"\nsummary of every controller: {summary}")
    return 0


def _pick(which: str | None, results: Sequence[Any]) -> None:
    """``--pick``: write the front point of every run as a gains file."""
    from tuning.tune_set import pick_front_point

    for result in results if which is not None else ():
        path = pick_front_point(result.run_dir, which)
        print(f"--pick {which}: wrote {path} (use it as --gains {path})")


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
