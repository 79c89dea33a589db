"""Provenance records for every result file: what ran, with what, where.

``provenance()`` returns a JSON-serialisable dict with the package version, the git commit
(and whether the work tree was dirty), the versions of the numerical libraries, the host,
the time, the command line, and whatever the caller adds (config, gains, seeds).
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
import sys
from collections.abc import Mapping
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["provenance", "git_commit", "library_versions", "to_jsonable", "write_json"]

_LIBS = ("numpy", "scipy", "numba", "gymnasium", "optuna", "cvxpy", "cmaes", "matplotlib")


@lru_cache(maxsize=1)
def git_commit() -> dict[str, Any]:
    """The commit of the checkout the package runs from (``None`` outside git)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        return {"commit": commit, "dirty": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def library_versions() -> dict[str, str | None]:
    """Installed versions of the numerical libraries (``None`` where one is missing)."""
    out: dict[str, str | None] = {}
    for lib in _LIBS:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = None
    return out


def provenance(**extra: Any) -> dict[str, Any]:
    """A provenance record; ``extra`` (config, gains, seeds, ...) is merged in.

    Returns
    -------
    dict
        Keys ``package``, ``version``, ``git``, ``versions``, ``python``, ``host``,
        ``time_utc``, ``argv`` and those of ``extra``.
    """
    from capri_gym import __version__

    record = {
        "package": "capri-gym",
        "version": __version__,
        "git": git_commit(),
        "versions": library_versions(),
        "python": sys.version.split()[0],
        "host": platform.node(),
        "time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "argv": list(sys.argv),
    }
    record.update(to_jsonable(extra))
    return record


def to_jsonable(obj: Any) -> Any:
    """Convert numpy values, dataclasses, tuples and paths to plain JSON types (nan -> None)."""
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON (numpy-safe), creating parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")
    return path
