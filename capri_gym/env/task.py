"""The RL task around the Capri lanes: bounded reward, action repeat, scaled observation, constraints.

The lanes (:mod:`capri_gym.env.lanes`) compute the paper's per-period terms (tracking e11,
e12, input, termination); :class:`TaskOptions` turns them into what an agent is trained on,
identically in the single and the vector env:

* **Bounded cost** (``cost_cap``): each weighted tracking term is capped at ``cost_cap`` per
  control period, so that a period costs at most ``max_period_cost = 2 cost_cap + 2 w_input``.
* **Ending early is always worse** (with a cap): the divergence penalty is
  ``w_termination + n_periods * max_period_cost``, more than any episode that does not
  diverge can cost in total. A diverging policy's return is therefore below every
  non-diverging policy's return on the same episode.
* **Action repeat** (``action_repeat = N``): the agent's action is held for N control periods
  (the controller period stays ``control_period`` inside); the rewards of the N periods are
  summed. ``N = 1`` is the env of one action per period, bit for bit.
* **Scaled observation** (``obs_scaling="fixed"``): every raw entry divided by a fixed
  physical scale, plus the measured tracking errors and the spring deflection
  (:data:`SCALED_NAMES`, 23 entries of order one, clipped to +-``SCALED_BOUND``).
* **Constraint monitor**: per step, the violation of the motor current (commands beyond the
  software limit), of the link speed (beyond the tachometers' range) and of the spring
  deflection, each as a non-negative cost in ``info`` (``cost_current``, ``cost_speed``,
  ``cost_deflection``, their sum ``cost``, in the style of safe-control-gym), summed over
  the periods of the step.

The paper's criterion is untouched: ``info`` keeps the uncapped per-period terms and
``info["metrics"]`` the section-5 metrics of the traces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capri_gym.env.layout import NOBS, OBS_NAMES, OBS_REF, OBS_Y, RewardWeights

__all__ = [
    "TaskOptions", "OBS_SCALINGS", "OBS_SCALE", "SCALED_NAMES", "SCALED_BOUND", "ERROR_FEATURES",
    "scale_observation", "ConstraintLimits", "CONSTRAINT_NAMES",
]

OBS_SCALINGS = (None, "fixed")

_REF_SCALES = (1.0, 10.0, 1e2, 1e3, 1e4)  # rad, rad/s, ... rad/s^4 (steady paper peaks 0.8 .. 5e3)
OBS_SCALE = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0, *_REF_SCALES, *_REF_SCALES, 1.0, 1.0])
"""Divisor of each raw observation entry (rad, rad/s, reference orders 0-4, 2.4 A)."""
_ERR_SCALE = np.array([0.1, 0.1, 1.0, 1.0, 0.1])  # rad, rad, rad/s, rad/s, rad
ERROR_FEATURES = ("e11m", "e12m", "e11m'", "e12m'", "defl")
"""Appended entries: p11m - p11d, p12m - p12d (/0.1 rad), v11m - p11d', v12m - p12d'
(/1 rad/s), spring deflection p22m - p12m (/0.1 rad)."""
SCALED_NAMES = (*OBS_NAMES, *ERROR_FEATURES)
SCALED_BOUND = 100.0
"""Scaled entries are clipped to +-SCALED_BOUND (reached only by a diverging run)."""
CONSTRAINT_NAMES = ("cost_current", "cost_speed", "cost_deflection")

assert OBS_SCALE.shape == (NOBS,)


def _scaling_map() -> np.ndarray:
    """(NOBS, 23) matrix M with scaled = obs @ M: the scaled entries, then the errors."""
    m = np.zeros((NOBS, len(SCALED_NAMES)))
    m[np.arange(NOBS), np.arange(NOBS)] = 1.0 / OBS_SCALE
    pairs = ((OBS_Y, OBS_REF), (OBS_Y + 1, OBS_REF + 5), (OBS_Y + 3, OBS_REF + 1), (OBS_Y + 4, OBS_REF + 6),
             (OBS_Y + 2, OBS_Y + 1))  # (minuend, subtrahend) of each error entry
    for j, ((a, b), scale) in enumerate(zip(pairs, _ERR_SCALE)):
        m[a, NOBS + j] += 1.0 / scale
        m[b, NOBS + j] -= 1.0 / scale
    return m


_MAP = _scaling_map()


def scale_observation(obs: np.ndarray) -> np.ndarray:
    """Scaled observations (N, 23) float32 of raw observations ``obs`` (N, 18) (or (18,) -> (23,))."""
    scaled = np.asarray(obs, dtype=np.float64) @ _MAP
    return np.minimum(np.maximum(scaled, -SCALED_BOUND), SCALED_BOUND).astype(np.float32)


@dataclass(frozen=True)
class ConstraintLimits:
    """Limits of the constraint monitor.

    Attributes
    ----------
    current
        Command magnitude (units of 2.4 A) beyond which the software limit clips: 1.
    speed
        Link speed (rad/s) of the tachometers' range (6.98 rad/s link side, where the rig's
        tachometers clip; capri-artefacts.md 2.5), for p11' and p22'.
    deflection
        Spring deflection |p22 - p12| (rad) allowed: 0.1 rad (5 N m of cable torque at
        k = 50 N m/rad, two thirds of the 7.5 N m drive limit).
    """

    current: float = 1.0
    speed: float = 6.981
    deflection: float = 0.1

    def costs(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(N, 3) violations for actions ``u`` (N, 2) held over a period ending in states ``x`` (N, 6).

        Each is the excess over its limit, relative to the limit (0 when satisfied): current
        (sum over both motors), link speed (p11', p22'), deflection.
        """
        cur = np.maximum(np.abs(u) / self.current - 1.0, 0.0).sum(axis=1)
        spd = np.maximum(np.abs(x[:, [3, 5]]) / self.speed - 1.0, 0.0).sum(axis=1)
        defl = np.maximum(np.abs(x[:, 2] - x[:, 1]) / self.deflection - 1.0, 0.0)
        out = np.stack([cur, spd, defl], axis=1)
        return np.where(np.isfinite(out), out, SCALED_BOUND)


@dataclass(frozen=True)
class TaskOptions:
    """How the env turns the lanes' per-period terms into an agent's step (module docstring).

    Attributes
    ----------
    cost_cap
        Cap of each weighted tracking term per control period, or ``None`` (the paper's
        uncapped cost, and the one-off ``w_termination``).
    action_repeat
        Control periods per agent step (>= 1).
    obs_scaling
        ``None`` (the raw 18-entry observation) or ``"fixed"`` (:func:`scale_observation`).
    limits
        Limits of the constraint monitor.
    """

    cost_cap: float | None = None
    action_repeat: int = 1
    obs_scaling: str | None = None
    limits: ConstraintLimits = ConstraintLimits()

    def __post_init__(self) -> None:
        if self.cost_cap is not None and (isinstance(self.cost_cap, bool) or not isinstance(
                self.cost_cap, (int, float)) or not math.isfinite(self.cost_cap) or self.cost_cap <= 0):
            raise ValueError(f"cost_cap must be a positive number (cost per period) or None, "
                             f"got {self.cost_cap!r}")
        if isinstance(self.action_repeat, bool) or not isinstance(self.action_repeat, (int, np.integer)) \
                or self.action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1 (control periods per step), "
                             f"got {self.action_repeat!r}")
        if self.obs_scaling not in OBS_SCALINGS:
            raise ValueError(f"obs_scaling {self.obs_scaling!r}; allowed: None, 'fixed'")
        object.__setattr__(self, "action_repeat", int(self.action_repeat))

    @property
    def plain(self) -> bool:
        """True when a step is the lanes' period unchanged (no cap, no repeat)."""
        return self.cost_cap is None and self.action_repeat == 1

    @property
    def n_obs(self) -> int:
        """Length of the observation."""
        return NOBS if self.obs_scaling is None else len(SCALED_NAMES)

    def max_period_cost(self, w: RewardWeights) -> float:
        """Largest cost of one control period that does not diverge (capped tracking, input)."""
        if self.cost_cap is None:
            return math.inf
        return 2.0 * self.cost_cap + 2.0 * w.input

    def termination_penalty(self, w: RewardWeights, n_periods: int) -> float:
        """Penalty of a diverging period: ``w_termination + n_periods * max_period_cost`` with a cap."""
        if self.cost_cap is None:
            return w.termination
        return w.termination + n_periods * self.max_period_cost(w)

    def period_reward(self, out: np.ndarray, diverged: np.ndarray, penalty: float) -> np.ndarray:
        """(N,) reward of one period from the lanes' output columns ``out`` (N, 8).

        ``out`` holds [reward, e11 term, e12 term, input term, termination term, ...] (the
        terms are <= 0); the tracking terms are capped and the divergence penalty replaced.
        The envs read the compiled form of this, ``LaneBatch.REW``; this NumPy form is its
        reference (tests).
        """
        if self.cost_cap is None:
            return out[:, 0].copy()
        cap = self.cost_cap
        return (np.maximum(out[:, 1], -cap) + np.maximum(out[:, 2], -cap) + out[:, 3]
                - np.where(diverged, penalty, 0.0))

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """The observation an agent gets from the raw float32 observations (N, 18)."""
        return obs.copy() if self.obs_scaling is None else scale_observation(obs)

    def observation_bounds(self, raw_high: np.ndarray) -> np.ndarray:
        """Symmetric float32 bounds of the observation (raw bounds ``raw_high`` when unscaled)."""
        if self.obs_scaling is None:
            return raw_high
        return np.full(len(SCALED_NAMES), SCALED_BOUND, dtype=np.float32)
