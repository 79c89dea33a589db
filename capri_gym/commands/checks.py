"""Checks of the command line's outputs, made before any work starts.

A command that writes files checks its output places first, so a mistake costs a one-line
error (exit code 2) instead of a traceback after minutes of computing. The checks write for
real (a probe file, removed at once): permission bits do not tell root, read-only mounts or
network folders apart.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from capri_gym.cli import UsageError

__all__ = ["writable_dir", "writable_file", "episode_length", "MAX_TRACE_SECONDS", "GAINS_FILE_HELP",
           "SET_HELP", "scenario_sets", "set_flags"]

GAINS_FILE_HELP = ('{"controller": "sli", "gains": {"lam1": 50, ...}} (every gain by name, table units, '
                   'or a list in the order of configs/controllers.yaml), e.g. a tune run\'s best.json')
"""The gains-file format, for the ``--help`` of every command that reads one."""

SET_HELP = ("a Scenario field by dotted name, e.g. plant.k=50 (N m/rad), artefacts.tachometers.clip=false, "
            "sim.Ts=0.0005, belief.J22=0.02; repeatable; `capri info --fields` lists the names. The "
            "controller believes the plant as set unless belief.* is set, as in a study cell")
"""The ``--help`` of every command's ``--set DOTTED=VALUE``."""

MAX_TRACE_SECONDS = 3600.0
"""Longest episode (s) the commands accept: one lane of 1 ms samples with its full traces
takes ~0.9 GB per hour of simulated time (``capri simulate`` keeps every sample in memory)."""


def _probe(folder: Path, flag: str, value: str) -> None:
    """Write a probe file in ``folder``, or in its nearest existing ancestor when it does not
    exist yet (creating nothing: the command creates its folders when it writes)."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{flag} {value!r}: {str(existing)!r} is a file; allowed: a directory path")
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".capri-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"{flag} {value!r}: cannot write in {str(existing)!r} "
                         f"({exc.strerror or exc}); allowed: a writable directory") from None


def writable_dir(value: str | os.PathLike[str], flag: str) -> Path:
    """The directory ``value`` of option ``flag``, checked writable (or creatable) now.

    Raises
    ------
    UsageError
        ``value`` is a file, lies under a file, or cannot be written to.
    """
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {str(value)!r} is a file; allowed: a directory (created if missing)")
    _probe(path, flag, str(value))
    return path


def writable_file(value: str | os.PathLike[str], flag: str, suffix: str | None = None) -> Path:
    """The output file ``value`` of option ``flag``, its folder checked writable (or creatable).

    Raises
    ------
    UsageError
        A wrong suffix, ``value`` is a directory, or its folder cannot be written to.
    """
    path = Path(value)
    if suffix is not None and path.suffix.lower() != suffix:
        raise UsageError(f"{flag} {str(value)!r}: expected a {suffix} file name")
    if path.is_dir():
        raise UsageError(f"{flag} {str(value)!r} is a directory; allowed: a {suffix or ''} file name")
    _probe(path.parent if str(path.parent) else Path("."), flag, str(value))
    return path


def episode_length(T: float, flag: str = "--T") -> float:
    """``T`` (s) if it is finite, > 0 and at most :data:`MAX_TRACE_SECONDS`.

    Raises
    ------
    UsageError
        Naming the value and the allowed range.
    """
    if not (T == T and 0 < T <= MAX_TRACE_SECONDS):
        raise UsageError(f"{flag} {T!r}: allowed 0 < T <= {MAX_TRACE_SECONDS:g} s (every sample of "
                         f"the run is kept in memory, ~0.9 GB per simulated hour and lane)")
    return float(T)


def _value(text: str) -> Any:
    """A ``--set`` value: JSON first (numbers as Python reads them, ``1e-05`` included; lists,
    true/false/null), else YAML (``false``, ``[7.5, 7.5]``, ``none``), else the string."""
    try:
        value = json.loads(text)
    except ValueError:
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
    return tuple(value) if isinstance(value, list) else value


def scenario_sets(items: Sequence[str] | None, flag: str = "--set",
                  reserved: Mapping[str, str] | None = None) -> dict[str, Any]:
    """``["plant.k=50", ...]`` -> ``{"plant.k": 50}``, validated by :meth:`Scenario.replace`.

    Parameters
    ----------
    items
        ``DOTTED=VALUE`` strings (``None``: none given).
    flag
        The option's name, for the error messages.
    reserved
        Field -> the option that sets it instead (``{"trajectory": "--traj"}``).

    Raises
    ------
    UsageError
        A malformed item, a reserved or unknown field, or a value the Scenario rejects, each
        named with what is allowed.
    """
    from capri_gym.scenario import Scenario

    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"{flag} {item!r}: expected DOTTED=VALUE, e.g. {flag} plant.k=50")
        if reserved and key in reserved:
            raise UsageError(f"{flag} {item!r}: {key} is set by {reserved[key]} on this command")
        out[key] = _value(text.strip())
    try:
        Scenario().replace(**out)
    except ValueError as exc:
        raise UsageError(f"{flag}: {exc}") from None
    return out


def set_flags(overrides: Mapping[str, Any]) -> list[str]:
    """The argument list (``["--set", "plant.k=50", ...]``) that gives ``overrides`` back
    through :func:`scenario_sets`; floats in Python's shortest round-trip form, so the bits are
    kept. ``shlex.join`` makes it a command line."""
    out = []
    for key, value in overrides.items():
        text = value if isinstance(value, str) and _value(value) == value else \
            json.dumps(list(value) if isinstance(value, tuple) else value)
        out += ["--set", f"{key}={text}"]
    return out
