"""Gain specifications: names, units, tuning bounds, log flags and the paper's values.

One :class:`GainSpec` per controller, read from ``configs/controllers.yaml`` (Tables 3-8 of
the paper) by :func:`spec_from_config`; the registry keeps each controller's
(:func:`capri_gym.controllers.gain_spec`). The same object serves validation, the CLI,
Optuna and scipy. Gain values are in *table units* everywhere outside the compiled core;
:meth:`GainSpec.si_factors` converts (torque-type gains times ``gain_scale``, capri-model.md
section 5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from capri_gym.config import check_keys, load_config

__all__ = ["Gain", "GainSpec", "spec_from_config", "PAPER_TRAJECTORIES"]

PAPER_TRAJECTORIES = (1, 2, 3)
"""The trajectories with a column in the paper's gain tables."""

_GAIN_KEYS = ("unit", "torque", "paper", "bounds", "log", "doc")
_CONTROLLER_KEYS = ("table", "gains", "paper_from")


@dataclass(frozen=True)
class Gain:
    """One gain of a controller.

    Attributes
    ----------
    name
        Identifier (``kp1``, ``lam2``, ...), as in capri-model.md section 9.
    unit
        Link-side SI unit after conversion (``1/s``, ``N m/rad``, ``N m s/rad``).
    torque
        Torque-type gain: table value x ``gain_scale`` = SI value. Otherwise used as printed.
    bounds
        (low, high) tuning bounds in table units, 0 < low < high.
    log
        Sample on a log scale when tuning.
    doc
        One-line meaning.
    """

    name: str
    unit: str
    torque: bool
    bounds: tuple[float, float]
    log: bool = True
    doc: str = ""

    def __post_init__(self) -> None:
        lo, hi = self.bounds
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
            raise ValueError(f"gain {self.name}: bounds must satisfy 0 < low < high, got {self.bounds}")


@dataclass(frozen=True)
class GainSpec:
    """The gain vector of one controller.

    Attributes
    ----------
    controller
        Registry name (``pd`` ... ``c4``).
    gains
        The gains in the order of the compiled gain vector.
    paper
        Table values (table units) for trajectories 1, 2, 3: ``paper[j]`` is the column of
        trajectory j + 1.
    table
        Where the paper's values come from.
    """

    controller: str
    gains: tuple[Gain, ...]
    paper: tuple[tuple[float, ...], ...]
    table: str = ""

    def __post_init__(self) -> None:
        names = self.names
        if len(set(names)) != len(names):
            raise ValueError(f"{self.controller}: duplicate gain names in {names}")
        if len(self.paper) != len(PAPER_TRAJECTORIES) or any(len(c) != len(names) for c in self.paper):
            raise ValueError(f"{self.controller}: paper values must be 3 columns of {len(names)} gains")
        for column in self.paper:
            self.check(np.asarray(column, dtype=float))

    # ---- views ------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """Gain names in vector order."""
        return tuple(g.name for g in self.gains)

    @property
    def size(self) -> int:
        """Length G of the gain vector."""
        return len(self.gains)

    @property
    def units(self) -> tuple[str, ...]:
        """Link-side SI units, in vector order."""
        return tuple(g.unit for g in self.gains)

    @property
    def lower(self) -> np.ndarray:
        """(G,) lower tuning bounds (table units)."""
        return np.array([g.bounds[0] for g in self.gains])

    @property
    def upper(self) -> np.ndarray:
        """(G,) upper tuning bounds (table units)."""
        return np.array([g.bounds[1] for g in self.gains])

    @property
    def log_scale(self) -> np.ndarray:
        """(G,) bool: sample on a log scale."""
        return np.array([g.log for g in self.gains])

    @property
    def torque_mask(self) -> np.ndarray:
        """(G,) bool: torque-type gains (scaled by gain_scale)."""
        return np.array([g.torque for g in self.gains])

    def si_factors(self, gain_scale: float) -> np.ndarray:
        """(G,) factors table units -> link-side SI."""
        return np.where(self.torque_mask, float(gain_scale), 1.0)

    def paper_values(self, traj: int) -> np.ndarray:
        """(G,) the paper's gains for trajectory ``traj`` (1, 2 or 3), table units."""
        if traj not in PAPER_TRAJECTORIES:
            raise ValueError(f"the paper's gain tables have columns for trajectories 1, 2, 3, not {traj!r}")
        return np.array(self.paper[traj - 1], dtype=float)

    def as_dict(self, values: np.ndarray | Sequence[float]) -> dict[str, float]:
        """{name: value} of a (G,) vector."""
        return {n: float(v) for n, v in zip(self.names, np.asarray(values, dtype=float))}

    # ---- validation ---------------------------------------------------------------------------
    def from_mapping(self, values: Mapping[str, Any]) -> np.ndarray:
        """(G,) vector from {name: value}; every gain must be given, no other key."""
        check_keys(values, self.names, f"gain name(s) of controller {self.controller}")
        missing = [n for n in self.names if n not in values]
        if missing:
            raise ValueError(f"missing gain(s) {missing} of controller {self.controller}; "
                             f"expected all of {list(self.names)}")
        try:
            return np.array([float(values[n]) for n in self.names])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gains of controller {self.controller} must be numbers: {exc}") from None

    def check(self, values: np.ndarray, check_bounds: bool = True) -> np.ndarray:
        """Validate gain vectors of shape (G,) or (N, G) (table units); returns them as float.

        Raises
        ------
        ValueError
            Wrong length, non-finite values, or (``check_bounds``) a value outside its
            bounds; the message names the gain, its value and the bound.
        """
        a = np.asarray(values, dtype=float)
        if a.ndim not in (1, 2) or a.shape[-1] != self.size:
            raise ValueError(f"controller {self.controller} takes {self.size} gains "
                             f"{list(self.names)}, got shape {a.shape}")
        rows = a.reshape(-1, self.size)
        for j, g in enumerate(self.gains):
            bad = ~np.isfinite(rows[:, j])
            if bad.any():
                raise ValueError(f"gain {g.name} of controller {self.controller} must be finite, "
                                 f"got {rows[:, j][bad][0]!r}")
        for j, g in enumerate(self.gains if check_bounds else ()):
            col = rows[:, j]
            out = (col < g.bounds[0]) | (col > g.bounds[1])
            if out.any():
                raise ValueError(f"gain {g.name} = {col[out][0]:g} of controller {self.controller} is "
                                 f"outside its bounds [{g.bounds[0]:g}, {g.bounds[1]:g}] (table units, "
                                 "configs/controllers.yaml)")
        return a


# ---- loading ------------------------------------------------------------------------------------
@lru_cache(maxsize=1)
def _config() -> dict[str, Any]:
    data = load_config("controllers")
    check_keys(data, ("controllers",), "top-level key(s) of controllers.yaml")
    return data["controllers"]


def _build(name: str, entries: Mapping[str, Any]) -> GainSpec:
    check_keys(entries, _CONTROLLER_KEYS, f"key(s) of controller {name!r} in controllers.yaml")
    gains = []
    for gname, g in entries["gains"].items():
        check_keys(g, _GAIN_KEYS, f"key(s) of gain {name}.{gname}")
        gains.append(Gain(gname, str(g["unit"]), bool(g["torque"]),
                          (float(g["bounds"][0]), float(g["bounds"][1])), bool(g.get("log", True)),
                          str(g.get("doc", ""))))
    source = entries.get("paper_from")
    table = _config()[source]["gains"] if source else entries["gains"]
    names = [g.name for g in gains]
    if list(table) != names:
        raise ValueError(f"controller {name}: paper_from {source!r} has gains {list(table)}, not {names}")
    paper = tuple(tuple(float(table[n]["paper"][j]) for n in names) for j in range(3))
    return GainSpec(name, tuple(gains), paper, str(entries.get("table", "")))


def spec_from_config(controller: str, entries: Mapping[str, Any] | None = None) -> GainSpec:
    """The :class:`GainSpec` of ``controller`` from its ``configs/controllers.yaml`` entry.

    Parameters
    ----------
    controller
        Controller name.
    entries
        An entry in that file's form (``table``, ``gains``, ``paper_from``) instead of the
        file's own entry ``controller``.

    Raises
    ------
    ValueError
        No such entry (the message lists the file's controllers), or a malformed one.
    """
    if entries is None:
        cfg = _config()
        if controller not in cfg:
            raise ValueError(f"no gain specification for {controller!r} in configs/controllers.yaml; "
                             f"allowed: {list(cfg)}")
        entries = cfg[controller]
    if not isinstance(entries, Mapping) or not isinstance(entries.get("gains"), Mapping):
        raise ValueError(f"the gain specification of {controller!r} must be a mapping with 'gains', "
                         f"got {entries!r}")
    return _build(controller, entries)
