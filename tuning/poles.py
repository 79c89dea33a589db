"""Stage 1 of ``tune`` (issue 7): initial gains by structured pole placement with cvxpy.

The paper (Section 4, Remark 3) first designed every controller with link 1 fixed to the
base (p11 = 0), so that link 2 turns about joint 2 on the elastic cable, and placed the
poles of that linear 4th-order loop "for fast, non-oscillatory response"; it notes that
the poles cannot in general be placed arbitrarily because of the structure of the laws.
This module automates that step and reports by how much the targets are missed.

Single-link plant (link-side SI; q = p12, theta = p22, reference 0)::

    d22 q'' + k (q - theta) = 0,    J22 theta'' - k (q - theta) = tau2

and the rigid joint-1 loop ``d11 p11'' = tau1``. For a static state feedback
``tau2 = -(kq q + kt theta + kdq q' + kdt theta')`` the closed loop is::

    d22 J22 s^4 + d22 kdt s^3 + (k (d22 + J22) + d22 kt) s^2 + k (kdq + kdt) s + k (kq + kt)

Each law restricted to joint 2 (gains in link-side SI, Jr = d22 + J22, a = kd22 / d22,
b = k / d22) gives, with the controller's model used for the accelerations and jerks:

=====  =========================================================================  ==========
law    joint-2 closed-loop polynomial                                             structure
=====  =========================================================================  ==========
PD     (d22 s^2 + k)(J22 s^2 + kd2 s + kp2) + k J22 s^2                            affine
SLI    the PD polynomial with kd2 -> u = Jr lam2 + kd22, kp2 -> w = lam2 kd22      bilinear
SPB    d22 J22 s^4 + d22 kp s^3 + k Jr s^2 + k u s + k w                          bilinear
C1     (J22 s^2 + k2 s + k1)(d22 s + kd22)(s + lam2)                               factors
C2/C3  (s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + B) s + a + B lb3]              trilinear
C4     (s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)] trilinear
=====  =========================================================================  ==========

(B = b for C3, B = kc b for C2 with kc = k / gain_scale.) The joint-1 loop is
``d11 s^2 + kd1 s + kp1`` (PD) or ``(d11 s + kd11)(s + lam1)`` (every other law).

How each structure becomes a convex problem (least squares on the target-normalised
coefficients ``c_j / t_j - 1`` of each monic factor, gain bounds as constraints; the lower
bounds are positive, which is the positivity constraint):

* affine (PD): one convex QP.
* factors (C1, joint 1): every factor's coefficients are affine in its own gains. The target
  poles are distributed over the factors in every distinct way (a factor of degree 1 gets a
  real pole, conjugate pairs stay together), one QP per assignment; the best wins.
* bilinear (SLI, SPB): the coefficients are affine in (gains, w) with the product
  w = lam2 kd22 as a new variable. The McCormick envelope of w over the gain box gives a
  convex relaxation whose optimum is a certified *lower bound* on the residual. Its
  solution need not be consistent (w != lam2 kd22), so the consistent optimum is found by
  a scan over lam2 (log grid, then bounded refinement of the best local minima): for fixed
  lam2 the problem is again an exact convex QP (a DPP cvxpy problem with lam2 a parameter).
  The report gives both numbers, so the gap of the relaxation is visible.
* trilinear (C2, C3, C4): not supported. Their coefficients contain a·lb2·lb3 (C2/C3) or
  lam2·kd22·kd33 (C4, where lam2 also appears in both factors); making them affine needs
  several product variables whose consistency conditions are non-convex, and no single
  scan variable leaves an affine problem. The paper's own gains are returned and their
  poles reported against the same targets.

Exact ties (several gain sets with the same residual, e.g. lam2 <-> kd22 / d22 in C1) are
broken by the smallest log-distance to the paper's trajectory-1 gains.

Targets: real poles ``-speed * r_i`` with ``r_i`` geometric over ``[1/spread, spread]``
(joint 2, four poles) and the same for joint 1 (two poles) at ``joint1_speed_ratio * speed``;
defaults in ``configs/poles.yaml``. Structural facts this exposes:

* PD/SLI joint 2 has no gains with four real poles at all: the monic polynomial is
  s^4 + A s^3 + (w^2 + B) s^2 + wz^2 A s + wz^2 B (wz^2 = k/d22, w^2 = k/d22 + k/J22), and
  Newton's inequalities for a real-rooted quartic then require w^2 >= 5 wz^2, i.e.
  d22/J22 >= 4; the Capri arm has 1.41.
* SPB cannot change its s^2 coefficient k Jr / (d22 J22) = (76 rad/s)^2.
* C1 places any real target exactly within the bounds.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
from scipy.optimize import minimize_scalar

from capri_gym.config import check_keys, load_config
from capri_gym.controllers import CONTROLLER_NAMES, gain_spec
from capri_gym.model import PlantParams

__all__ = [
    "CONTROLLERS", "LOOPS", "SingleLink", "LoopPlacement", "PolePlacement",
    "initial_gains", "closed_loop_polynomials", "closed_loop_poles", "format_report", "main",
]

CONTROLLERS = CONTROLLER_NAMES
LOOPS = ("joint1", "joint2")
_CONFIG_KEYS = ("speed", "spread", "joint1_speed_ratio", "scan_points", "solver")
_TIE = 1e-9  # objectives closer than this (squared relative residual) are ties


# ---- plant --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SingleLink:
    """The linearised single-link plant (link 1 fixed), link-side SI.

    Attributes: ``d11`` rigid joint-1 inertia, ``d22`` link-2 inertia about joint 2,
    ``J22`` motor-2 chain inertia (kg m^2), ``k`` cable stiffness (N m/rad), ``kc``
    controller 2's stiffness factor k / gain_scale (capri-model.md section 5).
    """

    d11: float
    d22: float
    J22: float
    k: float
    kc: float

    @property
    def Jr(self) -> float:
        """Rigid joint-2 inertia d22 + J22 of SLI and SPB (kg m^2)."""
        return self.d22 + self.J22

    @classmethod
    def from_plant(cls, plant: PlantParams, gain_scale: float) -> SingleLink:
        """The single-link numbers of ``plant`` (kc = k / gain_scale)."""
        return cls(plant.d11, plant.d22, plant.J22, plant.k, plant.k / gain_scale)


# ---- the laws restricted to one loop: factors (leading coefficient, lower coefficients) ----
# Each function takes the loop's gains in link-side SI (floats, cvxpy variables or
# parameters), w = lam2 * kd22 where the law has that product, and the plant. It returns the
# factors of the closed-loop polynomial, each as (leading constant, [c0, c1, ...]) ascending.
Factors = list[tuple[float, list[Any]]]


def _pd1(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.d11, [g["kp1"], g["kd1"]])]


def _sl1(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.d11, [g["kd11"]]), (1.0, [g["lam1"]])]


def _pd2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    kp2, kd2 = g["kp2"], g["kd2"]
    return [(p.d22 * p.J22, [p.k * kp2, p.k * kd2, p.k * p.Jr + p.d22 * kp2, p.d22 * kd2])]


def _sli2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    u = p.Jr * g["lam2"] + g["kd22"]
    return [(p.d22 * p.J22, [p.k * w, p.k * u, p.k * p.Jr + p.d22 * w, p.d22 * u])]


def _spb2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    u = p.Jr * g["lam2"] + g["kd22"]
    return [(p.d22 * p.J22, [p.k * w, p.k * u, p.k * p.Jr, p.d22 * g["kp"]])]


def _c1_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.J22, [g["k1"], g["k2"]]), (p.d22, [g["kd22"]]), (1.0, [g["lam2"]])]


def _backstepping2(g: Mapping[str, Any], p: SingleLink, kc: float) -> Factors:
    a, lb2, lb3, beta = g["kd22"] / p.d22, g["lb2"], g["lb3"], kc * p.k / p.d22
    cubic = [a * lb2 * lb3 + a + beta * lb3, a * lb2 + a * lb3 + lb2 * lb3 + 1.0 + beta, a + lb2 + lb3]
    return [(1.0, cubic), (1.0, [g["lam2"]])]


def _c2_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return _backstepping2(g, p, p.kc)


def _c3_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return _backstepping2(g, p, 1.0)


def _c4_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    lam2, kd22, kd33 = g["lam2"], g["kd22"], g["kd33"]
    cubic = [lam2 * kd22 * kd33 + p.k * (kd22 + kd33),
             lam2 * (p.d22 * kd33 + p.J22 * kd22) + kd22 * kd33 + p.k * p.Jr,
             p.d22 * p.J22 * lam2 + p.d22 * kd33 + p.J22 * kd22]
    return [(p.d22 * p.J22, cubic), (1.0, [lam2])]


@dataclass(frozen=True)
class _Loop:
    gains: tuple[str, ...]
    factors: Callable[[Mapping[str, Any], Any, SingleLink], Factors]
    formula: str
    product: tuple[str, str] | None = None  # bilinear pair; the first is the scan variable


_JOINT1_PD = _Loop(("kp1", "kd1"), _pd1, "d11 s^2 + kd1 s + kp1")
_JOINT1_SL = _Loop(("lam1", "kd11"), _sl1, "(d11 s + kd11)(s + lam1)")
_SPECS: dict[str, tuple[_Loop, _Loop]] = {
    "pd": (_JOINT1_PD, _Loop(("kp2", "kd2"), _pd2, "(d22 s^2 + k)(J22 s^2 + kd2 s + kp2) + k J22 s^2")),
    "sli": (_JOINT1_SL, _Loop(("lam2", "kd22"), _sli2,
                              "(d22 s^2 + k)(J22 s^2 + u s + w) + k J22 s^2, u = Jr lam2 + kd22, "
                              "w = lam2 kd22", ("lam2", "kd22"))),
    "spb": (_JOINT1_SL, _Loop(("lam2", "kp", "kd22"), _spb2,
                              "d22 J22 s^4 + d22 kp s^3 + k Jr s^2 + k u s + k w", ("lam2", "kd22"))),
    "c1": (_JOINT1_SL, _Loop(("lam2", "k1", "k2", "kd22"), _c1_2,
                             "(J22 s^2 + k2 s + k1)(d22 s + kd22)(s + lam2)")),
    "c2": (_JOINT1_SL, _Loop(("lam2", "lb2", "lb3", "kd22"), _c2_2,
                             "(s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + kc b) s + a + kc b lb3]")),
    "c3": (_JOINT1_SL, _Loop(("lam2", "lb2", "lb3", "kd22"), _c3_2,
                             "(s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + b) s + a + b lb3]")),
    "c4": (_JOINT1_SL, _Loop(("lam2", "kd22", "kd33"), _c4_2,
                             "(s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)]")),
}
_UNSUPPORTED = {
    "c2": "joint-2 cubic (s + a)(s + lb2)(s + lb3) + (1 + kc b) s + a + kc b lb3 (a = kd22/d22) has the "
          "trilinear term a lb2 lb3 and the asymmetric kc b lb3: no reparametrisation with a convex "
          "feasible set makes it affine; paper gains (Table 7, as for C3) returned",
    "c3": "joint-2 cubic (s + a)(s + lb2)(s + lb3) + (1 + b) s + a + b lb3 (a = kd22/d22) has the "
          "trilinear term a lb2 lb3 and the asymmetric b lb3: no reparametrisation with a convex "
          "feasible set makes it affine; paper gains (Table 7) returned",
    "c4": "joint-2 polynomial (s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)] "
          "is trilinear (lam2 kd22 kd33) with lam2 in both factors; not convex after any product "
          "reparametrisation (the paper, Remark 3, could not keep its poles real either); paper gains "
          "(Table 8) returned",
}


# ---- results ------------------------------------------------------------------------------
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


# ---- configuration and validation ---------------------------------------------------------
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


def _gain_tables(controller: str) -> tuple[dict[str, bool], dict[str, tuple[float, float]], dict[str, float]]:
    """Torque flags, bounds and trajectory-1 paper values (table units) of the gain specification."""
    spec = gain_spec(controller)
    torque = {g.name: g.torque for g in spec.gains}
    bounds = {g.name: g.bounds for g in spec.gains}
    return torque, bounds, spec.as_dict(spec.paper_values(1))


def _check_controller(controller: str) -> str:
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")
    return controller


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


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
        real = len(poles) == n and _is_real(np.poly(poles))
        if not real or any(not p.real < 0 for p in poles):
            raise ValueError(f"target poles of {loop} must be {n} values with negative real parts, "
                             f"complex ones in conjugate pairs; got {poles!r}")
        out[loop] = poles
    return out


# ---- numeric polynomials ------------------------------------------------------------------
def _is_real(coeffs: np.ndarray) -> bool:
    """Whether a (possibly complex) coefficient vector is real up to rounding."""
    return bool(np.abs(np.imag(coeffs)).max() <= 1e-9 * max(1.0, np.abs(coeffs).max()))


def _si(gains: Mapping[str, float], torque: Mapping[str, bool], gain_scale: float) -> dict[str, float]:
    """Table units -> link-side SI."""
    return {n: float(v) * (gain_scale if torque[n] else 1.0) for n, v in gains.items()}


def _table_units(gains_si: Mapping[str, float], torque: Mapping[str, bool], gain_scale: float) -> dict:
    """Link-side SI -> table units."""
    return {n: float(v) / (gain_scale if torque[n] else 1.0) for n, v in gains_si.items()}


def _numeric_w(loop: _Loop, g: Mapping[str, float]) -> float | None:
    return None if loop.product is None else g[loop.product[0]] * g[loop.product[1]]


def _poly(factors: Factors) -> np.ndarray:
    out = np.ones(1)
    for lead, lower in factors:
        out = np.polynomial.polynomial.polymul(out, [*(float(c) for c in lower), lead])
    return out


def closed_loop_polynomials(controller: str, gains: Mapping[str, float], plant: PlantParams | None = None,
                            gain_scale: float = 0.25) -> dict[str, np.ndarray]:
    """Closed-loop characteristic polynomials of the single-link loops.

    Parameters
    ----------
    controller
        One of :data:`CONTROLLERS`.
    gains
        All gains of the controller by name, paper units (the gain specification's names).
    plant
        Plant parameters (default :meth:`PlantParams.default`).
    gain_scale
        Table units -> link-side SI factor of the torque-type gains.

    Returns
    -------
    dict
        ``{"joint1": c, "joint2": c}``, coefficients ascending in s (not monic).
    """
    _check_controller(controller)
    torque = _gain_tables(controller)[0]
    gain_spec(controller).from_mapping(gains)  # every gain, no other
    g = _si(gains, torque, _positive("gain_scale", gain_scale))
    p = SingleLink.from_plant(plant or PlantParams.default(), gain_scale)
    return {name: _poly(loop.factors(g, _numeric_w(loop, g), p))
            for name, loop in zip(LOOPS, _SPECS[controller])}


def closed_loop_poles(controller: str, gains: Mapping[str, float], plant: PlantParams | None = None,
                      gain_scale: float = 0.25) -> dict[str, tuple[complex, ...]]:
    """Closed-loop poles (1/s) of the single-link loops; arguments as :func:`closed_loop_polynomials`."""
    polys = closed_loop_polynomials(controller, gains, plant, gain_scale)
    return {name: tuple(complex(r) for r in _roots(c)) for name, c in polys.items()}


def _roots(poly: np.ndarray) -> np.ndarray:
    """Roots of an ascending coefficient vector, as complex."""
    return np.polynomial.polynomial.polyroots(poly).astype(complex)


def _match(achieved: Sequence[complex], target: Sequence[complex]) -> tuple[tuple[complex, ...], tuple]:
    """Achieved poles reordered to the targets minimising the worst relative error."""
    best = None
    for perm in itertools.permutations(achieved):
        err = tuple(abs(a - t) / abs(t) for a, t in zip(perm, target))
        if best is None or max(err) < max(best[1]):
            best = (tuple(perm), err)
    return best


def _residual(poly: np.ndarray, target: Sequence[complex]) -> float:
    t = np.real(np.poly(target))[::-1][:-1]
    return float(np.linalg.norm(poly[:-1] / poly[-1] / t - 1.0))


# ---- convex problems ----------------------------------------------------------------------
def _assignments(target: Sequence[complex], degrees: Sequence[int]) -> list[list[np.ndarray]]:
    """Distinct distributions of the target poles over factors of the given degrees.

    Each is a list of monic lower coefficient vectors (ascending), one per factor, real.
    """
    seen, out = set(), []
    for perm in itertools.permutations(target):
        parts, i = [], 0
        for d in degrees:
            parts.append(tuple(sorted(perm[i:i + d], key=lambda z: (z.real, z.imag))))
            i += d
        key = tuple(tuple(np.round(np.array(part), 9)) for part in parts)
        coeffs = [np.poly(part)[::-1][:-1] for part in parts]
        if key in seen or not all(_is_real(c) for c in coeffs):
            continue
        seen.add(key)
        out.append([np.real(c) for c in coeffs])
    return out


def _residuals(factors: Factors, targets: Sequence[np.ndarray]) -> list[Any]:
    return [c * (1.0 / (lead * tj)) - 1.0
            for (lead, lower), t in zip(factors, targets) for c, tj in zip(lower, t)]


def _box(variables: Mapping[str, cp.Variable], bounds: Mapping[str, tuple[float, float]]) -> list:
    return [c for n, v in variables.items() for c in (v >= bounds[n][0], v <= bounds[n][1])]


def _mccormick(w: cp.Variable, x: Any, y: Any, bx: tuple[float, float], by: tuple[float, float]) -> list:
    (xl, xu), (yl, yu) = bx, by
    return [w >= xl * y + x * yl - xl * yl, w >= xu * y + x * yu - xu * yu,
            w <= xu * y + x * yl - xu * yl, w <= xl * y + x * yu - xl * yu]


def _value(item: cp.Problem | cp.Variable) -> float:
    """The solved value, inf/nan when the solver returned none."""
    if item.value is None:
        return math.inf if isinstance(item, cp.Problem) else math.nan
    return float(item.value)


@dataclass
class _Candidate:
    objective: float
    gains: dict[str, float]
    status: str


def _solve_exact(loop: _Loop, p: SingleLink, targets: Sequence[np.ndarray], bounds: Mapping, solver: str,
                 relax: bool = False) -> _Candidate:
    """One convex QP: affine loop, or the McCormick relaxation of a bilinear one."""
    x = {n: cp.Variable(name=n) for n in loop.gains}
    cons = _box(x, bounds)
    w = None
    if relax:
        a, b = loop.product
        w = cp.Variable(name="w")
        cons += _mccormick(w, x[a], x[b], bounds[a], bounds[b])
    objective = cp.sum_squares(cp.hstack(_residuals(loop.factors(x, w, p), targets)))
    prob = cp.Problem(cp.Minimize(objective), cons)
    prob.solve(solver=solver)
    return _Candidate(_value(prob), {n: _value(v) for n, v in x.items()}, prob.status)


class _Scan:
    """The bilinear loop with its scan gain fixed: a DPP problem, one solve per value."""

    def __init__(self, loop: _Loop, p: SingleLink, target: np.ndarray, bounds: Mapping, solver: str) -> None:
        self.name, other = loop.product
        self.fixed = cp.Parameter(name=self.name, pos=True)
        self.x = {n: cp.Variable(name=n) for n in loop.gains if n != self.name}
        g = {**self.x, self.name: self.fixed}
        objective = cp.sum_squares(cp.hstack(_residuals(loop.factors(g, self.fixed * self.x[other], p),
                                                        [target])))
        self.problem = cp.Problem(cp.Minimize(objective), _box(self.x, bounds))
        self.solver = solver

    def __call__(self, value: float) -> _Candidate:
        self.fixed.value = float(value)
        self.problem.solve(solver=self.solver)
        gains = {n: _value(v) for n, v in self.x.items()} | {self.name: float(value)}
        return _Candidate(_value(self.problem), gains, self.problem.status)


def _solve_scan(loop: _Loop, p: SingleLink, target: np.ndarray, bounds: Mapping, solver: str,
                points: int) -> list[_Candidate]:
    """Consistent optima of a bilinear loop: log grid over the scan gain, refined locally."""
    scan = _Scan(loop, p, target, bounds, solver)
    lo, hi = bounds[scan.name]
    grid = np.geomspace(lo, hi, points)
    values = np.array([scan(v).objective for v in grid])
    minima = [i for i in range(points)
              if values[i] <= values[max(i - 1, 0)] and values[i] <= values[min(i + 1, points - 1)]]
    out = []
    for i in sorted(minima, key=lambda j: values[j])[:4]:
        a, b = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, points - 1)])
        res = minimize_scalar(lambda z: scan(math.exp(z)).objective, bounds=(a, b), method="bounded",
                              options={"xatol": 1e-10})
        best = min((res.x, np.log(grid[i])), key=lambda z: scan(math.exp(z)).objective)
        out.append(scan(math.exp(best)))
    return out


def _pick(candidates: Sequence[_Candidate], paper: Mapping[str, float]) -> _Candidate:
    """Lowest objective; among ties, the closest to the paper's gains (log distance)."""
    best = min(c.objective for c in candidates)
    ties = [c for c in candidates if c.objective <= best + _TIE]
    return min(ties, key=lambda c: sum(math.log(v / paper[n]) ** 2 for n, v in c.gains.items()))


def _place_loop(loop: _Loop, p: SingleLink, target: Sequence[complex], bounds: Mapping, paper: Mapping,
                solver: str, points: int) -> tuple[_Candidate, float]:
    """Best gains (SI) of one loop and the certified lower bound of its objective."""
    degrees = [len(lower) for _, lower in loop.factors(paper, _numeric_w(loop, paper), p)]
    assignments = _assignments(target, degrees)
    if loop.product is None:
        candidates = [_solve_exact(loop, p, t, bounds, solver) for t in assignments]
        chosen = _pick(candidates, paper)
        return chosen, min(c.objective for c in candidates)
    (single,) = assignments
    relaxed = _solve_exact(loop, p, single, bounds, solver, relax=True)
    chosen = _pick(_solve_scan(loop, p, single[0], bounds, solver, points), paper)
    return chosen, relaxed.objective


# ---- public API ---------------------------------------------------------------------------
def _loop_result(name: str, loop: _Loop, poly: np.ndarray, target: tuple[complex, ...], objective: float,
                 lower_bound: float, status: str) -> LoopPlacement:
    achieved, errors = _match(_roots(poly), target)
    return LoopPlacement(name, loop.formula, target, achieved, errors, max(errors), _residual(poly, target),
                         objective, lower_bound, status)


def initial_gains(controller: str, speed: float | None = None, plant: PlantParams | None = None,
                  gain_scale: float = 0.25, bounds: dict[str, tuple[float, float]] | None = None, *,
                  spread: float | None = None,
                  target_poles: Mapping[str, Sequence[complex]] | None = None) -> PolePlacement:
    """Stage-1 gains of ``controller`` by structured pole placement of its single-link loops.

    Parameters
    ----------
    controller
        One of ``pd, sli, spb, c1, c2, c3, c4``.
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
    _check_controller(controller)
    cfg = _settings()
    speed = _positive("speed", cfg["speed"] if speed is None else speed)
    spread = _positive("spread", cfg["spread"] if spread is None else spread)
    if spread < 1.0:
        raise ValueError(f"spread must be >= 1, got {spread!r}")
    gain_scale = _positive("gain_scale", gain_scale)
    plant = plant or PlantParams.default()
    torque, default_bounds, paper = _gain_tables(controller)
    box = _si(dict.fromkeys(torque, 1.0), torque, gain_scale)
    bounds_si = {n: (lo * box[n], hi * box[n])
                 for n, (lo, hi) in _bounds(controller, default_bounds, bounds).items()}
    targets = _check_targets(target_poles) if target_poles is not None else _default_targets(
        speed, spread, _positive("joint1_speed_ratio", cfg["joint1_speed_ratio"]))
    p = SingleLink.from_plant(plant, gain_scale)
    paper_si = _si(paper, torque, gain_scale)
    supported = controller not in _UNSUPPORTED
    gains_si, loops = dict(paper_si), []
    for name, loop in zip(LOOPS, _SPECS[controller]):
        objective, lower, status = math.nan, math.nan, "unsupported"
        if supported:
            chosen, lower = _place_loop(loop, p, targets[name], bounds_si, paper_si, cfg["solver"],
                                        int(cfg["scan_points"]))
            gains_si.update(chosen.gains)
            objective, status = chosen.objective, chosen.status
        poly = _poly(loop.factors(gains_si, _numeric_w(loop, gains_si), p))
        loops.append(_loop_result(name, loop, poly, targets[name], objective, lower, status))
    statuses = [lp.status for lp in loops if lp.status != "optimal"]
    return PolePlacement(
        controller=controller, supported=supported, reason=_UNSUPPORTED.get(controller, ""),
        gains=_table_units({n: gains_si[n] for n in paper}, torque, gain_scale),
        paper_gains=paper, target_poles={lp.loop: lp.target_poles for lp in loops},
        achieved_poles={lp.loop: lp.achieved_poles for lp in loops},
        max_rel_pole_error=max(lp.max_rel_pole_error for lp in loops),
        residual=max(lp.residual for lp in loops), status=statuses[0] if statuses else "optimal",
        speed=speed, gain_scale=gain_scale, loops=tuple(loops))


# ---- report -------------------------------------------------------------------------------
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
    parser = argparse.ArgumentParser(prog="python -m tuning.poles", description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="*", default=list(CONTROLLERS), help=", ".join(CONTROLLERS))
    parser.add_argument("--speed", type=float, default=None, help="joint-2 target speed, rad/s")
    args = parser.parse_args(argv)
    for name in args.controllers:
        print(format_report(initial_gains(name, speed=args.speed)), end="\n\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
