"""What an agent sees: the env's observation scaled to order one, plus tracking-error features.

The raw observation (:data:`capri_gym.env.OBS_FIELDS`) mixes radians with reference
derivatives up to 1e5 rad/s^4; an MLP needs inputs of order one. :func:`agent_features`
divides every entry by a fixed scale (no running statistics: the same observation gives the
same features in training, evaluation and a saved model) and appends the measured tracking
errors, which a policy would otherwise have to learn to subtract, and the spring deflection.
Residual agents also see the wrapped controller's command. All functions take batches
(N, 18) and serve the single-env wrapper and the SB3 vector adapter alike.
"""

from __future__ import annotations

import numpy as np

from capri_gym.env.layout import NOBS, OBS_NAMES, OBS_REF, OBS_Y

__all__ = ["OBS_SCALE", "FEATURE_NAMES", "FEATURE_BOUND", "feature_names", "n_features",
           "agent_features"]

_REF_SCALES = (1.0, 10.0, 1e2, 1e3, 1e4)  # rad, rad/s, ... rad/s^4 (steady paper peaks 0.8 .. 5e3)
OBS_SCALE = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0, *_REF_SCALES, *_REF_SCALES, 1.0, 1.0])
"""Divisor of each raw observation entry (rad, rad/s, reference orders, 2.4 A)."""

_ERR_SCALE = np.array([0.1, 0.1, 1.0, 1.0, 0.1])  # rad, rad, rad/s, rad/s, rad
ERROR_FEATURES = ("e11m", "e12m", "e11m'", "e12m'", "defl")
"""Appended features: p11m - p11d, p12m - p12d (/0.1 rad), v11m - p11d', v12m - p12d'
(/1 rad/s), spring deflection p22m - p12m (/0.1 rad)."""
FEATURE_NAMES = (*OBS_NAMES, *ERROR_FEATURES)
BASE_FEATURES = ("u1_base", "u2_base")
"""Residual agents only: the controller's command at t_k clipped to [-1, 1] (2.4 A)."""
FEATURE_BOUND = 100.0
"""Features are clipped to +-FEATURE_BOUND (reached only by a diverging run)."""

assert OBS_SCALE.shape == (NOBS,)


def feature_names(residual: bool) -> tuple[str, ...]:
    """Names of the agent's features, in order."""
    return FEATURE_NAMES + (BASE_FEATURES if residual else ())


def n_features(residual: bool) -> int:
    """Length of the agent's feature vector."""
    return len(feature_names(residual))


def _feature_map() -> np.ndarray:
    """(NOBS, 23) matrix M with features = obs @ M: the scaled entries and the errors."""
    m = np.zeros((NOBS, len(FEATURE_NAMES)))
    m[np.arange(NOBS), np.arange(NOBS)] = 1.0 / OBS_SCALE
    pairs = ((OBS_Y, OBS_REF), (OBS_Y + 1, OBS_REF + 5), (OBS_Y + 3, OBS_REF + 1), (OBS_Y + 4, OBS_REF + 6),
             (OBS_Y + 2, OBS_Y + 1))  # (minuend, subtrahend) of each error feature
    for j, ((a, b), scale) in enumerate(zip(pairs, _ERR_SCALE)):
        m[a, NOBS + j] += 1.0 / scale
        m[b, NOBS + j] -= 1.0 / scale
    return m


_MAP = _feature_map()


def agent_features(obs: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """Features (N, F) float32 of raw observations ``obs`` (N, 18).

    Parameters
    ----------
    obs
        Raw env observations (float32, the documented layout).
    base
        (N, 2) commands of the wrapped controller (units of 2.4 A) for a residual agent
        (non-finite values, from a diverged state, become 0).
    """
    feats = np.asarray(obs, dtype=np.float64) @ _MAP
    if base is not None:
        b = np.minimum(np.maximum(base, -1.0), 1.0)
        feats = np.concatenate([feats, np.where(np.isnan(b), 0.0, b)], axis=1)
    return np.minimum(np.maximum(feats, -FEATURE_BOUND), FEATURE_BOUND).astype(np.float32)
