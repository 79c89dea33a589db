"""The tuner's view of the batched evaluator :func:`capri_gym.rollout_batch`.

:class:`Setting` is everything but the gains and seeds that defines a lane (controller,
trajectory, artefacts, plant, sampling); :meth:`Setting.evaluator` gives the
``evaluate(gains (M, G), seeds (M,)) -> metrics`` function the objective calls, one
``rollout_batch`` (hence one compiled ``run_batch``) call per batch of M lanes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig
from capri_gym.controllers import Controller
from capri_gym.model.params import PlantParams
from capri_gym.rollout import BatchRollout, rollout_batch
from capri_gym.sim import SimConfig
from capri_gym.trajectories import Reference, make_reference

__all__ = ["Setting"]


@dataclass(frozen=True, eq=False)
class Setting:
    """One controller on one trajectory with one artefact profile.

    Attributes
    ----------
    controller
        The configured controller (its gain spec gives names, bounds, paper values).
    traj
        Trajectory spec: 1, 2, 3 or a user definition (file or mapping).
    artefacts
        The resolved artefact profile (its torque limit is the one applied).
    sim
        Sampling, integration, episode length T and divergence bounds.
    plant
        Nominal true plant.
    """

    controller: Controller
    traj: Any
    artefacts: ArtefactConfig
    sim: SimConfig = SimConfig()
    plant: PlantParams = dataclasses.field(default_factory=PlantParams.default)

    @cached_property
    def reference(self) -> Reference:
        """The trajectory, built once (validates the spec)."""
        return make_reference(self.traj)

    @property
    def paper_traj(self) -> int | None:
        """1, 2 or 3 for the paper's trajectories, else ``None``."""
        if isinstance(self.traj, (int, np.integer)) and not isinstance(self.traj, bool):
            return int(self.traj) if self.traj in (1, 2, 3) else None
        return None

    def with_traj(self, traj: Any) -> Setting:
        """The same setting on another trajectory."""
        return dataclasses.replace(self, traj=traj)

    def rollout(self, gains: np.ndarray, seeds: np.ndarray, record_full: bool = False) -> BatchRollout:
        """One :func:`capri_gym.rollout_batch` call: (M, G) table-unit gains, (M,) seeds."""
        traj = self.traj if self.paper_traj is not None else self.reference
        return rollout_batch(self.controller, np.atleast_2d(np.asarray(gains, dtype=float)), traj,
                             np.asarray(seeds, dtype=np.int64), T=self.sim.T,
                             saturation="profile", artefacts=self.artefacts,
                             plant=self.plant, sim=self.sim, record_full=record_full,
                             check_bounds=False)

    def evaluate(self, gains: np.ndarray, seeds: np.ndarray) -> Mapping[str, np.ndarray]:
        """Metrics of M lanes (``compute_metrics`` output), one batched call."""
        return self.rollout(gains, seeds).metrics

    def describe(self) -> dict[str, Any]:
        """Plain data for the run's config and provenance."""
        return {
            "controller": self.controller.describe(),
            "trajectory": self.reference.describe(),
            "artefacts": self.artefacts.name,
            "artefacts_resolved": self.artefacts.to_dict(),
            "sim": dataclasses.asdict(self.sim.resolved(self.artefacts)),  # substeps as run
            "plant": self.plant.variant_name,
        }
