"""``capri study NAME``: run a study of ``configs/studies/`` and write its report.

Every cell is cached by the hash of its settings (``<out>/.cache``): an interrupted study
resumes, an edited one recomputes only what changed. ``--quick`` runs the file's small
variant (few points, small budgets) into ``results/studies/<name>-quick``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

HELP = "run a study of the paper's open questions (configs/studies/NAME.yaml) and write its report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri study``."""
    parser.add_argument(
        "name", metavar="NAME", help="stiffness, period, sensors, uncertainty, identify or a study file"
    )
    parser.add_argument(
        "--quick", action="store_true", help="the file's quick variant (few points, small budgets)"
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="report folder (default results/studies/NAME, NAME-quick with --quick)",
    )
    parser.add_argument("--cache", default=None, metavar="DIR", help="cell cache (default OUT/.cache)")
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="local processes (default 2; 1 runs in this process)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the cells on a Dask distributed scheduler, e.g. tcp://host:8786",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite the report (answer, figures, README) from the folder's results.json: after "
        "a change to the answer rules, no cell recomputed; the study file must be the one it was run with",
    )


def run(args: argparse.Namespace) -> int:
    """Run the study; print where the report is."""
    from tuning.experiments.studies.run import run_named_study

    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    command = (
        ["capri", "study", *sys.argv[2:]] if sys.argv[1:2] == ["study"] else ["capri", "study", args.name]
    )
    if args.report_only:
        from tuning.experiments.studies.run import rewrite_report

        res = rewrite_report(args.name, args.quick, None if args.out is None else Path(args.out),
                             [*command, *([] if "--report-only" in command else ["--report-only"])])
        print(f"study {res.spec.name}: report rewritten from {res.out / 'results.json'} "
              f"({len(res.rows)} rows, no cell recomputed); {res.out / 'README.md'}")
        return 0
    res = run_named_study(
        args.name,
        args.quick,
        None if args.out is None else Path(args.out),
        None if args.cache is None else Path(args.cache),
        args.workers,
        args.scheduler,
        not args.no_progress,
        command,
    )
    s = res.stats
    if hasattr(res, "result"):  # an identification study
        r = res.result
        wins = sum(f["heldout"]["fitted"] < f["heldout"]["trivial"] for f in r["folds"])
        print(f"study {res.spec.name}: {len(r['trials'])} fit trials, {s.computed} cell evaluations in "
              f"{s.wall_s:.0f} s; best loss {r['fit']['best']['loss']:.3g}; the fit beats the trivial "
              f"predictor in {wins} of {len(r['folds'])} held-out folds; report {res.out / 'README.md'}")
        print(f"rerun: {shlex.join(command)}")
        return 0
    print(
        f"study {res.spec.name}: {s.total} cells ({s.computed} computed, {s.cached} cached) in "
        f"{s.wall_s:.0f} s; report {res.out / 'README.md'}"
    )
    print(f"rerun: {shlex.join(command)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m tuning.experiments.studies.command NAME ...``: the same as ``capri study NAME ...``."""
    parser = argparse.ArgumentParser(prog="capri study", description=HELP)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"capri study: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
