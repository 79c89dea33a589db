"""``capri info``: the plant, its variant, the flexible mode, and trajectory feasibility."""

from __future__ import annotations

import argparse
import math
import time

from capri_gym.model import VARIANTS, PlantParams, flexible_mode

HELP = "show the plant parameters, the flexible mode and (--traj N) a trajectory's feasibility"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri info``."""
    parser.add_argument("--variant", default="chain25", help=f"inertia variant: {', '.join(VARIANTS)}")
    parser.add_argument("--traj", action="append", default=None, metavar="N",
                        help="trajectory 1, 2, 3 or a user file; repeat for several")
    parser.add_argument("--saturation", default="7.5,7.5",
                        help="torque limits 'tau1,tau2' (N m, link side) or 'none'")
    parser.add_argument("--T", type=float, default=20.0, help="duration for the feasibility check (s)")
    parser.add_argument("--fields", action="store_true",
                        help="list every Scenario field that --set DOTTED=VALUE takes, with its value "
                             "in the default scenario (the paper profile, trajectory 1)")


def parse_saturation(text: str) -> tuple[float, float] | None:
    """'7.5,7.5' -> (7.5, 7.5); 'none' -> None."""
    if text.strip().lower() == "none":
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"--saturation {text!r}: expected two positive torques 'tau1,tau2' or 'none'")
    return values


def run(args: argparse.Namespace) -> int:
    """Print the report."""
    from capri_gym import __version__
    from capri_gym.commands.checks import episode_length
    from capri_gym.feasibility import feasibility
    from capri_gym.trajectories import make_reference

    episode_length(args.T)
    if args.fields:
        return _fields()
    params = PlantParams.variant(args.variant)
    saturation = parse_saturation(args.saturation)
    refs = [(spec, make_reference(spec)) for spec in args.traj or []]  # validate before printing
    print(f"capri-gym {__version__}: Capri 2-DOF arm, elastic joint 2 (variant {args.variant})")
    print(f"{'parameter':<6} {'value':>12}  {'unit':<9} provenance")
    for name, value, unit, prov in params.describe():
        print(f"{name:<6} {value:>12.6g}  {unit:<9} {prov}")
    print(f"derived: h = {params.h:.6g}, d11 = {params.d11:.6g}, d22 = {params.d22:.6g} kg m^2, "
          f"N = {params.N:.4g}, torque per ampere = {params.torque_per_amp:.4g} N m/A")
    for phi in (0.0, math.pi / 2):
        w = flexible_mode(params, phi)
        print(f"flexible mode at phi = {phi:.4f} rad: {w:.3f} rad/s ({w / 2 / math.pi:.3f} Hz)")
    for spec, ref in refs:
        t0 = time.perf_counter()
        f = feasibility(params, ref, T=args.T, saturation=saturation)
        print(f"trajectory {spec} ({ref.name}): feed-forward torque peak "
              f"({f.peak[0]:.2f}, {f.peak[1]:.2f}) N m, steady ({f.steady_peak[0]:.2f}, "
              f"{f.steady_peak[1]:.2f}) N m, limits {f.limit}, fraction over the limit "
              f"({f.fraction_over[0]:.3f}, {f.fraction_over[1]:.3f}), peak spring deflection "
              f"{f.peak_p22_offset:.4f} rad -> {'feasible' if f.feasible else 'NOT feasible'} "
              f"[{time.perf_counter() - t0:.2f} s]")
    return 0


def _fields() -> int:
    """``--fields``: every dotted Scenario name and its default value."""
    from capri_gym.scenario import Scenario

    s = Scenario()
    width = max(len(n) for n in s.fields())
    for name in s.fields():
        value = s.value(name)
        if name.count(".") == 0 or (name.startswith("artefacts.") and name.count(".") == 1
                                    and hasattr(value, "__dataclass_fields__")):
            print(name)  # a whole field: set it by name (a profile, a variant, ...) or by its parts
            continue
        print(f"  {name:<{width}} {value!r}")
    return 0
