"""The stage-1 report: gains against the paper's, target against achieved poles per loop."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from capri_gym.controllers import controller_entry, controller_names
from tuning.poles.placement import PolePlacement, initial_gains

__all__ = ["format_report", "main"]


def _fmt(z: complex) -> str:
    return f"{z.real:9.2f}" if abs(z.imag) < 1e-9 * max(1.0, abs(z)) else f"{z.real:9.2f}{z.imag:+.2f}j"


def format_report(placement: PolePlacement) -> str:
    """Plain-text report: gains against the paper's, then target vs achieved poles per loop."""
    pl = placement
    head = (f"{pl.controller}: stage-1 pole placement, speed {pl.speed:g} rad/s, "
            f"gain_scale {pl.gain_scale:g}, status {pl.status}")
    lines = [head] if pl.supported else [head, f"  not supported: {pl.reason}"]
    lines += ["", f"  {'gain':<6} {'stage 1':>10} {'paper':>10}   (paper units)"]
    lines += [f"  {n:<6} {v:10.4g} {pl.paper_gains[n]:10.4g}" for n, v in pl.gains.items()]
    for lp in pl.loops:
        lines += ["", f"  {lp.loop}: {lp.formula}",
                  f"  {'#':>3} {'target':>10} {'achieved':>22} {'rel err':>9}"]
        rows = zip(lp.target_poles, lp.achieved_poles, lp.rel_pole_errors)
        lines += [f"  {i:>3} {_fmt(t):>10} {_fmt(a):>22} {e:9.3f}" for i, (t, a, e) in enumerate(rows, 1)]
        lines.append(f"  max rel pole error {lp.max_rel_pole_error:.3g}, coefficient residual "
                     f"{lp.residual:.3g}, objective {lp.objective:.3g} (lower bound {lp.lower_bound:.3g}), "
                     f"{lp.status}")
    lines += ["", f"  overall: max rel pole error {pl.max_rel_pole_error:.3g}, residual {pl.residual:.3g}"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tuning.poles [CONTROLLER ...] [--speed S]``: print the reports."""
    parser = argparse.ArgumentParser(prog="python -m tuning.poles",
                                     description="Stage 1 of tune: gains by structured pole placement.")
    names = [n for n in controller_names() if controller_entry(n).poles is not None]
    parser.add_argument("controllers", nargs="*", default=names, help=", ".join(names))
    parser.add_argument("--speed", type=float, default=None, help="joint-2 target speed, rad/s")
    args = parser.parse_args(argv)
    for name in args.controllers:
        print(format_report(initial_gains(name, speed=args.speed)), end="\n\n")
    return 0
