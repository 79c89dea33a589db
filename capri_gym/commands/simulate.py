"""``capri simulate``: one closed-loop run of a paper controller, summary, JSON or figure."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import yaml

from capri_gym import _numba_cache
from capri_gym.cli import UsageError
from capri_gym.commands.checks import (
    GAINS_FILE_HELP,
    MAX_TRACE_SECONDS,
    SET_HELP,
    episode_length,
    scenario_sets,
    writable_file,
)
from capri_gym.commands.info import parse_saturation
from capri_gym.controllers import controller_names

COMPILE_NOTICE = "compiling the simulation kernels (first run only, ~10-20 s)"

HELP = "simulate a paper controller on a trajectory: err1/err2, torques, --json, --plot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``capri simulate``."""
    parser.add_argument("--controller", required=True, help=", ".join(controller_names()))
    parser.add_argument("--traj", default="1", help="trajectory 1, 2, 3 or a user definition file")
    parser.add_argument("--gains", default=None, metavar="paper|paper:N|FILE.json",
                        help="'paper' (the trajectory's column; the default, paper:1 on a user "
                             "trajectory), 'paper:N' (trajectory N's column) or a JSON gains file "
                             + GAINS_FILE_HELP)
    parser.add_argument("--x0", default="zero", help="'zero' (rest) or 'offset' (p12 = p22 = 0.4 rad)")
    parser.add_argument("--saturation", default="profile",
                        help="torque limits 'tau1,tau2' (N m, link side), 'none', or 'profile' (the "
                             "default: the artefact profile's own, 7.5,7.5 on paper and ideal)")
    parser.add_argument("--artefacts", default="paper",
                        help="artefact profile: paper (default, the rig's sensors), ideal (exact state), ...")
    parser.add_argument("--seed", type=int, default=0, help="run seed (noise, mismatch), >= 0")
    parser.add_argument("--seeds", type=int, default=None, metavar="K",
                        help="run seeds --seed .. --seed+K-1 and print each seed's metrics and their "
                             "means over the seeds that did not fail, as a study cell does")
    parser.add_argument("--set", action="append", default=None, metavar="DOTTED=VALUE", help=SET_HELP)
    parser.add_argument("--T", type=float, default=20.0, help=f"duration (s), at most {MAX_TRACE_SECONDS:g}")
    parser.add_argument("--Ts", type=float, default=1e-3, help="control period (s)")
    parser.add_argument("--substeps", type=int, default=None,
                        help="RK4 steps per control period (default: auto, 2; 6 with friction)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="controller option, e.g. gain_scale=0.5, kc=50, spb_correction=position")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="FILE.png", help="draw errors p11~, p12~ and inputs Ic1, Ic2")


def parse_options(items: list[str]) -> dict[str, Any]:
    """['kc=50', 'c4_base=p12'] -> {'kc': 50, 'c4_base': 'p12'} (values via yaml.safe_load)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--option {item!r}: expected KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def run(args: argparse.Namespace) -> int:
    """Run, then print a summary or JSON and optionally save the figure."""
    from capri_gym.controllers import get_controller
    from capri_gym.rollout import keyword_scenario, run_scenario_one
    from capri_gym.sim import SimConfig
    from capri_gym.trajectories import make_reference

    if args.x0 not in ("zero", "offset"):
        raise UsageError(f"--x0 {args.x0!r}: expected 'zero' or 'offset'")
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: expected an integer >= 1")
    if args.seeds is not None and args.plot:
        raise UsageError("--plot draws one run: leave out --seeds, or --plot")
    sets = scenario_sets(args.set, reserved={"trajectory": "--traj", "sim.T": "--T", "sim.Ts": "--Ts",
                                             "sim.substeps": "--substeps", "x0": "--x0"})
    figure = writable_file(args.plot, "--plot", ".png") if args.plot else None
    ref = make_reference(args.traj)
    gains, note = _gains_spec(args.gains, args.traj, ref)
    sim = SimConfig(Ts=args.Ts, substeps=args.substeps, T=episode_length(args.T))
    ctrl = get_controller(args.controller, **parse_options(args.option))
    saturation = "profile" if args.saturation == "profile" else parse_saturation(args.saturation)
    scenario = keyword_scenario(ctrl, args.traj, args.T, "offset" if args.x0 == "offset" else None,
                                saturation, args.artefacts, None, sim)
    if sets:  # as a study cell: the controller believes the plant as set, unless belief.* is set
        scenario = _field_error_as_usage(scenario.replace, **{"belief": None, **sets})
    if _numba_cache.is_cold():
        print(COMPILE_NOTICE, file=sys.stderr, flush=True)
    if args.seeds is not None:
        return _seed_statistics(args, scenario, ctrl, gains, sets)
    result = run_scenario_one(scenario, ctrl, gains, args.seed)
    if figure is not None:
        figure.parent.mkdir(parents=True, exist_ok=True)
        plot(result, str(figure))
    summary = {**result.summary(), "gains_spec": gains, **_stamp(sets)}
    if args.json:
        print(json.dumps(_finite_or_null(summary)))
    else:
        print(_text(summary, note))
        if figure is not None:
            print(f"figure: {figure}")
    return 0


def _stamp(sets: dict[str, Any]) -> dict[str, Any]:
    from capri_gym import __version__
    from capri_gym.provenance import git_commit

    return {"set": sets, "version": __version__, "git_commit": git_commit()["commit"]}


def _field_error_as_usage(fn: Any, **kwargs: Any) -> Any:
    try:
        return fn(**kwargs)
    except ValueError as exc:
        raise UsageError(f"--set: {exc}") from None


def _seed_statistics(args: argparse.Namespace, scenario: Any, ctrl: Any, gains: str,
                     sets: dict[str, Any]) -> int:
    """``--seeds K``: the seeds as lanes of one batch, each seed's metrics and the means."""
    from capri_gym.rollout import run_scenario
    from capri_gym.seed_stats import SEED_STATISTICS, seed_statistics

    seeds = list(range(args.seed, args.seed + args.seeds))
    m = run_scenario(scenario, ctrl, gains, seeds, traces=False).metrics
    stats = seed_statistics(m)
    per_seed = {k: [float(v) for v in m[k]] for k in (*SEED_STATISTICS, "failed")}
    summary = {"controller": ctrl.name, "gains_spec": gains, **stats, "seeds": seeds,
               "per_seed": per_seed, **_stamp(sets)}
    if args.json:
        print(json.dumps(_finite_or_null(summary)))
        return 0
    print(f"{ctrl.name} on {scenario.reference.name}, gains {gains}, seeds {seeds[0]}..{seeds[-1]}: "
          f"{stats['n_failed']}/{len(seeds)} failed" + (f" (settings {sets})" if sets else ""))
    for k in SEED_STATISTICS:
        print(f"  {k:<12} mean {stats[f'{k}_mean']:.6g}  per seed "
              + ", ".join(f"{v:.4g}" for v in per_seed[k]))
    return 0


def _is_user(traj: str) -> bool:
    return str(traj).strip() not in ("1", "2", "3", "traj1", "traj2", "traj3")


def _gains_spec(gains: str | None, traj: str, ref: Any) -> tuple[str, str]:
    """``--gains`` resolved: the default is the paper's column, paper:1 on a user trajectory."""
    if gains is not None:
        if gains == "paper" and _is_user(traj):
            raise UsageError(f"--gains paper on user trajectory {ref.name!r}: the paper has gains for "
                             "trajectories 1-3 only; allowed: paper:1, paper:2, paper:3 or a gains file")
        return gains, ""
    if _is_user(traj):
        return "paper:1", " (default on a user trajectory: the paper's trajectory-1 gains)"
    return "paper", ""


def trajectory_name(described: dict[str, Any]) -> str:
    """'1' for the paper's trajectory 1, the name of a user trajectory."""
    return str(described.get("trajectory") or described.get("name") or "?")


def status_line(s: dict[str, Any]) -> str:
    """'completed', 'diverged at ... (reason)' or 'FAILED: err2 ... above the threshold'."""
    from capri_gym.metrics import FAIL_ERR2

    if s["diverged"]:
        return f"FAILED: diverged at {s['t_diverged']:.3f} s ({s['reason']})"
    if s.get("failed"):
        return (f"FAILED: err2 = {s['err2']:.4g} is above the failure threshold {FAIL_ERR2:g} "
                f"(RMS e12 {s['rms_e12']:.3g} rad); the errors below are not a result")
    return "completed"


def _text(s: dict[str, Any], note: str = "") -> str:
    status = status_line(s)
    gains = ", ".join(f"{k}={v:g}" for k, v in s["gains"].items())
    w0, w1 = s["window"]
    return "\n".join([
        f"controller {s['controller']} on trajectory {trajectory_name(s['trajectory'])} "
        f"({s['gains_spec']}{note}: {gains}), {s['T']:g} s, Ts {s['Ts']:g} s: {status}",
        f"err1 = {s['err1']:.4g}, err2 = {s['err2']:.4g} (1e-4 rad^2 s, {w0:g}-{w1:g} s); "
        f"RMS e12 = {s['rms_e12']:.3g} rad",
        f"max |tau| computed ({s['max_abs_tau'][0]:.3g}, {s['max_abs_tau'][1]:.3g}) N m, "
        f"applied ({s['max_abs_tau_applied'][0]:.3g}, {s['max_abs_tau_applied'][1]:.3g}) N m; "
        f"saturated {100 * s['sat_frac1']:.1f} / {100 * s['sat_frac2']:.1f} % of the time",
    ])


def _finite_or_null(value: Any) -> Any:
    """JSON has no nan/inf: replace them by null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(v) for v in value]
    return value


def plot(result: Any, path: str) -> None:
    """The paper's figure layout: p11~, p12~ (rad) and Ic1, Ic2 (A) versus time (s)."""
    from capri_gym.reproduce.figures import Trace, paper_layout

    traj = trajectory_name(result.provenance["trajectory"])
    paper_layout(path, [Trace(result.t, result.e, result.ic)],
                 f"{result.controller} on trajectory {traj}: "
                 f"err1 = {result.err1:.3g}, err2 = {result.err2:.3g} (1e-4 rad^2 s)", dpi=120)
