"""Named artefact profiles from ``configs/artefacts.yaml``, and overrides.

A profile is a mapping stage -> parameters (``{}`` = enabled at the defaults, ``null`` = off)
plus the scalars ``saturation``, ``current_unit_a`` and ``delay_s``; ``base`` inherits
another profile. :func:`get_profile` resolves a name, a YAML/JSON file, a mapping or an
``ArtefactConfig`` and applies overrides ``{"stage.param": value}``; :func:`parse_overrides`
turns command-line strings ``stage.param=value`` into such a mapping (values through
``yaml.safe_load``, never ``eval``), and :func:`add_artefact_arguments` /
:func:`artefacts_from_args` give a command ``--artefacts`` and ``--artefact-set`` (the
commands of ``capri`` and ``tune`` take ``--artefacts`` alone today).

Override rules: naming a parameter of a stage switches the stage on (unless the same
overrides set ``stage.enabled``); ``stage=null`` (or ``false``) switches it off,
``stage=true`` (or ``{}``) on. Stage names may be abbreviated ``enc``, ``pot``, ``vel``,
``tach``. Two-valued friction parameters accept one value for both chains.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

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

__all__ = [
    "get_profile", "profile_names", "parse_overrides", "add_artefact_arguments",
    "artefacts_from_args", "STAGES",
]

STAGES: dict[str, type] = {
    "encoders": Encoders, "potentiometer": Potentiometer, "velocity": VelocityEstimator,
    "tachometers": Tachometers, "dac": DAC, "friction": Friction, "mismatch": Mismatch,
}
"""Stage name -> its frozen dataclass."""
_ALIASES = {"enc": "encoders", "pot": "potentiometer", "vel": "velocity", "tach": "tachometers"}
_SCALARS = ("saturation", "current_unit_a", "delay_s")
_FILE_SUFFIXES = (".yaml", ".yml", ".json")


@lru_cache(maxsize=1)
def _profiles() -> dict[str, Any]:
    return load_config("artefacts")["profiles"]


def profile_names() -> list[str]:
    """Names of the profiles in ``configs/artefacts.yaml``."""
    return sorted(_profiles())


def _stage_name(name: str) -> str:
    name = _ALIASES.get(name, name)
    if name not in STAGES and name not in _SCALARS:
        allowed = sorted(STAGES) + list(_SCALARS) + sorted(_ALIASES)
        raise ValueError(f"unknown artefact stage or setting {name!r}; allowed: {allowed}")
    return name


def _number(value: Any) -> Any:
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _coerce(cls: type, key: str, value: Any) -> Any:
    """Numeric strings of numeric fields become floats (YAML leaves '1e-3' a string); one
    number given for a two-valued field applies to both chains."""
    default = {f.name: f for f in dataclasses.fields(cls)}[key].default
    if isinstance(value, (list, tuple)):
        return tuple(_number(v) for v in value)
    if not isinstance(default, (str, bool)):
        value = _number(value)
    if isinstance(default, tuple) and isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value,) * len(default)
    return value


def _stage(cls: type, spec: Mapping[str, Any], where: str) -> Any:
    names = [f.name for f in dataclasses.fields(cls)]
    check_keys(spec, names, f"parameter(s) of {where}")
    kwargs = {key: _coerce(cls, key, value) for key, value in spec.items()}
    if "enabled" in names:
        kwargs.setdefault("enabled", True)
    return cls(**kwargs)


def _load_named(name: str, seen: tuple[str, ...]) -> Mapping[str, Any]:
    path = Path(name)
    if path.suffix.lower() in _FILE_SUFFIXES:
        if not path.is_file():
            raise ValueError(f"artefact profile file {name!r} not found")
        return load_config(path)
    profiles = _profiles()
    if name not in profiles:
        raise ValueError(
            f"unknown artefact profile {name!r}; allowed: {profile_names()} or a .yaml/.json file"
        )
    return profiles[name] or {}


def _resolve(spec: Mapping[str, Any], seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """Flatten ``base`` inheritance of a profile mapping (stage mappings merged by key)."""
    spec = dict(spec)
    base = spec.pop("base", None)
    if base is None:
        merged: dict[str, Any] = {}
    elif base in seen:
        raise ValueError(f"artefact profile {base!r} inherits itself via {seen}")
    else:
        merged = _resolve(_load_named(str(base), seen), seen + (str(base),))
    for key, value in spec.items():
        key = _stage_name(key)
        if key in STAGES and isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _config_spec(cfg: ArtefactConfig) -> dict[str, Any]:
    """An ``ArtefactConfig`` as a profile mapping (every field explicit)."""
    spec: dict[str, Any] = {key: getattr(cfg, key) for key in _SCALARS}
    for key in STAGES:
        stage = getattr(cfg, key)
        spec[key] = None if stage is None else dataclasses.asdict(stage)
    return spec


def _switch(value: Any, current: Any) -> Any:
    """A whole-stage override: off (None/False), on (True: current parameters) or a mapping."""
    if value is None or value is False or value == "off":
        return None
    current = dict(current) if isinstance(current, Mapping) else {}
    if value is True or value == "on":
        return {**current, "enabled": True} if "enabled" in current else current
    if isinstance(value, Mapping):
        return {**current, **value}
    raise ValueError(f"a whole-stage override must be null/false, true or a mapping, got {value!r}")


def _apply_overrides(spec: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    spec = dict(spec)
    explicit = {k.partition(".")[0] for k in overrides if k.endswith(".enabled")}
    for key, value in overrides.items():
        stage, _, param = key.partition(".")
        stage = _stage_name(stage)
        if not param:
            spec[stage] = _switch(value, spec.get(stage)) if stage in STAGES else value
            continue
        if stage not in STAGES:
            raise ValueError(f"{stage!r} has no parameters (in override {key!r})")
        fields = [f.name for f in dataclasses.fields(STAGES[stage])]
        current = spec.get(stage)
        current = dict(current) if isinstance(current, Mapping) else {}
        if param == "enabled" and "enabled" not in fields:  # friction, mismatch: on/off only
            spec[stage] = current if value else None
            continue
        check_keys([param], fields, f"parameter of artefact stage {stage!r} (override {key!r})")
        current[param] = value
        if "enabled" in fields and param != "enabled" and key.partition(".")[0] not in explicit:
            current["enabled"] = True
        spec[stage] = current
    return spec


def _build(name: str, spec: Mapping[str, Any]) -> ArtefactConfig:
    check_keys(spec, list(STAGES) + list(_SCALARS), f"entries of artefact profile {name!r}")
    kwargs: dict[str, Any] = {"name": name}
    for key, value in spec.items():
        if key in STAGES:
            if value is not None and value is not False:
                kwargs[key] = _stage(STAGES[key], value, f"{name}.{key}")
        elif key == "saturation":
            kwargs[key] = None if value in (None, "none", False) else tuple(float(v) for v in value)
        else:
            kwargs[key] = float(value)
    return ArtefactConfig(**kwargs)


def _label(base: str, overrides: Mapping[str, Any]) -> str:
    if not overrides:
        return base
    return f"{base}[{','.join(f'{k}={v!r}' for k, v in overrides.items())}]"


def get_profile(
    profile: str | Path | Mapping[str, Any] | ArtefactConfig = "paper",
    overrides: Mapping[str, Any] | None = None,
) -> ArtefactConfig:
    """Resolve an artefact profile and apply overrides.

    Parameters
    ----------
    profile
        A profile name of ``configs/artefacts.yaml`` (``ideal`` = case (a), ``paper`` = (c),
        ``realistic`` = (d), one stage alone: ``enc``, ``pot``, ``vel``, ``potvel``, ``tach``,
        ``tach_sat``, ``dac``, ``delay05``, ``delay1``, ``friction``, ``mismatch``, and the
        variants ``all_noburst``, ``all_nosat``, ``all_mm_fr``, ``all_nosat_mm_fr``); a path to
        a YAML/JSON file holding one profile mapping (``base`` may name a built-in profile);
        such a mapping; or an ``ArtefactConfig``.
    overrides
        ``{"stage.param": value}`` (e.g. ``{"potentiometer.sigma": 0.5e-3}``; this switches
        the stage on), ``{"stage": None}`` to switch a stage off, ``{"stage": True}`` on, or a
        top-level setting (``saturation`` in N m per joint or ``None``, ``current_unit_a``,
        ``delay_s``).

    Returns
    -------
    ArtefactConfig
        Named after the profile, with the overrides appended in brackets.
    """
    overrides = dict(overrides or {})
    if isinstance(profile, ArtefactConfig):
        if not overrides:
            return profile
        name, spec = profile.name, _config_spec(profile)
    elif isinstance(profile, (str, Path)):
        name = str(profile)
        spec = _resolve({"base": name})
    elif isinstance(profile, Mapping):
        name, spec = "custom", _resolve(profile)
    else:
        raise TypeError(f"profile must be a name, a file, a mapping or an ArtefactConfig, got {profile!r}")
    return _build(_label(name, overrides), _apply_overrides(spec, overrides))


def parse_overrides(items: Iterable[str] | None) -> dict[str, Any]:
    """Parse ``["stage.param=value", ...]`` into ``{"stage.param": value}``.

    Values are read with ``yaml.safe_load`` (``false``, ``null``, ``[0.9, 1.1, 1, 1]``,
    ``.inf``); numeric strings that YAML leaves as text (``1e-3``) are converted when the
    profile is built.

    Raises
    ------
    ValueError
        On an item without ``=`` or with an empty key.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"artefact override {item!r} must look like stage.param=value")
        try:
            out[key] = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as exc:
            raise ValueError(f"artefact override {item!r}: value is not valid YAML ({exc})") from None
    return out


def add_artefact_arguments(parser: argparse.ArgumentParser, default: str = "paper") -> None:
    """Add ``--artefacts NAME|FILE`` and repeatable ``--artefact-set stage.param=value``."""
    parser.add_argument(
        "--artefacts", default=default, metavar="PROFILE",
        help=f"artefact profile name or YAML file (default {default}; names: {', '.join(profile_names())})",
    )
    parser.add_argument(
        "--artefact-set", action="append", default=[], metavar="STAGE.PARAM=VALUE",
        help="override one artefact parameter, e.g. tachometers.clip=false (repeatable)",
    )


def artefacts_from_args(args: argparse.Namespace) -> ArtefactConfig:
    """The profile selected by :func:`add_artefact_arguments` options."""
    return get_profile(args.artefacts, parse_overrides(args.artefact_set))

