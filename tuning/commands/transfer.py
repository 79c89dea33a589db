"""``capri transfer``: evaluate a gains file (or the paper's gains) on every trajectory.

The same objective and seeds as ``tune`` (``configs/tuning.yaml`` and the options below);
the gains are frozen, e.g. ``--gains results/sli/traj1/<run>/best.json`` or ``--gains paper``
(the paper's column of each trajectory) or ``--gains paper:1`` (trajectory-1 gains on all).
"""

from __future__ import annotations

import argparse

from capri_gym.commands.checks import GAINS_FILE_HELP, SET_HELP
from capri_gym.controllers import controller_names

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
    parser.add_argument("--set", dest="scenario", action="append", default=None, metavar="DOTTED=VALUE",
                        help=SET_HELP)
    parser.add_argument("--config", default=None, metavar="FILE", help="tuning settings (objective, seeds)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="write transfer.json (with provenance) here")


def run(args: argparse.Namespace) -> int:
    """Print the matrix (:func:`tuning.launch.frozen_transfer`); write it with ``--out``."""
    from capri_gym.commands.checks import scenario_sets, writable_dir
    from capri_gym.provenance import write_json
    from tuning import report
    from tuning.commands.tune import TUNE_RESERVED
    from tuning.launch import frozen_transfer

    out = writable_dir(args.out, "--out") if args.out else None
    settings = {k: getattr(args, k) for k in ("seeds", "artefacts", "T")}
    if args.scenario:
        settings["scenario"] = scenario_sets(args.scenario, reserved=TUNE_RESERVED)
    result = frozen_transfer(args.controller, args.gains, args.traj, settings, args.config)
    cfg = result.config
    print(f"{result.controller}: gains {args.gains} on {len(result.trajectories)} trajectories, seeds "
          f"{list(cfg.seed_list)}, artefacts {cfg.artefacts}, T = {cfg.T:g} s")
    print(report.text_table(report.transfer_table(result.matrix)))
    for line in report.transfer_legend(result.matrix):
        print(f"  {line}")
    if out is not None:
        path = write_json(out / "transfer.json", result.to_dict())
        print(f"wrote {path} (the matrix above with the gains of every cell, the settings and provenance)")
    else:
        print("nothing written (--out DIR writes transfer.json)")
    return 0
