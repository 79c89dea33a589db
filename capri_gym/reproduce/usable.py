"""The usable-run rule: a run that does not fail can still be beyond what the paper accepted.

A run *fails* when it diverges or its err2 exceeds :data:`capri_gym.metrics.FAIL_ERR2` (an
RMS link error of 18 degrees). The paper judged tracking and input together (section 4:
"the shape and the magnitude of the input", chattering, saturation), so a run that does not
fail is *unusable* when any of these is beyond the worst the paper accepted:

tracking
    err2 above the largest err2 Tables 1-2 print for that trajectory, re-tuned or bracketed
    (``configs/reproduce.yaml``; 84.5 on trajectory 1 (PD), 1300 on trajectory 2 (SPB), 93 on
    trajectory 3 (C1), 1e-4 rad^2 s). A trajectory outside the paper's three gets the largest
    of the three.
input saturation
    a share of saturated control periods above :data:`SAT_FRAC_MAX` on a joint.
chattering
    chattering above :data:`CHATTERING_MAX` on a joint (A per sample).

The paper prints no number for the input, so the two input limits are **[CHOICE]**s read from
the runs the paper accepted as this package reproduces them: the largest saturation share and
chattering among the paper's accepted (controller, trajectory, gains) runs on the rig's default
sensors (``results/paper/runs.csv``, case ``paper``, zero initial state) that the simulation
does not fail, rounded up to two significant digits. C1 on trajectory 2 sets joint 2's two
(it saturates joint 2 for 21 % of the periods and chatters most; the paper accepted it and
says it chatters much more than C3 and C4); SLI with trajectory-1 gains on trajectory 2 sets
joint 1's saturation, C3 with trajectory-1 gains on trajectory 2 joint 1's chattering.
``tests/test_capri_gym/reproduce/test_usable.py`` checks the constants
against the committed reproduction. The rule is a setting (:class:`UsableRule`): a study may
loosen it and says so.

Examples
--------
>>> rule = UsableRule.paper()
>>> rule.err2_max(1), rule.err2_max(2), rule.err2_max(3)
(84.5, 1300.0, 93.0)
>>> rule.reasons({"failed": False, "err2": 40.0, "sat_frac2": 0.73, "chattering2": 0.2}, 1)
['sat_frac2 0.73 > 0.21']
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from capri_gym.trajectories import paper_trajectory

__all__ = ["UsableRule", "SAT_FRAC_MAX", "CHATTERING_MAX", "paper_worst_err2"]

SAT_FRAC_MAX = {1: 0.06, 2: 0.21}
"""[CHOICE] Largest accepted share of saturated control periods per joint (-): SLI with
trajectory-1 gains on trajectory 2 (joint 1, 0.0594) and C1 on trajectory 2 (joint 2, 0.206),
rounded up."""

CHATTERING_MAX = {1: 0.17, 2: 1.1}
"""[CHOICE] Largest accepted chattering per joint (A per sample): C3 with trajectory-1 gains on
trajectory 2 (joint 1, 0.162) and C1 on trajectory 2 (joint 2, 1.03), rounded up."""


def paper_worst_err2() -> dict[int, float]:
    """Per paper trajectory, the largest err2 Tables 1-2 print (1e-4 rad^2 s), either column."""
    from capri_gym.reproduce.config import load_repro_config

    out: dict[int, float] = {}
    for entry in load_repro_config().paper.values():
        for traj, value in entry["err2"].items():
            values = value if isinstance(value, list) else [value]
            numbers = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
            if numbers:
                out[int(traj)] = max(out.get(int(traj), 0.0), *numbers)
    return out


@dataclass(frozen=True)
class UsableRule:
    """Limits beyond which a run that did not fail is unusable (see the module docstring).

    Attributes
    ----------
    err2
        {paper trajectory: largest accepted err2 (1e-4 rad^2 s)}.
    err2_factor
        Multiplies the err2 limits (1: the paper's own worst).
    sat_frac
        {joint: largest accepted share of saturated periods (-)}.
    chattering
        {joint: largest accepted chattering (A per sample)}.
    """

    err2: Mapping[int, float] = field(default_factory=dict)
    err2_factor: float = 1.0
    sat_frac: Mapping[int, float] = field(default_factory=lambda: dict(SAT_FRAC_MAX))
    chattering: Mapping[int, float] = field(default_factory=lambda: dict(CHATTERING_MAX))

    def __post_init__(self) -> None:
        if not (isinstance(self.err2_factor, (int, float)) and self.err2_factor > 0):
            raise ValueError(f"err2_factor must be > 0, got {self.err2_factor!r}")

    @classmethod
    def paper(cls, **changes: Any) -> UsableRule:
        """The rule of the paper's tables (:func:`paper_worst_err2`) and the input choices."""
        return cls(err2=paper_worst_err2(), **changes)

    def err2_max(self, trajectory: Any) -> float:
        """The err2 limit on ``trajectory`` (1e-4 rad^2 s): its own on the paper's three, the
        largest of them elsewhere."""
        n = paper_trajectory(trajectory) if isinstance(trajectory, (int, str)) else None
        limit = self.err2.get(n) if n is not None else None
        return self.err2_factor * (limit if limit is not None else max(self.err2.values()))

    def reasons(self, metrics: Mapping[str, Any], trajectory: Any, suffix: str = "") -> list[str]:
        """Why a run (or a cell's seed means) is unusable; ``[]`` when it is usable or failed.

        Parameters
        ----------
        metrics
            ``failed``, ``err2`` and, where recorded, ``sat_frac1/2``, ``chattering1/2``
            (each name followed by ``suffix``, e.g. ``"_mean"`` for a study row). A metric
            that is missing or not finite is not judged.
        trajectory
            The run's trajectory (1, 2, 3 or a user one).
        """
        if metrics.get("failed"):
            return []
        out = []
        checks = [("err2", self.err2_max(trajectory))]
        checks += [(f"sat_frac{j}", v) for j, v in sorted(self.sat_frac.items())]
        checks += [(f"chattering{j}", v) for j, v in sorted(self.chattering.items())]
        for name, limit in checks:
            value = metrics.get(name + suffix)
            if isinstance(value, (int, float)) and math.isfinite(value) and value > limit:
                out.append(f"{name} {value:.3g} > {limit:.3g}")
        return out

    def usable(self, metrics: Mapping[str, Any], trajectory: Any, suffix: str = "") -> bool:
        """Not failed and within every limit."""
        return not metrics.get("failed") and not self.reasons(metrics, trajectory, suffix)

    def describe(self) -> dict[str, Any]:
        """Plain data for reports and provenance."""
        return {"err2": {str(k): v for k, v in sorted(self.err2.items())}, "err2_factor": self.err2_factor,
                "sat_frac": {str(k): v for k, v in self.sat_frac.items()},
                "chattering": {str(k): v for k, v in self.chattering.items()}}
