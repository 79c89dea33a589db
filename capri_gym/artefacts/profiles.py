"""Named artefact profiles from ``configs/artefacts.yaml`` and overrides.

A profile is a mapping stage -> parameters (``{}`` = enabled at the defaults); ``base``
inherits another profile. :func:`get_profile` resolves a name, a path or an
``ArtefactConfig`` and applies overrides given as ``{"stage.param": value}``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from functools import lru_cache
from typing import Any

from capri_gym.artefacts.config import (
    DAC,
    ArtefactConfig,
    Encoders,
    Mismatch,
    Potentiometer,
    Tachometers,
    VelocityEstimator,
)
from capri_gym.config import check_keys, load_config
from capri_gym.model.dynamics import Friction

__all__ = ["get_profile", "profile_names"]

_STAGES = {
    "encoders": Encoders, "potentiometer": Potentiometer, "velocity": VelocityEstimator,
    "tachometers": Tachometers, "dac": DAC, "friction": Friction, "mismatch": Mismatch,
}
_SCALARS = ("saturation", "current_unit_a", "delay_s")


@lru_cache(maxsize=1)
def _profiles() -> dict[str, Any]:
    return load_config("artefacts")["profiles"]


def profile_names() -> list[str]:
    """Names of the profiles in ``configs/artefacts.yaml``."""
    return sorted(_profiles())


def _stage(cls: type, spec: Mapping[str, Any] | None, where: str) -> Any:
    spec = dict(spec or {})
    names = [f.name for f in dataclasses.fields(cls)]
    check_keys(spec, names, f"parameter(s) of {where}")
    if "enabled" in names:
        spec.setdefault("enabled", True)
    for key, value in spec.items():
        if isinstance(value, list):
            spec[key] = tuple(value)
    return cls(**spec)


def _resolve(name: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    profiles = _profiles()
    if name not in profiles:
        raise ValueError(f"unknown artefact profile {name!r}; allowed: {profile_names()}")
    if name in seen:
        raise ValueError(f"artefact profile {name!r} inherits itself via {seen}")
    spec = dict(profiles[name] or {})
    base = spec.pop("base", None)
    merged = _resolve(base, seen + (name,)) if base else {}
    for key, value in spec.items():
        if key in _STAGES and isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _build(name: str, spec: Mapping[str, Any]) -> ArtefactConfig:
    check_keys(spec, list(_STAGES) + list(_SCALARS), f"entries of artefact profile {name!r}")
    kwargs: dict[str, Any] = {"name": name}
    for key, value in spec.items():
        if key in _STAGES:
            if value is not None and value is not False:
                kwargs[key] = _stage(_STAGES[key], value, f"{name}.{key}")
        elif key == "saturation":
            kwargs[key] = None if value in (None, "none") else tuple(float(v) for v in value)
        else:
            kwargs[key] = float(value)
    return ArtefactConfig(**kwargs)


def get_profile(
    profile: str | ArtefactConfig = "paper", overrides: Mapping[str, Any] | None = None
) -> ArtefactConfig:
    """Resolve an artefact profile.

    Parameters
    ----------
    profile
        A profile name of ``configs/artefacts.yaml`` (``ideal``, ``paper``, ...) or a config.
    overrides
        ``{"stage.param": value}`` (e.g. ``{"potentiometer.sigma": 0.5e-3}``), ``{"stage":
        None}`` to switch a stage off, or a top-level key (``saturation``, ``delay_s``).

    Returns
    -------
    ArtefactConfig
    """
    if isinstance(profile, ArtefactConfig):
        if not overrides:
            return profile
        raise ValueError("overrides apply to profile names; use dataclasses.replace on a config")
    if not isinstance(profile, str):
        raise TypeError(f"profile must be a name or an ArtefactConfig, got {profile!r}")
    spec = _resolve(profile)
    for key, value in (overrides or {}).items():
        stage, _, param = key.partition(".")
        if param:
            if stage not in _STAGES:
                raise ValueError(f"unknown artefact stage {stage!r} in {key!r}; allowed: {sorted(_STAGES)}")
            current = spec.get(stage)
            spec[stage] = {**(current if isinstance(current, Mapping) else {}), param: value}
        else:
            spec[stage] = value
    label = profile if not overrides else f"{profile}+overrides"
    return _build(label, spec)
