"""Statistics of seed sets, by rliable: interquartile means, stratified-bootstrap intervals,
performance profiles (Agarwal et al. 2021, the field's convention for few training seeds).

Inputs are (runs, episodes) matrices: one row per training seed, one column per episode (the
strata of the bootstrap); a deterministic policy is one row. rliable and its arch dependency
load on first use (the ``rl`` extra).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

__all__ = ["N_BOOT", "TAUS", "SCORE_FLOOR", "log_matrix", "log_scores", "iqm_interval", "iqm_summary",
           "profile"]

N_BOOT = 10_000
"""Bootstrap replicates of every interval (rliable's stratified bootstrap)."""
TAUS = np.logspace(-3, np.log10(2e4), 61)
"""Thresholds of the performance profiles (1e-4 rad^2 s)."""
SCORE_FLOOR = 1e-12
"""Scores are floored here before their log10 (1e-4 rad^2 s; no episode scores below it)."""


def log_matrix(scores: Any) -> np.ndarray:
    """log10 of episode scores (any nesting of numbers), floored at :data:`SCORE_FLOOR`."""
    return np.log10(np.maximum(np.asarray(scores, dtype=float), SCORE_FLOOR))


def log_scores(runs: Sequence[Sequence[Mapping[str, Any]]]) -> np.ndarray:
    """(training seeds, episodes) matrix of log10 episode ``score``s (the episodes in one order).

    Raises
    ------
    ValueError
        The seeds' episode lists differ in length or order (different protocols).
    """
    keys = [[(str(e["traj"]), e["seed"]) for e in seed_runs] for seed_runs in runs]
    if any(k != keys[0] for k in keys):
        raise ValueError("every seed must have the same episodes (trajectory, seed) in the same order")
    return log_matrix([[e["score"] for e in seed_runs] for seed_runs in runs])


@contextmanager
def _global_seed(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator for rliable's bootstrap (arch draws from it and ignores
    the random_state rliable passes), and restore its state after: the same matrix always gets
    the same interval."""
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def iqm_interval(matrix: np.ndarray, reps: int = N_BOOT, seed: int = 0) -> tuple[float, float, float]:
    """rliable's IQM of a (runs, episodes) matrix and its 95 % stratified-bootstrap interval.

    With one run (a deterministic controller) the interval is the point: the bootstrap
    resamples runs within each episode, and there is nothing to resample.

    Returns
    -------
    (iqm, lo, hi)
        In the matrix's units (log10 scores: back-transform with ``10 **``).
    """
    from rliable import library as rly
    from rliable import metrics

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x)])

    with warnings.catch_warnings(), _global_seed(seed):  # arch 7 ignores rliable's random_state
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates({"x": np.asarray(matrix, dtype=float)}, aggregate, reps=reps)
    return float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])


def iqm_summary(matrix: np.ndarray) -> dict[str, Any]:
    """A seed set's columns from its (seeds, episodes) matrix of log10 scores, back-transformed:
    ``seeds``, ``iqm`` with its 95 % interval ``iqm_lo``, ``iqm_hi`` (:func:`iqm_interval`),
    and ``seed_scores``, each seed's geometric mean (1e-4 rad^2 s)."""
    iqm, lo, hi = iqm_interval(matrix)
    return {"seeds": int(matrix.shape[0]), "iqm": 10 ** iqm, "iqm_lo": 10 ** lo, "iqm_hi": 10 ** hi,
            "seed_scores": [float(10 ** m) for m in matrix.mean(axis=1)]}


def profile(matrix: np.ndarray, taus: np.ndarray = TAUS, reps: int = 2000,
            seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Performance profile of a (runs, episodes) matrix of log10 scores: the fraction of
    (run, episode) pairs with score <= tau for each ``tau``, and its (2, len(taus)) 95 % band
    (rliable's stratified bootstrap; a single run's band is its curve)."""
    from rliable import library as rly

    neg = {"x": -np.asarray(matrix, dtype=float)}
    with warnings.catch_warnings(), _global_seed(seed):
        warnings.simplefilter("ignore", FutureWarning)
        curves, bands = rly.create_performance_profile(neg, -np.log10(taus) - 1e-12, reps=reps)
    return np.asarray(curves["x"]), np.asarray(bands["x"])
