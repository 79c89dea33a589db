"""Aggregation of per-scenario objectives: mean, max (worst case) and CVaR.

A trial of a transfer study is scored on several scenarios (training trajectories, family
members, plant draws, noise seeds). Each scenario's objective is first divided by the
paper gains' objective on that same scenario (:func:`normalise`), so that a trajectory whose
errors are ten times larger does not dominate the sum, then the values are aggregated
(:func:`aggregate`):

``mean``
    The average over the scenarios.
``max``
    The worst scenario (``worst`` is accepted as its synonym).
``cvar``
    Conditional value at risk at level ``alpha``: the mean of the worst ``ceil(alpha K)`` of
    the K values (``alpha = 1`` is the mean, ``alpha -> 0`` the max).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["AGGREGATIONS", "aggregate", "normalise", "check_aggregation"]

AGGREGATIONS = ("mean", "max", "cvar")
"""The aggregations over scenarios (``worst`` is read as ``max``)."""


def check_aggregation(how: str, alpha: float, what: str = "aggregation") -> str:
    """Return the canonical name of ``how`` or raise ``ValueError`` naming what is allowed."""
    name = "max" if how == "worst" else how
    if name not in AGGREGATIONS:
        raise ValueError(f"{what}={how!r} is not allowed; allowed: mean, max (or worst), cvar")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha <= 1:
        raise ValueError(f"{what} alpha={alpha!r} is not allowed: must be in (0, 1]")
    return name


def aggregate(values: ArrayLike, how: str = "mean", alpha: float = 0.25, axis: int = -1) -> np.ndarray:
    """Aggregate ``values`` over ``axis`` by mean, max or CVaR.

    Parameters
    ----------
    values
        Finite values, e.g. (N, K) normalised objectives of N trials on K scenarios.
    how
        ``"mean"``, ``"max"`` (``"worst"``) or ``"cvar"``.
    alpha
        CVaR level in (0, 1]: the mean of the worst ``ceil(alpha K)`` values.
    axis
        The axis of the scenarios.

    Returns
    -------
    numpy.ndarray
        ``values`` with ``axis`` removed.
    """
    how = check_aggregation(how, alpha)
    v = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    if v.shape[-1] == 0:
        raise ValueError("aggregate needs at least one value per trial")
    if how == "mean":
        return v.mean(axis=-1)
    if how == "max":
        return v.max(axis=-1)
    k = max(1, math.ceil(alpha * v.shape[-1] - 1e-12))
    return np.sort(v, axis=-1)[..., -k:].mean(axis=-1)


def normalise(values: ArrayLike, reference: ArrayLike) -> np.ndarray:
    """``values / reference`` per scenario (last axis), refusing a reference that is not > 0.

    Parameters
    ----------
    values
        (..., K) objectives on K scenarios.
    reference
        (K,) the paper gains' objective on each scenario (the same seeds and draws).
    """
    ref = np.asarray(reference, dtype=float)
    if not np.all(np.isfinite(ref) & (ref > 0)):
        raise ValueError(f"normalising objectives {ref.tolist()} must be finite and > 0")
    return np.asarray(values, dtype=float) / ref
