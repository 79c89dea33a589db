"""Intervals on tuned numbers: a bootstrap over noise seeds and tuner restarts.

A cell's re-tuned err2 is one draw of a random process: the restart that won (the best tuning
objective among R independent searches) evaluated on S noise seeds. Its interval is that of
what another user running the same R restarts would report: each bootstrap replicate draws R
restarts with replacement, keeps the one with the best tuning objective among them, draws S
seeds with replacement and takes the cell's statistic (the mean err2 over the seeds that did
not fail; +inf when at least half of them failed). The frozen gains have one "restart" and
their interval is over the seeds alone; a deterministic profile (one seed) with one restart
has a zero-width interval. Percentile intervals (``inverted_cdf``, so +inf stays +inf),
seeded: a report recomputes to the same digits.

Examples
--------
>>> import numpy as np
>>> lo, hi = selection_interval(np.array([[1.0, 2.0, 3.0, 4.0]]), np.array([0.0]))
>>> 1.0 <= lo <= 2.5 <= hi <= 4.0
True
>>> selection_interval(np.array([[5.0]]), np.array([0.0]))
(5.0, 5.0)
>>> ratio_interval(np.array([[2.0, 2.0]]), np.array([0.0]), np.array([4.0, 4.0]))
(0.5, 0.5)
"""

from __future__ import annotations

import math

import numpy as np

from capri_gym.seed_stats import FAIL_FRACTION

__all__ = ["selection_interval", "ratio_interval", "seed_mean", "LEVEL", "N_BOOT"]

LEVEL = 0.95
"""Coverage of every interval."""
N_BOOT = 10_000
"""Bootstrap replicates. Measured on a 4-seed cell (err2 33.8-36.0) over 50 resampling seeds:
at 2000 replicates the interval's ends moved by up to 5 % and 12 % of its width, at 10 000 by
none (about 1 ms per interval)."""


def selection_interval(values: np.ndarray, tuning: np.ndarray, level: float = LEVEL,
                       n_boot: int = N_BOOT, seed: int = 0) -> tuple[float, float]:
    """The interval of the winning restart's mean over seeds (see the module docstring).

    Parameters
    ----------
    values
        (R, S) the metric of each restart on each evaluation seed; ``nan`` for a failed seed.
    tuning
        (R,) each restart's tuning objective (lower wins).
    level, n_boot, seed
        Coverage, replicates and the resampling's seed.

    Returns
    -------
    (low, high)
        ``inf`` where the replicates fail (half of the drawn seeds failed).
    """
    stat, _ = _replicates(values, tuning, None, n_boot, seed)
    return _ends(stat, level)


def ratio_interval(values: np.ndarray, tuning: np.ndarray, reference: np.ndarray, level: float = LEVEL,
                   n_boot: int = N_BOOT, seed: int = 0) -> tuple[float, float]:
    """The interval of (winning restart's statistic) / (reference's statistic), the two paired
    on the same noise seeds: each replicate draws the restarts as :func:`selection_interval`
    and one set of seed indices for both.

    Parameters
    ----------
    values, tuning
        As in :func:`selection_interval`.
    reference
        (S,) the reference gains' metric on the same S seeds (``nan`` where a seed failed).

    Returns
    -------
    (low, high)
        ``inf`` where the tuned replicates fail; ``nan`` where the reference's do.
    """
    stat, ref = _replicates(values, tuning, np.asarray(reference, dtype=float).reshape(-1), n_boot, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.isfinite(ref), stat / ref, math.nan)
    if np.isnan(ratio).any():
        return math.nan, math.nan
    return _ends(ratio, level)


def _replicates(values: np.ndarray, tuning: np.ndarray, reference: np.ndarray | None, n_boot: int,
                seed: int) -> tuple[np.ndarray, np.ndarray | None]:
    values = np.atleast_2d(np.asarray(values, dtype=float))
    tuning = np.asarray(tuning, dtype=float).reshape(-1)
    R, S = values.shape
    if tuning.shape != (R,):
        raise ValueError(f"tuning has {tuning.size} values for {R} restarts")
    if reference is not None and reference.shape != (S,):
        raise ValueError(f"reference has {reference.size} seeds, values {S}")
    rng = np.random.default_rng(seed)
    picks = rng.integers(R, size=(n_boot, R))
    chosen = picks[np.arange(n_boot), np.argmin(tuning[picks], axis=1)]
    idx = rng.integers(S, size=(n_boot, S))
    stat = seed_mean(values[chosen[:, None], idx])
    return stat, None if reference is None else seed_mean(reference[idx])


def seed_mean(draws: np.ndarray) -> np.ndarray:
    """Per row, the mean over the seeds that did not fail (``nan`` entries), ``+inf`` when at
    least :data:`capri_gym.seed_stats.FAIL_FRACTION` of them failed: a cell's statistic.

    Parameters
    ----------
    draws
        (..., S) a metric per seed (err2 in 1e-4 rad^2 s, or any per-seed value).
    """
    draws = np.asarray(draws, dtype=float)
    S = draws.shape[-1]
    finite = np.isfinite(draws)
    n_ok = finite.sum(axis=-1)
    sums = np.where(finite, draws, 0.0).sum(axis=-1)
    return np.where(S - n_ok >= FAIL_FRACTION * S, math.inf, sums / np.maximum(n_ok, 1))


def _ends(stat: np.ndarray, level: float) -> tuple[float, float]:
    q = (1.0 - level) / 2.0
    lo, hi = np.quantile(stat, [q, 1.0 - q], method="inverted_cdf")
    return float(lo), float(hi)
