"""``capri reproduce``: the paper's Tables 1-2, Figures 3-32 and findings, in simulation."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from capri_gym.cli import UsageError
from capri_gym.commands.checks import episode_length, writable_dir

HELP = "reproduce the paper: Tables 1-2 side by side, figures, findings scorecard (results/paper)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri reproduce``."""
    parser.add_argument("--artefacts", action="append", default=None, metavar="PROFILE",
                        help="artefact profile(s) to run, repeatable or comma-separated "
                             "(default from the config: ideal and paper)")
    parser.add_argument("--seeds", type=int, default=None, metavar="K",
                        help="seeds per column for profiles with noise (default 8)")
    parser.add_argument("--out", default="results/paper", metavar="DIR", help="report folder")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="experiment matrix and paper numbers (default configs/reproduce.yaml)")
    parser.add_argument("--T", type=float, default=None,
                        help="run length (s, default 20; shorter runs use their second half as window)")
    parser.add_argument("--no-figures", action="store_true", help="do not draw the PNGs")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def process_age() -> float:
    """Seconds since this process started (0 where /proc is not available)."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return max(0.0, uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def run(args: argparse.Namespace) -> int:
    """Run the reproduction and print the scorecard."""
    # the whole process when it was started for this command, else (e.g. called from Python) from here
    own = "reproduce" in sys.argv[1:3]
    started = time.perf_counter() - (process_age() if own else 0.0)
    from capri_gym.reproduce import load_repro_config, reproduce
    from capri_gym.reproduce.tables import case_label

    if args.T is not None:
        episode_length(args.T)
    cfg = load_repro_config(args.config)
    changes: dict = {}
    if args.artefacts:
        names = [a.strip() for item in args.artefacts for a in item.split(",")]
        changes["artefacts"] = tuple(a for a in names if a)
    if args.seeds is not None:
        if args.seeds < 1:
            raise UsageError(f"--seeds {args.seeds}: expected K >= 1")
        changes["seeds"] = args.seeds
    if args.T is not None:
        changes["T"] = args.T
    cfg = cfg.replace(**changes)
    writable_dir(args.out, "--out")
    command = (f"capri reproduce --artefacts {','.join(cfg.artefacts)} --seeds {cfg.seeds} --out {args.out}"
               + (f" --config {args.config}" if args.config else "") + (f" --T {args.T:g}" if args.T else "")
               + (" --no-figures" if args.no_figures else ""))
    report = reproduce(cfg, args.out, command=command, figures=not args.no_figures,
                       progress=None if args.quiet else print, started=started)
    for source, items in report.scorecards.items():
        name = "paper's tables" if source == "paper_tables" else case_label(source)
        print(f"{name}: " + "; ".join(f"{f.key} {v.status}" for f, v in items))
    others = len(report.files) - 1 + len(report.figures)
    print(f"wrote {Path(args.out) / 'README.md'} and {others} other files "
          f"in {report.results.timing['total']:.1f} s")
    return 0
