"""The search space of a controller, from its gain specification (bounds, log flags).

One object serves Optuna (:meth:`SearchSpace.distributions`) and scipy (the unit cube,
:meth:`SearchSpace.from_unit`: log-scaled gains are uniform in their logarithm). Bounds may
be narrowed or widened per gain (``bounds:`` in ``configs/tuning.yaml``, ``--bound``); bounds
that exclude the paper's gains of the tuned trajectory are an error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from capri_gym.config import check_keys
from capri_gym.controllers import GainSpec

__all__ = ["SearchSpace", "parse_bound"]


@dataclass(frozen=True)
class SearchSpace:
    """Box of gain vectors in table units.

    Attributes
    ----------
    controller
        Registry name.
    names
        Gain names in vector order.
    low, high
        (G,) bounds, table units, 0 < low < high.
    log
        (G,) bool: sample uniformly in log(gain).
    """

    controller: str
    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    log: np.ndarray

    @classmethod
    def from_spec(cls, spec: GainSpec, bounds: Mapping[str, Sequence[float]] | None = None) -> SearchSpace:
        """The spec's box with some gains' bounds replaced by ``bounds`` {name: (low, high)}."""
        bounds = dict(bounds or {})
        check_keys(bounds, spec.names, f"gain name(s) in the bounds of controller {spec.controller}")
        low, high = spec.lower.astype(float), spec.upper.astype(float)
        for j, name in enumerate(spec.names):
            if name in bounds:
                b = bounds[name]
                if len(b) != 2 or not 0 < float(b[0]) < float(b[1]) < np.inf:
                    raise ValueError(f"bounds of gain {spec.controller}.{name} must be 0 < low < high, "
                                     f"got {list(b)}")
                low[j], high[j] = float(b[0]), float(b[1])
        return cls(spec.controller, spec.names, low, high, spec.log_scale.astype(bool))

    @property
    def size(self) -> int:
        """Number of gains G."""
        return len(self.names)

    def check_contains(self, gains: np.ndarray, what: str) -> None:
        """Raise ``ValueError`` naming the first gain of ``gains`` (G,) outside the box."""
        g = np.asarray(gains, dtype=float)
        for j, name in enumerate(self.names):
            if not self.low[j] <= g[j] <= self.high[j]:
                raise ValueError(f"the bounds [{self.low[j]:g}, {self.high[j]:g}] of gain "
                                 f"{self.controller}.{name} exclude {what} {name} = {g[j]:g}; "
                                 f"allowed: bounds that contain it")

    def clip(self, gains: np.ndarray) -> np.ndarray:
        """Gains clipped into the box."""
        return np.clip(np.asarray(gains, dtype=float), self.low, self.high)

    def distributions(self) -> dict[str, optuna.distributions.FloatDistribution]:
        """Optuna distributions, one per gain."""
        return {n: optuna.distributions.FloatDistribution(float(lo), float(hi), log=bool(lg))
                for n, lo, hi, lg in zip(self.names, self.low, self.high, self.log)}

    def vector(self, params: Mapping[str, float]) -> np.ndarray:
        """(G,) gains from {name: value}."""
        return np.array([float(params[n]) for n in self.names])

    def params(self, gains: np.ndarray) -> dict[str, float]:
        """{name: value} of a (G,) vector."""
        return {n: float(v) for n, v in zip(self.names, np.asarray(gains, dtype=float))}

    def _warp(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.where(self.log, np.log(self.low), self.low)
        hi = np.where(self.log, np.log(self.high), self.high)
        return lo, hi

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """(..., G) points of the unit cube -> gains (log gains uniform in their logarithm)."""
        lo, hi = self._warp()
        w = lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (hi - lo)
        return self.clip(np.where(self.log, np.exp(w), w))

    def to_unit(self, gains: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`from_unit`."""
        lo, hi = self._warp()
        g = np.asarray(gains, dtype=float)
        w = np.where(self.log, np.log(g), g)
        return np.clip((w - lo) / (hi - lo), 0.0, 1.0)

    def at_bounds(self, gains: np.ndarray, margin: float = 0.02) -> list[dict[str, Any]]:
        """The gains of a (G,) vector within ``margin`` of the (log-scaled) box's width of a bound.

        Returns
        -------
        list of dict
            ``{"gain", "value", "bound", "side" ("lower" | "upper"), "suggest"}`` per gain at a
            bound, where ``suggest`` is a ``--bound NAME=LOW:HIGH`` ten times wider on that side.
        """
        u = self.to_unit(gains)
        out = []
        for j, name in enumerate(self.names):
            lo, hi, value = float(self.low[j]), float(self.high[j]), float(np.asarray(gains)[j])
            if u[j] <= margin:
                out.append({"gain": name, "value": value, "bound": lo, "side": "lower",
                            "suggest": f"--bound {name}={lo / 10:g}:{hi:g}"})
            elif u[j] >= 1.0 - margin:
                out.append({"gain": name, "value": value, "bound": hi, "side": "upper",
                            "suggest": f"--bound {name}={lo:g}:{hi * 10:g}"})
        return out

    def describe(self) -> dict[str, dict]:
        """{name: {low, high, log}} for the run's config file."""
        return {n: {"low": float(lo), "high": float(hi), "log": bool(lg)}
                for n, lo, hi, lg in zip(self.names, self.low, self.high, self.log)}


def parse_bound(text: str) -> tuple[str, tuple[float, float]]:
    """``"kd22=0.5:20"`` -> ``("kd22", (0.5, 20.0))``."""
    name, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    try:
        if not (sep and sep2 and name.strip()):
            raise ValueError
        return name.strip(), (float(lo), float(hi))
    except ValueError:
        raise ValueError(f"--bound {text!r}: expected NAME=LOW:HIGH, e.g. kd22=0.5:20") from None
