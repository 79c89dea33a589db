"""``capri transfer``: evaluate a gains file (or the paper's gains) on every trajectory.

The same objective and seeds as ``tune`` (``configs/tuning.yaml`` and the options below);
the gains are frozen, e.g. ``--gains results/sli/traj1/<run>/best.json`` or ``--gains paper``
(the paper's column of each trajectory) or ``--gains paper:1`` (trajectory-1 gains on all).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from capri_gym.commands.checks import GAINS_FILE_HELP
from capri_gym.controllers import controller_names
from capri_gym.trajectories import paper_trajectory

HELP = "evaluate frozen gains (a gains file or the paper's) on trajectories 1, 2, 3 and user ones"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri transfer``."""
    parser.add_argument("--controller", required=True, metavar="NAME", help=", ".join(controller_names()))
    parser.add_argument("--gains", required=True, metavar="FILE|paper|paper:N",
                        help="a gains JSON file (e.g. a run's best.json), paper (each trajectory's own "
                             "column) or paper:N (trajectory N's column on all); a gains file is "
                             + GAINS_FILE_HELP)
    parser.add_argument("--traj", action="append", default=None, metavar="TRAJ",
                        help="trajectories (default 1 2 3); repeatable, user files allowed")
    parser.add_argument("--seeds", type=int, default=None, metavar="K", help="noise seeds (default 4)")
    parser.add_argument("--artefacts", default=None, metavar="PROFILE",
                        help="artefact profile (default paper)")
    parser.add_argument("--T", type=float, default=None, help="episode length (s, default 20)")
    parser.add_argument("--config", default=None, metavar="FILE", help="tuning settings (objective, seeds)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="write transfer.json (with provenance) here")


def run(args: argparse.Namespace) -> int:
    """Print the matrix; write it with ``--out``."""
    from capri_gym.artefacts import get_profile
    from capri_gym.commands.checks import writable_dir
    from capri_gym.controllers import get_controller
    from capri_gym.provenance import provenance, write_json
    from tuning import report
    from tuning.config import load_tune_config
    from tuning.objective import Objective
    from tuning.run import make_setting, resolve_traj
    from tuning.transfer import transfer_matrix

    cfg = load_tune_config(args.config)
    changes = {k: getattr(args, k) for k in ("seeds", "artefacts", "T") if getattr(args, k) is not None}
    cfg = cfg.replace(**changes)
    get_profile(cfg.artefacts)
    ctrl = get_controller(args.controller)
    trajs = [resolve_traj(t) for t in (args.traj or cfg.transfer_trajectories)]
    out = writable_dir(args.out, "--out") if args.out else None
    per_traj = {}
    if args.gains == "paper":
        if not all(paper_trajectory(t) is not None for t in trajs):
            raise ValueError("--gains paper needs trajectories 1-3 (the paper's columns); for a user "
                             "trajectory use --gains paper:1")
        gain_sets = {}
        per_traj = {t: {"paper": ctrl.gains("paper", t)} for t in trajs}
    else:
        try:
            gains = ctrl.gains(args.gains, 1)  # the same check as simulate's
        except ValueError as exc:
            raise ValueError(f"--gains {args.gains!r}: {exc}; allowed: a gains file of controller "
                             f"{ctrl.name}, paper or paper:N") from None
        gain_sets = {Path(args.gains).name if Path(args.gains).suffix else args.gains: gains}
    setting = make_setting(ctrl.name, trajs[0], cfg)
    objective = Objective(setting.evaluate, cfg.seed_list, cfg.T, cfg.objective)
    matrix = transfer_matrix(setting, gain_sets, trajs, objective, per_traj)
    print(f"{ctrl.name}: gains {args.gains} on {len(trajs)} trajectories, seeds {list(cfg.seed_list)}, "
          f"artefacts {cfg.artefacts}, T = {cfg.T:g} s")
    print(report.text_table(report.transfer_table(matrix)))
    for line in report.transfer_legend(matrix):
        print(f"  {line}")
    if out is not None:
        path = write_json(out / "transfer.json", {
            "controller": ctrl.name, "gains": args.gains, "seeds": list(cfg.seed_list), "matrix": matrix,
            "config": cfg.to_dict(), "provenance": provenance(seeds=list(cfg.seed_list))})
        print(f"wrote {path} (the matrix above with the gains of every cell, the settings and provenance)")
    else:
        print("nothing written (--out DIR writes transfer.json)")
    return 0
