"""What an agent sees: the env's observation scaled to order one, plus tracking-error features.

The raw observation (:data:`capri_gym.env.OBS_FIELDS`) mixes radians with reference
derivatives up to 1e5 rad/s^4; an MLP needs inputs of order one. The env's own
``obs_scaling="fixed"`` (:func:`capri_gym.env.task.scale_observation`) divides every entry by
a fixed scale (no running statistics: the same observation gives the same features in
training, evaluation and a saved model) and appends the measured tracking errors, which a
policy would otherwise have to learn to subtract, and the spring deflection. Agents on an
unscaled env get the same features from :func:`agent_features`; residual agents also see the
wrapped controller's command. All functions take batches (N, 18) and serve the single-env
wrapper and the SB3 vector adapter alike.
"""

from __future__ import annotations

import numpy as np

from capri_gym.env.task import ERROR_FEATURES, OBS_SCALE, SCALED_BOUND, SCALED_NAMES, scale_observation

__all__ = ["OBS_SCALE", "FEATURE_NAMES", "FEATURE_BOUND", "ERROR_FEATURES", "feature_names", "n_features",
           "agent_features"]

FEATURE_NAMES = SCALED_NAMES
BASE_FEATURES = ("u1_base", "u2_base")
"""Residual agents only: the controller's command at t_k clipped to [-1, 1] (2.4 A)."""
FEATURE_BOUND = SCALED_BOUND
"""Features are clipped to +-FEATURE_BOUND (reached only by a diverging run)."""


def feature_names(residual: bool) -> tuple[str, ...]:
    """Names of the agent's features, in order."""
    return FEATURE_NAMES + (BASE_FEATURES if residual else ())


def n_features(residual: bool) -> int:
    """Length of the agent's feature vector."""
    return len(feature_names(residual))


def agent_features(obs: np.ndarray, base: np.ndarray | None = None, scaled: bool = False) -> np.ndarray:
    """Features (N, F) float32 of observations ``obs``.

    Parameters
    ----------
    obs
        Raw env observations (N, 18) (float32, the documented layout), or, with ``scaled``,
        the (N, 23) observations of an env with ``obs_scaling="fixed"``.
    base
        (N, 2) commands of the wrapped controller (units of 2.4 A) for a residual agent
        (non-finite values, from a diverged state, become 0).
    scaled
        ``obs`` is already scaled.
    """
    feats = np.asarray(obs, dtype=np.float32) if scaled else scale_observation(obs)
    if base is not None:
        b = np.minimum(np.maximum(base, -1.0), 1.0)
        feats = np.concatenate([feats, np.where(np.isnan(b), 0.0, b).astype(np.float32)], axis=1)
    return feats
