"""The resolved, validated settings of a Capri env (shared by the single and vector env)."""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig, get_profile
from capri_gym.env.layout import RewardWeights
from capri_gym.model import PlantParams
from capri_gym.sim import SimConfig
from capri_gym.trajectories import make_reference

__all__ = ["EnvSetup", "resolve_plant", "resolve_x0"]


def resolve_plant(plant: PlantParams | str | None) -> PlantParams:
    """``None`` -> the default plant, a variant name -> that variant, else the params."""
    if plant is None:
        return PlantParams.default()
    if isinstance(plant, str):
        return PlantParams.variant(plant)
    if isinstance(plant, PlantParams):
        return plant
    raise TypeError(f"plant/belief must be PlantParams, a variant name or None, got {plant!r}")


def resolve_x0(x0: Any) -> np.ndarray:
    """Initial state [p11, p12, p22, p11', p12', p22'] (rad, rad/s), finite, shape (6,)."""
    a = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"x0 must be 6 finite values [p11, p12, p22, p11', p12', p22'], got {x0!r}")
    return np.array(a)


@dataclass(frozen=True)
class EnvSetup:
    """Everything an episode of the env depends on, validated.

    Attributes
    ----------
    trajectory
        The reference spec (passed to :func:`capri_gym.trajectories.make_reference`).
    artefacts
        The artefact profile (its mismatch and friction act on the true plant).
    plant
        Nominal plant parameters: the true plant before mismatch.
    belief
        The parameters a model-based controller believes (``ControllerPolicy`` uses them).
    sim
        Control period, substeps, episode length and divergence bounds.
    weights
        Reward weights.
    x0
        Initial state (rad, rad/s).
    """

    trajectory: Any
    artefacts: ArtefactConfig
    plant: PlantParams
    belief: PlantParams
    sim: SimConfig
    weights: RewardWeights
    x0: tuple[float, ...]

    @classmethod
    def create(
        cls,
        trajectory: Any = 1,
        artefacts: str | ArtefactConfig | Mapping[str, Any] = "paper",
        artefact_overrides: Mapping[str, Any] | None = None,
        plant: PlantParams | str | None = None,
        belief: PlantParams | str | None = None,
        episode_length: float = 20.0,
        control_period: float = 1e-3,
        substeps: int | None = None,
        max_angle: float = 20.0,
        max_speed: float = 500.0,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        x0: Any = None,
    ) -> EnvSetup:
        """Validate the env's keyword arguments (see :class:`capri_gym.env.CapriArmEnv`)."""
        plant_p = resolve_plant(plant)
        cfg = get_profile(artefacts, artefact_overrides)
        sim = SimConfig(Ts=control_period, substeps=substeps, T=episode_length,
                        max_angle=max_angle, max_speed=max_speed).resolved(cfg)
        cfg.to_array(plant_p, sim.Ts, sim.substeps)  # validates the delay against the substep
        setup = cls(trajectory, cfg, plant_p, resolve_plant(belief) if belief is not None else plant_p,
                    sim, RewardWeights.from_any(reward_weights), tuple(resolve_x0(x0)))
        setup.reference_samples(trajectory)  # fail at construction on a bad trajectory
        return setup

    def reference_samples(self, trajectory: Any) -> np.ndarray:
        """(n+1, 2, 5) samples of a reference over the episode (cached for 1, 2, 3 and files).

        The array is shared: do not modify it."""
        key = (trajectory, self.sim.T, self.sim.Ts) if isinstance(trajectory, (int, str)) else None
        if key is not None and key in _REF_CACHE:
            return _REF_CACHE[key]
        samples = make_reference(trajectory).sample(self.sim.T, self.sim.Ts)
        if key is not None:
            if len(_REF_CACHE) > 32:
                _REF_CACHE.clear()
            _REF_CACHE[key] = samples
        return samples

    def plant_array(self, run_seed: int) -> np.ndarray:
        """True plant of a run (mismatch drawn from the run seed, friction)."""
        return self.artefacts.true_plant_array(self.plant, run_seed)


_REF_CACHE: dict[Hashable, np.ndarray] = {}
