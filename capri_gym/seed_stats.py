"""Statistics over noise seeds of the per-lane metrics: what a study cell and
``capri simulate --seeds`` report.

Examples
--------
>>> from capri_gym.seed_stats import SEED_STATISTICS, seed_statistics
>>> m = {k: [1.0, 1.0] for k in SEED_STATISTICS}
>>> m.update(failed=[False, True], err2=[2.0, 9e9])
>>> s = seed_statistics(m)
>>> s["n_failed"], s["failed"], s["err2_mean"]
(1, True, 2.0)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["SEED_STATISTICS", "FAIL_FRACTION", "seed_statistics"]

SEED_STATISTICS = ("err1", "err2", "chattering1", "chattering2", "ic_rms1", "ic_rms2", "sat_frac2")
"""The metrics of :func:`capri_gym.metrics.compute_metrics` reported as means over seeds."""

FAIL_FRACTION = 0.5
"""A gain set fails on a set of seeds when at least this share of them failed (the rule of
``capri reproduce`` and of the studies)."""


def _values(m: Mapping[str, Sequence[Any]], k: str, keep: np.ndarray) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in m[k]], dtype=float)[keep]


def seed_statistics(m: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
    """Statistics over seeds of ``compute_metrics`` output (one lane per seed).

    The means are over the seeds that did not fail and have a finite value (``nan`` when
    none has), the err2 median over the seeds that did not fail; ``None`` entries (JSON's nan)
    count as ``nan``.

    Returns
    -------
    dict
        ``seeds``, ``n_failed``, ``failed`` (at least :data:`FAIL_FRACTION` of the seeds
        failed), ``<metric>_mean`` for :data:`SEED_STATISTICS` (each metric's units),
        ``err2_median``.
    """
    failed = np.asarray(m["failed"], dtype=bool)
    out: dict[str, Any] = {"seeds": int(failed.size), "n_failed": int(failed.sum()),
                           "failed": bool(failed.sum() >= FAIL_FRACTION * failed.size)}
    for k in SEED_STATISTICS:
        a = _values(m, k, ~failed)
        a = a[np.isfinite(a)]
        out[f"{k}_mean"] = float(a.mean()) if a.size else math.nan
    e2 = _values(m, "err2", ~failed)
    out["err2_median"] = float(np.median(e2)) if e2.size else math.nan
    return out
