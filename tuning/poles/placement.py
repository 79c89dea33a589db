"""Stage-1 gains by structured pole placement: :func:`initial_gains` and its results."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.config import check_keys, load_config
from capri_gym.controllers.structure import LOOPS, Loop, SingleLink
from capri_gym.model import PlantParams
from tuning.poles.convex import place_loop
from tuning.poles.polynomials import (
    gain_tables,
    is_real,
    match,
    numeric_w,
    poly,
    positive,
    residual,
    roots,
    structure_of,
    to_si,
    to_table_units,
)

__all__ = ["LoopPlacement", "PolePlacement", "initial_gains"]

_CONFIG_KEYS = ("speed", "spread", "joint1_speed_ratio", "scan_points", "solver")


@dataclass(frozen=True)
class LoopPlacement:
    """Placement of one loop (``joint1`` or ``joint2``).

    Attributes
    ----------
    loop, formula
        Loop name and its closed-loop polynomial (link-side SI gains).
    target_poles, achieved_poles
        Target poles and the achieved closed-loop poles matched to them, 1/s.
    rel_pole_errors, max_rel_pole_error
        |achieved - target| / |target| per pole and its maximum.
    residual
        ||c / t - 1||_2 over the lower coefficients of the full monic polynomial.
    objective, lower_bound
        Optimised factor-wise squared residual and a certified lower bound of it (equal for
        exact convex problems, the McCormick relaxation for bilinear loops; nan if unsolved).
    status
        cvxpy status of the final solve, or ``"unsupported"``.
    """

    loop: str
    formula: str
    target_poles: tuple[complex, ...]
    achieved_poles: tuple[complex, ...]
    rel_pole_errors: tuple[float, ...]
    max_rel_pole_error: float
    residual: float
    objective: float
    lower_bound: float
    status: str


@dataclass(frozen=True)
class PolePlacement:
    """Result of :func:`initial_gains`.

    Attributes
    ----------
    controller, supported, reason
        Controller name; whether stage 1 applies; why not (empty when supported).
    gains, paper_gains
        Stage-1 gains and the paper's trajectory-1 gains, PAPER units (torque-type gains are
        link-side SI / gain_scale; lambdas in 1/s), keyed by the paper's names.
    target_poles, achieved_poles
        Per loop (``joint1``, ``joint2``), 1/s; achieved poles in the order of the targets.
    max_rel_pole_error, residual
        Worst relative pole error and worst coefficient residual over both loops.
    status
        ``"optimal"`` when every solve was, else the first other cvxpy status, or
        ``"unsupported"``.
    speed, gain_scale, loops
        Joint-2 target speed (rad/s; not used when explicit target poles were given), the gain
        convention, the per-loop details.
    """

    controller: str
    supported: bool
    reason: str
    gains: dict[str, float]
    paper_gains: dict[str, float]
    target_poles: dict[str, tuple[complex, ...]]
    achieved_poles: dict[str, tuple[complex, ...]]
    max_rel_pole_error: float
    residual: float
    status: str
    speed: float
    gain_scale: float
    loops: tuple[LoopPlacement, ...]


def _settings() -> dict[str, Any]:
    cfg = load_config("poles")
    check_keys(cfg, _CONFIG_KEYS, "keys in configs/poles.yaml")
    missing = sorted(set(_CONFIG_KEYS) - set(cfg))
    if missing:
        raise ValueError(f"configs/poles.yaml lacks {missing}")
    if not isinstance(cfg["scan_points"], int) or cfg["scan_points"] < 3:
        raise ValueError(f"configs/poles.yaml: scan_points must be an integer >= 3, "
                         f"got {cfg['scan_points']!r}")
    return cfg


def _bounds(controller: str, defaults: Mapping[str, tuple[float, float]],
            overrides: Mapping[str, tuple[float, float]] | None) -> dict[str, tuple[float, float]]:
    """Gain bounds in paper units: the specification's, replaced by ``overrides``."""
    bounds = dict(defaults)
    for name, pair in (overrides or {}).items():
        if name not in bounds:
            raise ValueError(f"bounds: {name!r} is not a gain of {controller}; "
                             f"allowed: {', '.join(defaults)}")
        lo, hi = (float(v) for v in pair)
        if not (0.0 < lo < hi < math.inf):
            raise ValueError(f"bounds for {name} must satisfy 0 < lo < hi < inf, got {tuple(pair)!r}")
        bounds[name] = (lo, hi)
    return bounds


def _default_targets(speed: float, spread: float, ratio: float) -> dict[str, tuple[complex, ...]]:
    def poles(s: float, n: int) -> tuple[complex, ...]:
        return tuple(complex(-s * r) for r in np.geomspace(1.0 / spread, spread, n))

    return {"joint1": poles(ratio * speed, 2), "joint2": poles(speed, 4)}


def _check_targets(targets: Mapping[str, Sequence[complex]]) -> dict[str, tuple[complex, ...]]:
    check_keys(targets, LOOPS, "target loops")
    if set(targets) != set(LOOPS):
        raise ValueError(f"target poles need both loops {LOOPS}, got {sorted(targets)}")
    out = {}
    for loop, n in zip(LOOPS, (2, 4)):
        poles = tuple(complex(p) for p in targets[loop])
        real = len(poles) == n and is_real(np.poly(poles))
        if not real or any(not p.real < 0 for p in poles):
            raise ValueError(f"target poles of {loop} must be {n} values with negative real parts, "
                             f"complex ones in conjugate pairs; got {poles!r}")
        out[loop] = poles
    return out


def _loop_result(name: str, loop: Loop, poly: np.ndarray, target: tuple[complex, ...], objective: float,
                 lower_bound: float, status: str) -> LoopPlacement:
    achieved, errors = match(roots(poly), target)
    return LoopPlacement(name, loop.formula, target, achieved, errors, max(errors), residual(poly, target),
                         objective, lower_bound, status)


def initial_gains(controller: str, speed: float | None = None, plant: PlantParams | None = None,
                  gain_scale: float = 0.25, bounds: dict[str, tuple[float, float]] | None = None, *,
                  spread: float | None = None,
                  target_poles: Mapping[str, Sequence[complex]] | None = None) -> PolePlacement:
    """Stage-1 gains of ``controller`` by structured pole placement of its single-link loops.

    Parameters
    ----------
    controller
        ``pd, sli, spb, c1, c2, c3, c4``, or a registered controller with a pole structure.
    speed
        Joint-2 target speed in rad/s (default ``configs/poles.yaml``); joint 1 is placed at
        ``joint1_speed_ratio * speed``.
    plant
        Plant parameters (default :meth:`PlantParams.default`); d11, d22, J22 and k are used.
    gain_scale
        Paper (table) units -> link-side SI factor of the torque-type gains (section 5).
    bounds
        ``{gain: (lo, hi)}`` in paper units, 0 < lo < hi, replacing the gain specification's
        bounds of ``configs/controllers.yaml`` for the named gains.
    spread
        Target poles are spread geometrically over ``[speed / spread, speed * spread]`` (>= 1).
    target_poles
        Explicit targets ``{"joint1": 2 poles, "joint2": 4 poles}`` (1/s, negative real
        parts, conjugate pairs allowed) instead of ``speed`` and ``spread``.

    Returns
    -------
    PolePlacement
        Gains in paper units, target and achieved poles per loop, errors and solver status.
        For unsupported controllers (c2, c3, c4) the paper's gains and their poles.
    """
    structure = structure_of(controller)
    cfg = _settings()
    speed = positive("speed", cfg["speed"] if speed is None else speed)
    spread = positive("spread", cfg["spread"] if spread is None else spread)
    if spread < 1.0:
        raise ValueError(f"spread must be >= 1, got {spread!r}")
    gain_scale = positive("gain_scale", gain_scale)
    plant = plant or PlantParams.default()
    torque, default_bounds, paper = gain_tables(controller)
    box = to_si(dict.fromkeys(torque, 1.0), torque, gain_scale)
    bounds_si = {n: (lo * box[n], hi * box[n])
                 for n, (lo, hi) in _bounds(controller, default_bounds, bounds).items()}
    targets = _check_targets(target_poles) if target_poles is not None else _default_targets(
        speed, spread, positive("joint1_speed_ratio", cfg["joint1_speed_ratio"]))
    p = SingleLink.from_plant(plant, gain_scale)
    paper_si = to_si(paper, torque, gain_scale)
    supported = not structure.unsupported
    gains_si, loops = dict(paper_si), []
    for name, loop in zip(LOOPS, structure.loops):
        objective, lower, status = math.nan, math.nan, "unsupported"
        if supported:
            chosen, lower = place_loop(loop, p, targets[name], bounds_si, paper_si, cfg["solver"],
                                        int(cfg["scan_points"]))
            gains_si.update(chosen.gains)
            objective, status = chosen.objective, chosen.status
        c = poly(loop.factors(gains_si, numeric_w(loop, gains_si), p))
        loops.append(_loop_result(name, loop, c, targets[name], objective, lower, status))
    statuses = [lp.status for lp in loops if lp.status != "optimal"]
    return PolePlacement(
        controller=controller, supported=supported, reason=structure.unsupported,
        gains=to_table_units({n: gains_si[n] for n in paper}, torque, gain_scale),
        paper_gains=paper, target_poles={lp.loop: lp.target_poles for lp in loops},
        achieved_poles={lp.loop: lp.achieved_poles for lp in loops},
        max_rel_pole_error=max(lp.max_rel_pole_error for lp in loops),
        residual=max(lp.residual for lp in loops), status=statuses[0] if statuses else "optimal",
        speed=speed, gain_scale=gain_scale, loops=tuple(loops))
