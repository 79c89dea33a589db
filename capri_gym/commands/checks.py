"""Checks of the command line's outputs, made before any work starts.

A command that writes files checks its output places first, so a mistake costs a one-line
error (exit code 2) instead of a traceback after minutes of computing. The checks write for
real (a probe file, removed at once): permission bits do not tell root, read-only mounts or
network folders apart.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from capri_gym.cli import UsageError

__all__ = ["writable_dir", "writable_file", "episode_length", "MAX_TRACE_SECONDS", "GAINS_FILE_HELP"]

GAINS_FILE_HELP = ('{"controller": "sli", "gains": {"lam1": 50, ...}} (every gain by name, table units, '
                   'or a list in the order of configs/controllers.yaml), e.g. a tune run\'s best.json')
"""The gains-file format, for the ``--help`` of every command that reads one."""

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
