"""Locating and loading the data files of ``configs/``.

The files live in the repository's top-level ``configs/`` folder; a wheel ships them as
``capri_gym/_configs``. Loading is strict: YAML through ``yaml.safe_load`` only, and callers
check keys against what they allow (unknown keys are errors, never silently ignored).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

__all__ = ["config_dir", "load_config", "check_keys"]


@lru_cache(maxsize=1)
def config_dir() -> Path:
    """Return the folder holding the package's configuration files.

    Returns
    -------
    pathlib.Path
        ``capri_gym/_configs`` in an installed wheel, else the repository's ``configs/``.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "_configs", here.parent / "configs"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"no configs folder found beside {here}")


def load_config(name_or_path: str | Path) -> dict[str, Any]:
    """Load a YAML config by bare name (``"plant"`` -> ``configs/plant.yaml``) or by path.

    Parameters
    ----------
    name_or_path
        A name of a file in :func:`config_dir` (without ``.yaml``) or a path to a YAML file.

    Returns
    -------
    dict
        The parsed mapping.
    """
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml", ".json"):
        path = config_dir() / f"{name_or_path}.yaml"
    if not path.is_file():
        available = sorted(p.stem for p in config_dir().glob("*.yaml"))
        raise FileNotFoundError(f"config {str(name_or_path)!r} not found; available: {available}")
    with path.open() as fh:
        data = yaml.safe_load(fh)
    if not isinstance(data, dict):
        raise ValueError(f"config {path} must hold a mapping, got {type(data).__name__}")
    return data


def check_keys(given: Mapping[str, Any] | Iterable[str], allowed: Iterable[str], what: str) -> None:
    """Raise ``ValueError`` naming every key of ``given`` that is not in ``allowed``."""
    allowed = list(allowed)
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {what} {unknown}; allowed: {sorted(allowed)}")
