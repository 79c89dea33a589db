"""Is a reference trajectory feasible for the actuators? Exact inverse dynamics vs limits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capri_gym.model import PlantParams, inverse_dynamics
from capri_gym.trajectories import Reference

__all__ = ["Feasibility", "feasibility"]


@dataclass(frozen=True)
class Feasibility:
    """Feed-forward torque needed along a reference, against the saturation limits.

    Attributes
    ----------
    peak
        Max |tau_i| over the run, per joint (N m, link side).
    steady_peak
        Max |tau_i| over the second half of the run (N m).
    limit
        Saturation limits per joint (N m); ``inf`` = none.
    fraction_over
        Fraction of samples with |tau_i| above the limit, per joint.
    peak_p22_offset
        Max |p22d - p12d|, the spring deflection the motion needs (rad).
    """

    peak: tuple[float, float]
    steady_peak: tuple[float, float]
    limit: tuple[float, float]
    fraction_over: tuple[float, float]
    peak_p22_offset: float

    @property
    def feasible(self) -> bool:
        """True when the torque never exceeds the limits."""
        return max(self.fraction_over) == 0.0


def feasibility(
    params: PlantParams,
    reference: Reference,
    T: float = 20.0,
    Ts: float = 1e-3,
    saturation: tuple[float, float] | None = (7.5, 7.5),
) -> Feasibility:
    """Exact inverse-dynamics torque along ``reference`` against ``saturation``.

    Parameters
    ----------
    params
        Plant parameters.
    reference
        A reference of :mod:`capri_gym.trajectories`.
    T, Ts
        Duration and sample period (s).
    saturation
        Per-joint torque limits (N m, link side) or ``None``.
    """
    t = np.arange(int(round(T / Ts)) + 1) * Ts
    out = inverse_dynamics(params, reference(t)[:, :5])
    tau = np.abs(out["tau"])
    limit = (np.inf, np.inf) if saturation is None else tuple(float(s) for s in saturation)
    half = t >= T / 2
    return Feasibility(
        peak=tuple(float(v) for v in tau.max(axis=1)),
        steady_peak=tuple(float(v) for v in tau[:, half].max(axis=1)),
        limit=limit,
        fraction_over=tuple(float(np.mean(tau[j] > limit[j])) for j in range(2)),
        peak_p22_offset=float(np.max(np.abs(out["p22"][0] - reference(t)[1, 0]))),
    )
