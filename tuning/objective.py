"""The tuning objective: gain vectors (N, G) -> costs (N,), with every criterion kept.

A trial's cost is built only from the metrics of :func:`capri_gym.metrics.compute_metrics`
(never recomputed here), lane by lane, then aggregated over a fixed, recorded set of noise
seeds (common random numbers: every trial sees the same seeds):

    lane cost = w_err1 err1 + w_err2 err2                      (1e-4 rad^2 s, window 10-20 s)
              + w_input (Ic1 RMS + Ic2 RMS)                    (A)
              + w_chattering (chattering1 + chattering2)       (A per sample)
              + w_saturation (sat_frac1 + sat_frac2)           (-)

A lane that diverged at ``t_end`` gets ``divergence (2 - t_end / T)`` instead: finite, larger
than any completed lane (completed lanes are capped at ``divergence``) and growing with how
early it diverged; the cost is never nan and never random. The trial cost is the mean of the
lane costs over the seeds, or their CVaR (the mean of the worst ``ceil(alpha S)`` lanes).

:class:`Objective` holds the evaluator and the seeds; ``objective(gains)`` makes ONE call of
the batched evaluator with N x S lanes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from capri_gym.config import check_keys
from tuning.aggregation import aggregate as aggregate_over

__all__ = ["ObjectiveConfig", "ObjectiveResult", "Objective", "lane_costs", "aggregate", "criteria",
           "CRITERIA"]

CRITERIA = ("err1", "err2", "ic_rms1", "ic_rms2", "chattering1", "chattering2", "hf_rms2",
            "ic_peak2", "sat_frac1", "sat_frac2")
"""Metrics averaged over the seeds and stored with each trial (nan-free: None if no lane ran)."""

LaneEvaluator = Callable[[np.ndarray, np.ndarray], Mapping[str, np.ndarray]]
"""``evaluate(gains (M, G) table units, seeds (M,)) -> compute_metrics output, (M,) arrays``."""


@dataclass(frozen=True)
class ObjectiveConfig:
    """Weights of the objective (``objective:`` in ``configs/tuning.yaml``).

    Attributes
    ----------
    err1, err2
        Weights of err1 and err2 (per 1e-4 rad^2 s).
    input
        Weight of Ic1 RMS + Ic2 RMS (per A).
    chattering
        Weight of chattering1 + chattering2 (per A/sample).
    saturation
        Weight of sat_frac1 + sat_frac2 (per unit fraction of the run).
    divergence
        Cost of a lane that diverged at the very end; a lane diverging at t = 0 costs twice
        that. Completed lanes are capped at this value.
    aggregation
        ``"mean"`` or ``"cvar"`` over the seeds.
    cvar_alpha
        Fraction of worst lanes averaged by CVaR, 0 < alpha <= 1.
    """

    err1: float = 1.0
    err2: float = 1.0
    input: float = 1.0
    chattering: float = 100.0
    saturation: float = 100.0
    divergence: float = 1e6
    aggregation: str = "mean"
    cvar_alpha: float = 0.25

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "aggregation":
                if v not in ("mean", "cvar"):
                    raise ValueError(f"objective.aggregation={v!r}; allowed: 'mean', 'cvar'")
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"objective.{f.name} must be a finite number >= 0, got {v!r}")
        if self.divergence <= 0:
            raise ValueError(f"objective.divergence must be > 0, got {self.divergence!r}")
        if not 0 < self.cvar_alpha <= 1:
            raise ValueError(f"objective.cvar_alpha must be in (0, 1], got {self.cvar_alpha!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> ObjectiveConfig:
        """Build from a mapping; unknown keys are errors."""
        data = dict(data or {})
        check_keys(data, [f.name for f in fields(cls)], "objective setting(s)")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the run's config file."""
        return asdict(self)


def _terms(m: Mapping[str, np.ndarray], cfg: ObjectiveConfig) -> dict[str, np.ndarray]:
    """The weighted parts of the lane cost (nan for lanes without window metrics)."""
    def a(key: str) -> np.ndarray:
        return np.asarray(m[key], dtype=float)

    return {
        "cost_err": cfg.err1 * a("err1") + cfg.err2 * a("err2"),
        "cost_input": cfg.input * (a("ic_rms1") + a("ic_rms2")),
        "cost_chattering": cfg.chattering * (a("chattering1") + a("chattering2")),
        "cost_saturation": cfg.saturation * (a("sat_frac1") + a("sat_frac2")),
    }


def lane_costs(m: Mapping[str, np.ndarray], T: float, cfg: ObjectiveConfig) -> np.ndarray:
    """Finite cost of each lane.

    Parameters
    ----------
    m
        Output of :func:`capri_gym.metrics.compute_metrics` for M lanes.
    T
        Episode length (s), for the divergence penalty.
    cfg
        Weights.

    Returns
    -------
    numpy.ndarray
        (M,) costs, all finite.
    """
    raw = sum(_terms(m, cfg).values())
    diverged = np.asarray(m["diverged"], dtype=bool) | ~np.isfinite(raw)
    t_end = np.clip(np.nan_to_num(np.asarray(m["t_end"], dtype=float), nan=0.0), 0.0, T)
    penalty = cfg.divergence * (2.0 - t_end / T)
    completed = np.minimum(np.nan_to_num(raw, nan=cfg.divergence, posinf=cfg.divergence), cfg.divergence)
    return np.where(diverged, penalty, completed)


def aggregate(costs: np.ndarray, cfg: ObjectiveConfig) -> np.ndarray:
    """(N, S) lane costs -> (N,) trial costs by mean or CVaR over the S seeds
    (:func:`tuning.aggregation.aggregate`, the one CVaR of the package)."""
    return aggregate_over(costs, cfg.aggregation, cfg.cvar_alpha, axis=1)


def _mean_or_none(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def criteria(m: Mapping[str, np.ndarray], costs: np.ndarray, n: int, cfg: ObjectiveConfig) -> list[dict]:
    """Per-trial criteria: seed means of :data:`CRITERIA` and of the cost terms, lane costs,
    number of diverged and failed lanes and the earliest stop time.

    Parameters
    ----------
    m
        Metrics of N x S lanes, trial-major (lane i s is trial i, seed s).
    costs
        (N, S) lane costs.
    n
        Number of trials N.
    cfg
        Weights (for the cost terms).
    """
    s = costs.shape[1]
    means = {k: _row_means(m[k], n, s) for k in CRITERIA}
    means.update({k: _row_means(v, n, s) for k, v in _terms(m, cfg).items()})
    diverged = np.asarray(m["diverged"], dtype=bool).reshape(n, s).sum(axis=1).tolist()
    failed = np.asarray(m["failed"], dtype=bool).reshape(n, s).sum(axis=1).tolist()
    t_end = np.asarray(m["t_end"], dtype=float).reshape(n, s).min(axis=1).tolist()
    lane = costs.tolist()
    out = []
    for i in range(n):
        row: dict[str, Any] = {k: v[i] for k, v in means.items()}
        row.update(n_diverged=diverged[i], n_failed=failed[i], t_end_min=t_end[i], lane_costs=lane[i])
        out.append(row)
    return out


def _row_means(x: np.ndarray, n: int, s: int) -> list[float | None]:
    """:func:`_mean_or_none` of each trial's S lanes, bit for bit: a row of finite values is
    one contiguous row of the (N, S) array, which numpy sums as it sums that row alone (the
    same pairwise order); a row with a non-finite value goes through the filter."""
    x = np.asarray(x, dtype=float).reshape(n, s)
    with np.errstate(invalid="ignore", over="ignore"):
        means = x.mean(axis=1).tolist()
    finite = np.isfinite(x).all(axis=1).tolist()
    return [means[i] if finite[i] else _mean_or_none(x[i]) for i in range(n)]


@dataclass(frozen=True)
class ObjectiveResult:
    """Costs of N trials and their criteria.

    Attributes
    ----------
    costs
        (N,) finite trial costs.
    criteria
        N dicts (see :func:`criteria`), stored as Optuna user attributes.
    """

    costs: np.ndarray
    criteria: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class Objective:
    """gains (N, G) -> :class:`ObjectiveResult`, one batched-evaluator call of N x S lanes.

    Attributes
    ----------
    evaluate
        Lane evaluator (:data:`LaneEvaluator`), e.g. :meth:`tuning.evaluator.Setting.evaluate`.
    seeds
        The S noise seeds, the same for every trial (common random numbers).
    T
        Episode length (s).
    config
        Weights and aggregation.
    """

    evaluate: LaneEvaluator
    seeds: tuple[int, ...]
    T: float
    config: ObjectiveConfig = ObjectiveConfig()

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("the objective needs at least one noise seed")

    def __call__(self, gains: np.ndarray | Sequence[Sequence[float]]) -> ObjectiveResult:
        """Evaluate N gain vectors (table units), shape (N, G) or (G,)."""
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        n, s = g.shape[0], len(self.seeds)
        lanes = np.repeat(g, s, axis=0)
        seeds = np.tile(np.asarray(self.seeds, dtype=np.int64), n)
        m = self.evaluate(lanes, seeds)
        costs = lane_costs(m, self.T, self.config).reshape(n, s)
        return ObjectiveResult(aggregate(costs, self.config), criteria(m, costs, n, self.config))
