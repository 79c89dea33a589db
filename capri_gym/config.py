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

__all__ = ["config_dir", "load_config", "load_data_file", "check_keys"]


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
    data = load_data_file(path)
    if not isinstance(data, dict):
        raise ValueError(f"config {path} must hold a mapping, got {type(data).__name__}")
    return data


def load_data_file(path: str | Path) -> Any:
    """Parse a YAML or JSON file (JSON is read as YAML) with ``yaml.safe_load``.

    Raises
    ------
    ValueError
        The file cannot be read (missing, a directory, no permission, not UTF-8 text) or is
        not valid YAML/JSON; the one-line message names the file and the place of the error.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"file {str(path)!r} is not UTF-8 text; allowed: a YAML or JSON file") from None
    except OSError as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        kind = "JSON" if path.suffix.lower() == ".json" else "YAML"
        raise ValueError(f"file {str(path)!r} is not valid {kind}{where}: {problem}") from None


def check_keys(given: Mapping[str, Any] | Iterable[str], allowed: Iterable[str], what: str) -> None:
    """Raise ``ValueError`` naming every key of ``given`` that is not in ``allowed``."""
    allowed = list(allowed)
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {what} {unknown}; allowed: {sorted(allowed)}")
