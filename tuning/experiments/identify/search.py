"""The identification's search problem for the tuning engine: a point of the rig model (the
continuous knobs and the registers as categorical choices) as the engine's vector, and the
loss of a batch of points as its objective.

The engine (:func:`tuning.engine.run_study`) searches a box of vectors; here a vector is the
knobs' values (their units, :class:`~tuning.experiments.identify.study.Knob`) followed by one
index per searched register (``0 .. len(values) - 1``). Optuna samples the knobs as floats (log
or on their step grid) and the registers as categorical choices; the unit cube (CMA-ES) maps a
register's coordinate u to the index ``floor(u n)``.

Example
-------
>>> from tuning.experiments.identify.study import Knob, Register
>>> space = ModelSpace((Knob("k_true", "true.k", 0.7, 1.3, default=1.0),),
...                    (Register("M9_a", "trajectory.a", (14.0, 1.4)),))
>>> space.point(space.from_unit(np.array([[0.5, 0.9]]))[0])
({'k_true': 1.0}, {'M9_a': 1.4})
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna

from tuning.experiments.identify.study import Evaluator, Knob, Register, View, cell_terms, loss_of
from tuning.objective import ObjectiveResult

__all__ = ["ModelSpace", "LossObjective", "Cells"]

Cells = tuple[tuple[str, str], ...]
"""``(controller, column)`` pairs of Tables 1-2 (``column`` as ``"2/1"``)."""


@dataclass(frozen=True)
class ModelSpace:
    """The knobs and the searched registers as one box of vectors (the engine's search space).

    Attributes
    ----------
    knobs
        The continuous unknowns (their ranges, log flags and steps).
    registers
        The registers searched as categorical knobs; a register not listed stays at
        ``fixed``'s value (or its default).
    fixed
        Register values held fixed (register name -> value).
    """

    knobs: tuple[Knob, ...]
    registers: tuple[Register, ...] = ()
    fixed: Mapping[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        """Vector coordinates in order: the knobs, then the registers."""
        return tuple(k.name for k in self.knobs) + tuple(r.name for r in self.registers)

    @property
    def size(self) -> int:
        """Length of a vector."""
        return len(self.knobs) + len(self.registers)

    def distributions(self) -> dict[str, optuna.distributions.BaseDistribution]:
        """Optuna's distributions: floats for the knobs, the value indices for the registers."""
        out: dict[str, optuna.distributions.BaseDistribution] = {
            k.name: optuna.distributions.FloatDistribution(k.lo, k.hi, log=k.log, step=k.step)
            for k in self.knobs}
        out.update({r.name: optuna.distributions.CategoricalDistribution(list(range(len(r.values))))
                    for r in self.registers})
        return out

    def vector(self, params: Mapping[str, Any]) -> np.ndarray:
        """A trial's parameters as a vector."""
        return np.array([float(params[n]) for n in self.names])

    def params(self, v: np.ndarray) -> dict[str, Any]:
        """A vector as a trial's parameters (register indices as ints)."""
        v = self.clip(v)
        out: dict[str, Any] = {k.name: float(x) for k, x in zip(self.knobs, v)}
        out.update({r.name: int(x) for r, x in zip(self.registers, v[len(self.knobs):])})
        return out

    def clip(self, v: np.ndarray) -> np.ndarray:
        """Into the box: knobs clipped (and put on their step grid), registers rounded."""
        v = np.array(v, dtype=float)
        for j, k in enumerate(self.knobs):
            x = min(max(v[j], k.lo), k.hi)
            if k.step:
                x = min(k.lo + round((x - k.lo) / k.step) * k.step, k.hi)
            v[j] = x
        for j, r in enumerate(self.registers, start=len(self.knobs)):
            v[j] = min(max(round(v[j]), 0), len(r.values) - 1)
        return v

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """(N, size) unit-cube points as vectors (log knobs uniform in their logarithm)."""
        U = np.clip(np.atleast_2d(np.asarray(U, dtype=float)), 0.0, 1.0)
        out = np.empty_like(U)
        for j, k in enumerate(self.knobs):
            u = U[:, j]
            out[:, j] = (np.exp(np.log(k.lo) + u * (np.log(k.hi) - np.log(k.lo))) if k.log
                         else k.lo + u * (k.hi - k.lo))
        for j, r in enumerate(self.registers, start=len(self.knobs)):
            out[:, j] = np.minimum(np.floor(U[:, j] * len(r.values)), len(r.values) - 1)
        return np.array([self.clip(v) for v in out])

    def to_unit(self, V: np.ndarray) -> np.ndarray:
        """Vectors as unit-cube points (a register index at the middle of its interval)."""
        V = np.atleast_2d(np.asarray(V, dtype=float))
        out = np.empty_like(V)
        for j, k in enumerate(self.knobs):
            out[:, j] = [k.unit_of(x) for x in V[:, j]]
        for j, r in enumerate(self.registers, start=len(self.knobs)):
            out[:, j] = (V[:, j] + 0.5) / len(r.values)
        return out.reshape(np.shape(V))

    def point(self, v: np.ndarray) -> tuple[dict[str, float], dict[str, Any]]:
        """A vector as (knob values, register values): every register, searched or fixed."""
        p = self.params(v)
        knobs = {k.name: p[k.name] for k in self.knobs}
        regs = dict(self.fixed)
        regs.update({r.name: r.values[p[r.name]] for r in self.registers})
        return knobs, regs

    def vector_of(self, knobs: Mapping[str, float], regs: Mapping[str, Any]) -> np.ndarray:
        """The vector of a point (registers by value; a value not among its choices is an error)."""
        idx = []
        for r in self.registers:
            if regs[r.name] not in r.values:
                raise ValueError(f"register {r.name} = {regs[r.name]!r} is not one of {list(r.values)}")
            idx.append(float(r.values.index(regs[r.name])))
        return np.array([float(knobs[k.name]) for k in self.knobs] + idx)


@dataclass(frozen=True, eq=False)
class LossObjective:
    """The engine's objective: vectors (N, size) -> the identification loss of each point on
    ``cells`` against ``target`` (decades^2, :func:`~tuning.experiments.identify.study.loss_of`),
    every point's cells simulated in one batched evaluation (:meth:`Evaluator.batch_views`).

    Attributes
    ----------
    evaluator, space, target
        The evaluator, the search space and the target view (Tables 1-2 or synthetic).
    cells
        The compared cells.
    seeds
        Noise seeds of the fit.
    loss, controllers
        The study's loss weights and controllers.
    """

    evaluator: Evaluator
    space: ModelSpace
    target: View
    cells: Cells
    seeds: tuple[int, ...]
    loss: Mapping[str, float]
    controllers: tuple[str, ...]

    def terms(self, view: View) -> list[dict[str, Any]]:
        """The loss terms of a view on this objective's cells."""
        cols = sorted({col for _, col in self.cells})
        ctrls = [c for c in self.controllers if any(c == cc for cc, _ in self.cells)]
        keep = set(self.cells)
        return [t for t in cell_terms(view, self.target, cols, self.loss, ctrls)
                if (t["controller"], t["column"]) in keep]

    def __call__(self, V: np.ndarray) -> ObjectiveResult:
        costs = loss_at(self, np.atleast_2d(V))
        return ObjectiveResult(np.array(costs), [{} for _ in costs])


def loss_at(objective: LossObjective, points: Sequence[np.ndarray], seeds: Sequence[int] | None = None
            ) -> list[float]:
    """The objective's loss at ``points`` (vectors), on ``seeds`` (default the objective's)."""
    ev = objective.evaluator
    views = ev.batch_views([objective.space.point(v) for v in points], objective.cells,
                           objective.seeds if seeds is None else tuple(seeds))
    return [loss_of(objective.terms(v)) for v in views]
