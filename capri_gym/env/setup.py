"""The resolved, validated settings of a Capri env: a Scenario plus the env's own options.

:meth:`EnvSetup.create` is the one declaration of the env's keyword arguments: the single
and the vector env pass theirs to it (and take their signature from it), so both accept the
same arguments with the same defaults and errors.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig
from capri_gym.env.layout import RewardWeights
from capri_gym.env.task import TaskOptions
from capri_gym.model import PlantParams
from capri_gym.scenario import Scenario

__all__ = ["EnvSetup", "env_signature"]

_SCENARIO_KEYS = {
    "trajectory": "trajectory", "artefacts": "artefacts", "plant": "plant", "belief": "belief",
    "episode_length": "sim.T", "control_period": "sim.Ts", "substeps": "sim.substeps",
    "max_angle": "sim.max_angle", "max_speed": "sim.max_speed", "x0": "x0",
}
"""Env argument -> the Scenario field it sets."""


@dataclass(frozen=True)
class EnvSetup(Scenario):
    """Everything an env depends on: the (resolved) :class:`Scenario` plus the env's options.

    Attributes
    ----------
    weights
        Reward weights.
    render_mode, render_fps
        Rendering (``None``, ``"rgb_array"``, ``"human"``; frames per second of human mode).
    record_traces
        Keep the error and command traces for the end-of-episode metrics.
    task
        Reward cap, action repeat and observation scaling (:class:`capri_gym.env.task.TaskOptions`).
    x0_spread
        Uniform offsets of the initial angles and speeds per reset (rad, rad/s), or ``None``.
    (inherited)
        ``plant``, ``belief``, ``artefacts``, ``sim``, ``trajectory``, ``x0``, ``window``.
    """

    weights: RewardWeights = field(default_factory=RewardWeights)
    render_mode: str | None = None
    render_fps: int = 50
    record_traces: bool = True
    task: TaskOptions = field(default_factory=TaskOptions)
    x0_spread: tuple[float, float] | None = None

    @classmethod
    def create(
        cls,
        scenario: Scenario | None = None,
        trajectory: Any = None,
        artefacts: str | ArtefactConfig | Mapping[str, Any] | None = None,
        artefact_overrides: Mapping[str, Any] | None = None,
        plant: PlantParams | str | None = None,
        belief: PlantParams | str | None = None,
        episode_length: float | None = None,
        control_period: float | None = None,
        substeps: int | None = None,
        max_angle: float | None = None,
        max_speed: float | None = None,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        x0: Any = None,
        render_mode: str | None = None,
        render_fps: int = 50,
        record_traces: bool = True,
        cost_cap: float | None = None,
        action_repeat: int = 1,
        obs_scaling: str | None = None,
        x0_spread: tuple[float, float] | None = None,
        scenario_overrides: Mapping[str, Any] | None = None,
    ) -> EnvSetup:
        """Validate the env's keyword arguments (see :class:`capri_gym.env.CapriArmEnv`).

        ``scenario`` (default ``Scenario()``: trajectory 1, the paper profile, 20 s of 1 ms
        periods) is the base; every other scenario argument that is given replaces its
        field (``artefact_overrides``: ``{"stage.param": value}``); ``scenario_overrides``
        (``{"plant.k": 50, ...}``, any dotted name of :meth:`Scenario.fields`) come last.
        """
        given = {"trajectory": trajectory, "artefacts": artefacts, "plant": plant, "belief": belief,
                 "episode_length": episode_length, "control_period": control_period,
                 "substeps": substeps, "max_angle": max_angle, "max_speed": max_speed, "x0": x0}
        changes = {_SCENARIO_KEYS[k]: v for k, v in given.items() if v is not None}
        changes.update({f"artefacts.{k}": v for k, v in (artefact_overrides or {}).items()})
        changes.update(dict(scenario_overrides or {}))
        base = (scenario if scenario is not None else Scenario()).replace(**changes).resolved()
        if isinstance(render_fps, bool) or not isinstance(render_fps, int) or render_fps < 1:
            raise ValueError(f"render_fps must be a positive integer, got {render_fps!r}")
        values = {name: getattr(base, name) for name in Scenario.__dataclass_fields__}
        return cls(**values, weights=RewardWeights.from_any(reward_weights), render_mode=render_mode,
                   render_fps=render_fps, record_traces=bool(record_traces),
                   task=TaskOptions(cost_cap, action_repeat, obs_scaling), x0_spread=_spread(x0_spread))

    @property
    def scenario(self) -> Scenario:
        """The scenario part, as a plain :class:`Scenario`."""
        return Scenario(**{name: getattr(self, name) for name in Scenario.__dataclass_fields__})


def _spread(spread: Any) -> tuple[float, float] | None:
    """``None`` or two finite values >= 0 (rad, rad/s)."""
    if spread is None:
        return None
    a = np.asarray(spread, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"x0_spread must be None or (angle rad, speed rad/s) >= 0, got {spread!r}")
    return float(a[0]), float(a[1])


def env_signature(init: Callable[..., None], *leading: str) -> inspect.Signature:
    """``init``'s signature: ``self``, the ``leading`` parameters, then :meth:`EnvSetup.create`'s."""
    own = inspect.signature(init).parameters
    params = [own["self"], *(own[name] for name in leading)]
    params += [p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
               for p in inspect.signature(EnvSetup.create).parameters.values()]
    return inspect.Signature(params)
