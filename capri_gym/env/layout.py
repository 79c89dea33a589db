"""The observation layout of the Capri env, defined once, and the reward weights.

Observation (float32, length :data:`NOBS`): the measured vector y of the artefact chain, the
reference derivatives the paper's controllers use, and the previous action. Each field is a
(name, unit, description) row of :data:`OBS_FIELDS`; the index constants below and the
bounds of :func:`observation_bounds` follow from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.config import check_keys

__all__ = [
    "OBS_FIELDS", "OBS_NAMES", "NOBS", "OBS_Y", "OBS_REF", "OBS_PREV", "REF_BOUNDS",
    "observation_bounds", "RewardWeights",
]

_ORDER_UNITS = ("rad", "rad/s", "rad/s^2", "rad/s^3", "rad/s^4")
_ORDER_MARKS = ("", "'", "''", "'''", "''''")


def _ref_rows(joint: str, what: str) -> tuple[tuple[str, str, str], ...]:
    return tuple(
        (f"{joint}d{mark}", unit, f"desired {what}, derivative of order {m} at t_k")
        for m, (mark, unit) in enumerate(zip(_ORDER_MARKS, _ORDER_UNITS))
    )


OBS_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("p11m", "rad", "link-1 (= motor-1) angle from the motor-1 encoder"),
    ("p12m", "rad", "link-2 absolute angle: encoder p11 + elbow potentiometer (16-bit ADC)"),
    ("p22m", "rad", "motor-2 chain angle, link side, from the motor-2 encoder"),
    ("v11m", "rad/s", "p11' from tachometer 1 (ripple, noise, clipping, burst, 16-bit ADC)"),
    ("v12m", "rad/s", "p12' estimate: low-passed backward difference of p12m"),
    ("v22m", "rad/s", "p22' from tachometer 2"),
    *_ref_rows("p11", "link-1 angle"),
    *_ref_rows("p12", "link-2 angle"),
    ("u1_prev", "2.4 A", "previous action of joint 1, clipped to [-1, 1]"),
    ("u2_prev", "2.4 A", "previous action of joint 2, clipped to [-1, 1]"),
)
"""(name, unit, description) of every observation entry, in order."""

OBS_NAMES: tuple[str, ...] = tuple(row[0] for row in OBS_FIELDS)
NOBS = len(OBS_FIELDS)
OBS_Y = 0
"""Index of p11m; y = obs[OBS_Y:OBS_Y + 6] = [p11m, p12m, p22m, v11m, v12m, v22m]."""
OBS_REF = 6
"""Index of p11d; obs[OBS_REF + 5 j + m] = d^m/dt^m of joint j (0: p11d, 1: p12d)."""
OBS_PREV = 16
"""Index of u1_prev."""

REF_BOUNDS = (10.0, 1.0e3, 1.0e5, 1.0e7, 1.0e9)
"""Observation bounds of the reference orders 0..4 (the paper's peaks: 0.8 rad, 9.4 rad/s,
130 rad/s^2, 1.7e5 rad/s^4); a user reference beyond them is clipped (with a warning)."""


def observation_bounds(max_angle: float, max_speed: float) -> np.ndarray:
    """Symmetric bounds (float32, length NOBS) that every observation lies within.

    Angles get twice the divergence bound ``max_angle`` (rad), speeds twice ``max_speed``
    (rad/s), so that noise never reaches them before the episode ends; the env clips the
    terminal observation of a diverged run to them.
    """
    high = np.empty(NOBS, dtype=np.float32)
    high[OBS_Y:OBS_Y + 3] = 2.0 * max_angle
    high[OBS_Y + 3:OBS_Y + 6] = 2.0 * max_speed
    for j in range(2):
        high[OBS_REF + 5 * j:OBS_REF + 5 * j + 5] = REF_BOUNDS
    high[OBS_PREV:OBS_PREV + 2] = 1.0
    return high


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-step reward.

    reward = -(e11 w_e11 + e12 w_e12) - input - termination, with (section "Rewards" of
    :class:`capri_gym.env.CapriArmEnv`)

    * tracking: ``e11`` (``e12``) times (p11 - p11d)^2 ((p12 - p12d)^2) Ts / 1e-4, the true
      angles at the new sample: summed over an episode window this is the paper's err1
      (err2) in 1e-4 rad^2 s;
    * ``input`` times (u1^2 + u2^2), u the action clipped to [-1, 1] (units of 2.4 A);
    * ``termination``: paid once when the run diverges (default 1e4, the failure level of err2).
    """

    e11: float = 1.0
    e12: float = 1.0
    input: float = 1e-3
    termination: float = 1e4

    def __post_init__(self) -> None:
        for name in ("e11", "e12", "input", "termination"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"reward weight {name}={v!r} must be a finite number >= 0")

    @classmethod
    def from_any(cls, value: RewardWeights | Mapping[str, Any] | None) -> RewardWeights:
        """From ``None`` (defaults), a mapping of some weights, or an instance."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(f"reward_weights must be a mapping or RewardWeights, got {value!r}")
        check_keys(value, ("e11", "e12", "input", "termination"), "reward weight(s)")
        return cls(**{k: float(v) for k, v in value.items()})
