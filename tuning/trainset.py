"""What a transfer study trains on: trajectories, family members, plant draws, and the
objective that scores a trial over all of them.

A trial's gains run on every *cell* (training trajectory j x plant draw d) over the same S
noise seeds, one batched call of N x S lanes per cell (the compiled core takes one reference
per call, so the trajectories cannot share a call; the draws could, but one call per cell
keeps the evaluator a plain :class:`tuning.evaluator.Setting`). The members, the draws and
the seeds are fixed when the objective is built: every trial sees the same ones (common
random numbers). Per trial:

1. lane costs (``tuning.objective.lane_costs``), aggregated over the seeds as the objective
   config says (mean or CVaR) -> (N, J, D);
2. over the plant draws by ``robust.aggregation`` (mean, max = worst, CVaR) -> (N, J);
3. divided by the paper gains' value on each trajectory (only when J > 1, so a one-trajectory
   study keeps the plain objective) and aggregated over the trajectories (mean, max, CVaR)
   -> (N,).

Multi-objective studies score each of ``objectives`` (:data:`OBJECTIVES`) the same way, and
constraints (``saturation<=0.01``) are per-trial values ``metric - bound`` (feasible when
<= 0), aggregated without normalisation.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capri_gym.config import check_keys
from capri_gym.model.params import PlantParams
from capri_gym.trajectories.families import make_family, parse_family_spec
from tuning.aggregation import aggregate, check_aggregation, normalise
from tuning.evaluator import Setting
from tuning.objective import CRITERIA, LaneEvaluator, ObjectiveConfig, ObjectiveResult, lane_costs
from tuning.transfer import traj_label

__all__ = ["OBJECTIVES", "RobustConfig", "TrainItem", "TrainCell", "SetObjective", "Constraint",
           "parse_constraint", "parse_objectives", "resolve_train", "train_label", "build_cells"]

OBJECTIVES = ("tracking", "effort", "chattering", "saturation", "cost")
"""Per-lane metrics a study can minimise or constrain: ``tracking`` = err2 (1e-4 rad^2 s),
``effort`` = Ic1 RMS + Ic2 RMS (A), ``chattering`` = chattering1 + chattering2 (A/sample),
``saturation`` = max(sat_frac1, sat_frac2) (fraction of the run), ``cost`` = the weighted
objective of ``tuning.objective``. A diverged lane scores the divergence penalty on every one."""


def _lane_metric(name: str, m: Mapping[str, np.ndarray], costs: np.ndarray) -> np.ndarray:
    def a(key: str) -> np.ndarray:
        return np.asarray(m[key], dtype=float)

    if name == "cost":
        return costs
    if name == "tracking":
        return a("err2")
    if name == "effort":
        return a("ic_rms1") + a("ic_rms2")
    if name == "chattering":
        return a("chattering1") + a("chattering2")
    return np.maximum(a("sat_frac1"), a("sat_frac2"))


def lane_metric(name: str, m: Mapping[str, np.ndarray], costs: np.ndarray, T: float,
                cfg: ObjectiveConfig) -> np.ndarray:
    """(M,) values of metric ``name`` (:data:`OBJECTIVES`); diverged lanes get the penalty."""
    raw = _lane_metric(name, m, costs)
    if name == "cost":
        return raw
    bad = np.asarray(m["diverged"], dtype=bool) | ~np.isfinite(raw)
    t_end = np.clip(np.nan_to_num(np.asarray(m["t_end"], dtype=float), nan=0.0), 0.0, T)
    return np.where(bad, cfg.divergence * (2.0 - t_end / T), raw)


# ---- robust: plant draws around the belief ------------------------------------------------
_PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams) if f.name != "variant_name")


@dataclass(frozen=True)
class RobustConfig:
    """True plants drawn around the nominal one (the controllers' belief stays nominal).

    Draw d multiplies each parameter p of ``errors`` by ``1 + errors[p] u``, u ~ U[-1, 1),
    from the stream ``default_rng([seed, 0, d])``; held-out draws use ``[seed, 1, d]``, never
    seen by a study.

    Attributes
    ----------
    errors
        {PlantParams field: relative error} (e.g. 0.1 = +-10 %).
    draws
        Draws per trial (the same for every trial).
    seed
        Seed of the draws.
    aggregation, alpha
        Over the draws: ``mean``, ``max`` (``worst``) or ``cvar`` at level ``alpha``.
    """

    errors: Mapping[str, float] = field(default_factory=lambda: {
        p: 0.1 for p in ("m2", "a2", "I1", "I2", "k", "J11", "J22", "Kt")})
    draws: int = 8
    seed: int = 0
    aggregation: str = "mean"
    alpha: float = 0.25

    def __post_init__(self) -> None:
        check_keys(self.errors, _PLANT_FIELDS, "plant parameter(s) in robust.errors")
        for name, e in self.errors.items():
            if isinstance(e, bool) or not isinstance(e, (int, float)) or not 0 <= e < 1:
                raise ValueError(f"robust.errors.{name}={e!r} is not allowed: must be in [0, 1)")
        if isinstance(self.draws, bool) or not isinstance(self.draws, int) or self.draws < 1:
            raise ValueError(f"robust.draws={self.draws!r} is not allowed: must be an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"robust.seed={self.seed!r} is not allowed: must be an integer >= 0")
        object.__setattr__(self, "aggregation", check_aggregation(self.aggregation, self.alpha,
                                                                  "robust.aggregation"))
        object.__setattr__(self, "errors", dict(self.errors))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> RobustConfig:
        """Build from a mapping (``robust:`` of the tuning config); unknown keys are errors."""
        data = dict(data or {})
        check_keys(data, [f.name for f in dataclasses.fields(cls)], "robust setting(s)")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain data."""
        return dataclasses.asdict(self)

    def plant(self, nominal: PlantParams, index: int, held_out: bool = False) -> PlantParams:
        """True plant of draw ``index`` (training draws, or ``held_out`` ones)."""
        rng = np.random.default_rng([self.seed, int(held_out), index])
        names = sorted(self.errors)
        u = rng.uniform(-1.0, 1.0, len(names))
        changes = {p: getattr(nominal, p) * (1.0 + self.errors[p] * ui) for p, ui in zip(names, u)}
        tag = f"{nominal.variant_name}+draw{'H' if held_out else ''}{index}"
        return dataclasses.replace(nominal.replace(**changes), variant_name=tag)

    def plants(self, nominal: PlantParams, n: int | None = None, held_out: bool = False) -> list[PlantParams]:
        """``n`` (default ``draws``) true plants."""
        return [self.plant(nominal, d, held_out) for d in range(self.draws if n is None else n)]


# ---- training trajectories ----------------------------------------------------------------
@dataclass(frozen=True)
class TrainItem:
    """One training trajectory: its label (``traj1``, ``sines-s0-m2``) and a Setting spec."""

    label: str
    traj: Any


def resolve_train(items: Sequence[Any], members: int, family_seed: int, T: float) -> list[TrainItem]:
    """Training items -> trajectories: 1-3, user files, ``family:<name>`` (``members`` members
    of seed ``family_seed``, feasibility over ``T`` s)."""
    out: list[TrainItem] = []
    for item in items:
        name = parse_family_spec(item)
        if name is None:
            out.append(TrainItem(traj_label(item), item))
            continue
        for ref in make_family(name, duration=float(T)).sample(int(family_seed), int(members)):
            out.append(TrainItem(ref.name, ref))
    labels = [i.label for i in out]
    if len(set(labels)) != len(labels):
        raise ValueError(f"training trajectories {labels} repeat one; allowed: each at most once")
    return out


def train_label(items: Sequence[Any]) -> str:
    """Run-directory label: ``traj1`` for one trajectory, ``train-1+2``, ``train-family-sines``."""
    if len(items) == 1 and not str(items[0]).startswith("family:"):
        return traj_label(items[0])
    parts = [str(i).replace("family:", "family-") if str(i).startswith("family:")
             else traj_label(i).removeprefix("traj").removeprefix("-") for i in items]
    return "train-" + "+".join(parts)


# ---- the objective over cells -------------------------------------------------------------
@dataclass(frozen=True)
class TrainCell:
    """One (trajectory, plant draw) of a trial: labels and the lane evaluator."""

    traj: str
    draw: int
    evaluate: LaneEvaluator


def build_cells(base: Setting, items: Sequence[TrainItem],
                plants: Sequence[PlantParams] | None) -> list[TrainCell]:
    """Cells j-major: each training trajectory on each plant (``None``: the nominal one)."""
    cells = []
    for item in items:
        setting = base.with_traj(item.traj)
        if plants is None:
            cells.append(TrainCell(item.label, -1, setting.evaluate))
            continue
        for d, plant in enumerate(plants):
            cells.append(TrainCell(item.label, d, setting.replace(plant=plant).evaluate))
    return cells


@dataclass(frozen=True)
class Constraint:
    """``metric <= bound`` (Optuna constraint value ``metric - bound``, feasible when <= 0)."""

    metric: str
    bound: float

    def describe(self) -> str:
        """``saturation<=0.01``."""
        return f"{self.metric}<={self.bound:g}"


def parse_constraint(text: str) -> Constraint:
    """``"saturation<=0.01"`` -> :class:`Constraint`; a one-line error otherwise."""
    match = re.fullmatch(r"\s*([a-z]+)\s*<=\s*([0-9.eE+-]+)\s*", str(text))
    value = None
    if match:
        try:
            value = float(match.group(2))
        except ValueError:
            value = None
    if not match or match.group(1) not in OBJECTIVES or value is None or not math.isfinite(value):
        raise ValueError(f"--constraint {text!r} is not allowed; allowed: METRIC<=VALUE with METRIC in "
                         f"{', '.join(OBJECTIVES)} (e.g. saturation<=0.01)")
    return Constraint(match.group(1), value)


def parse_objectives(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"tracking,effort"`` -> ``("tracking", "effort")``; at least 2, no repeats."""
    names = tuple(s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip())
    bad = [n for n in names if n not in OBJECTIVES]
    if bad or len(names) < 2 or len(set(names)) != len(names):
        raise ValueError(f"--objectives {text!r} is not allowed; allowed: two or more distinct of "
                         f"{', '.join(OBJECTIVES)} separated by commas (e.g. tracking,effort,chattering)")
    return names


@dataclass(frozen=True)
class SetObjective:
    """gains (N, G) -> :class:`ObjectiveResult` over every cell (see the module docstring).

    Attributes
    ----------
    cells
        The (trajectory, draw) cells, j-major, D draws per trajectory.
    seeds
        The S noise seeds of every cell.
    T
        Episode length (s).
    config
        Lane-cost weights and the aggregation over the seeds.
    metrics
        What is minimised: ``("cost",)`` for a single-objective study, else the objectives.
    over_draws, over_trajectories, alpha_draws, alpha_trajectories
        Aggregations (:func:`tuning.aggregation.aggregate`).
    normaliser
        {metric: (J,) paper-gain values} dividing each trajectory's value (J > 1), or empty.
    constraints
        ``metric <= bound`` constraints, reported as ``criteria["constraints"]``.
    """

    cells: tuple[TrainCell, ...]
    seeds: tuple[int, ...]
    T: float
    config: ObjectiveConfig = ObjectiveConfig()
    metrics: tuple[str, ...] = ("cost",)
    over_draws: str = "mean"
    alpha_draws: float = 0.25
    over_trajectories: str = "mean"
    alpha_trajectories: float = 0.25
    normaliser: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    constraints: tuple[Constraint, ...] = ()

    def __post_init__(self) -> None:
        if not self.seeds or not self.cells:
            raise ValueError("the objective needs at least one noise seed and one scenario")
        check_aggregation(self.over_draws, self.alpha_draws, "robust.aggregation")
        check_aggregation(self.over_trajectories, self.alpha_trajectories, "train_aggregation")
        if len(self.cells) % len(self.trajectories):
            raise ValueError("every training trajectory needs the same number of plant draws")

    @property
    def trajectories(self) -> tuple[str, ...]:
        """Training-trajectory labels, in order."""
        return tuple(dict.fromkeys(c.traj for c in self.cells))

    @property
    def multi(self) -> bool:
        """More than one objective."""
        return len(self.metrics) > 1

    def with_normaliser(self, paper: np.ndarray) -> SetObjective:
        """A copy normalising each trajectory by the ``paper`` gains' values (J > 1 only)."""
        if len(self.trajectories) == 1:
            return self
        names = tuple(dict.fromkeys(self.metrics + tuple(c.metric for c in self.constraints)))
        raw = dataclasses.replace(self, normaliser={}).per_trajectory(np.atleast_2d(paper), names)[0]
        return dataclasses.replace(self, normaliser={k: tuple(float(v) for v in raw[k][0]) for k in names})

    def per_trajectory(self, gains: np.ndarray, names: Sequence[str]) -> tuple[dict[str, np.ndarray], list]:
        """{metric: (N, J)} aggregated over seeds and draws (not normalised), and the lane metrics
        of every cell."""
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        n, s = g.shape[0], len(self.seeds)
        lanes = np.repeat(g, s, axis=0)
        seeds = np.tile(np.asarray(self.seeds, dtype=np.int64), n)
        per_cell: dict[str, list[np.ndarray]] = {k: [] for k in names}
        raw = []
        for cell in self.cells:
            m = cell.evaluate(lanes, seeds)
            costs = lane_costs(m, self.T, self.config)
            raw.append((m, costs.reshape(n, s)))
            for k in names:
                v = lane_metric(k, m, costs, self.T, self.config).reshape(n, s)
                per_cell[k].append(self._over_seeds(v))
        J = len(self.trajectories)
        D = len(self.cells) // J
        out = {k: aggregate(np.stack(v, axis=1).reshape(n, J, D), self.over_draws, self.alpha_draws)
               for k, v in per_cell.items()}
        return out, raw

    def _over_seeds(self, v: np.ndarray) -> np.ndarray:
        if self.config.aggregation == "mean":
            return v.mean(axis=1)
        return aggregate(v, "cvar", self.config.cvar_alpha)

    def _combine(self, name: str, v: np.ndarray, normalised: bool = True) -> np.ndarray:
        if normalised and name in self.normaliser:
            v = normalise(v, self.normaliser[name])
        return aggregate(v, self.over_trajectories, self.alpha_trajectories)

    def __call__(self, gains: np.ndarray | Sequence[Sequence[float]]) -> ObjectiveResult:
        """Evaluate N gain vectors (table units): costs (N,) or (N, K) for K objectives."""
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        cons = tuple(c.metric for c in self.constraints)
        names = tuple(dict.fromkeys(self.metrics + cons + ("cost",)))
        per_traj, raw = self.per_trajectory(g, names)
        values = np.stack([self._combine(k, per_traj[k]) for k in self.metrics], axis=1)
        constraint = [self._combine(c.metric, per_traj[c.metric], False) - c.bound for c in self.constraints]
        costs = values[:, 0] if not self.multi else values
        crit = self._criteria(g.shape[0], raw, per_traj, values, constraint)
        return ObjectiveResult(costs, crit)

    def _criteria(self, n: int, raw: list, per_traj: Mapping[str, np.ndarray], values: np.ndarray,
                  constraint: list[np.ndarray]) -> list[dict]:
        s = len(self.seeds)
        out = []
        for i in range(n):
            lanes = slice(i * s, (i + 1) * s)
            row: dict[str, Any] = {}
            for k in CRITERIA:
                x = np.concatenate([np.asarray(m[k], dtype=float)[lanes] for m, _ in raw])
                x = x[np.isfinite(x)]
                row[k] = float(x.mean()) if x.size else None
            row["n_diverged"] = int(sum(np.sum(np.asarray(m["diverged"], dtype=bool)[lanes]) for m, _ in raw))
            row["n_failed"] = int(sum(np.sum(np.asarray(m["failed"], dtype=bool)[lanes]) for m, _ in raw))
            row["n_lanes"] = s * len(raw)
            row["t_end_min"] = float(min(np.min(np.asarray(m["t_end"], dtype=float)[lanes]) for m, _ in raw))
            row["lane_costs"] = [float(c) for _, costs in raw for c in costs[i]]
            row["per_trajectory"] = {k: {t: float(v[i, j]) for j, t in enumerate(self.trajectories)}
                                     for k, v in per_traj.items()}
            row["objectives"] = {k: float(values[i, j]) for j, k in enumerate(self.metrics)}
            if constraint:
                row["constraints"] = [float(c[i]) for c in constraint]
            out.append(row)
        return out

    def describe(self) -> dict[str, Any]:
        """Plain data for config.json."""
        return {"trajectories": list(self.trajectories), "draws": len(self.cells) // len(self.trajectories),
                "seeds": list(self.seeds), "metrics": list(self.metrics),
                "over_draws": self.over_draws, "alpha_draws": self.alpha_draws,
                "over_trajectories": self.over_trajectories, "alpha_trajectories": self.alpha_trajectories,
                "normaliser": {k: list(v) for k, v in self.normaliser.items()},
                "constraints": [c.describe() for c in self.constraints]}
