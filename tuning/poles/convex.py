"""The convex problems of stage 1 (cvxpy): exact QPs, McCormick relaxations, the bilinear scan.

How each loop structure becomes a convex problem is told in :mod:`tuning.poles`.
:func:`place_loop` returns the best gains of one loop and a certified lower bound.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
from scipy.optimize import minimize_scalar

from capri_gym.controllers.structure import Factors, Loop, SingleLink
from tuning.poles.polynomials import is_real, numeric_w

__all__ = ["Candidate", "place_loop"]

_TIE = 1e-9  # objectives closer than this (squared relative residual) are ties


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
        if key in seen or not all(is_real(c) for c in coeffs):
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
class Candidate:
    objective: float
    gains: dict[str, float]
    status: str


def _solve_exact(loop: Loop, p: SingleLink, targets: Sequence[np.ndarray], bounds: Mapping, solver: str,
                 relax: bool = False) -> Candidate:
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
    return Candidate(_value(prob), {n: _value(v) for n, v in x.items()}, prob.status)


class _Scan:
    """The bilinear loop with its scan gain fixed: a DPP problem, one solve per value."""

    def __init__(self, loop: Loop, p: SingleLink, target: np.ndarray, bounds: Mapping, solver: str) -> None:
        self.name, other = loop.product
        self.fixed = cp.Parameter(name=self.name, pos=True)
        self.x = {n: cp.Variable(name=n) for n in loop.gains if n != self.name}
        g = {**self.x, self.name: self.fixed}
        objective = cp.sum_squares(cp.hstack(_residuals(loop.factors(g, self.fixed * self.x[other], p),
                                                        [target])))
        self.problem = cp.Problem(cp.Minimize(objective), _box(self.x, bounds))
        self.solver = solver

    def __call__(self, value: float) -> Candidate:
        self.fixed.value = float(value)
        self.problem.solve(solver=self.solver)
        gains = {n: _value(v) for n, v in self.x.items()} | {self.name: float(value)}
        return Candidate(_value(self.problem), gains, self.problem.status)


def _solve_scan(loop: Loop, p: SingleLink, target: np.ndarray, bounds: Mapping, solver: str,
                points: int) -> list[Candidate]:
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


def _pick(candidates: Sequence[Candidate], paper: Mapping[str, float]) -> Candidate:
    """Lowest objective; among ties, the closest to the paper's gains (log distance)."""
    best = min(c.objective for c in candidates)
    ties = [c for c in candidates if c.objective <= best + _TIE]
    return min(ties, key=lambda c: sum(math.log(v / paper[n]) ** 2 for n, v in c.gains.items()))


def place_loop(loop: Loop, p: SingleLink, target: Sequence[complex], bounds: Mapping, paper: Mapping,
                solver: str, points: int) -> tuple[Candidate, float]:
    """Best gains (SI) of one loop and the certified lower bound of its objective."""
    degrees = [len(lower) for _, lower in loop.factors(paper, numeric_w(loop, paper), p)]
    assignments = _assignments(target, degrees)
    if loop.product is None:
        candidates = [_solve_exact(loop, p, t, bounds, solver) for t in assignments]
        chosen = _pick(candidates, paper)
        return chosen, min(c.objective for c in candidates)
    (single,) = assignments
    relaxed = _solve_exact(loop, p, single, bounds, solver, relax=True)
    chosen = _pick(_solve_scan(loop, p, single[0], bounds, solver, points), paper)
    return chosen, relaxed.objective
