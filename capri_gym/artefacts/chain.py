"""The sensor and actuator chains alone, on given signals (for studies and stage tests).

:func:`measure_sequence` runs steps 2-5 of section 3 (encoders, potentiometer, p12'
estimate, tachometers) over a sequence of true states with a run's seeded noise, exactly as
the simulation core measures inside the loop; :func:`actuate_sequence` runs step 7 (current
limit, DAC) on a sequence of commands.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from capri_gym.artefacts.config import ArtefactConfig, noise_blocks, streams
from capri_gym.artefacts.stages import NS, _actuate, _measure, _reset_state
from capri_gym.model.params import PlantParams

__all__ = ["measure_sequence", "actuate_sequence"]


@njit(cache=True, nogil=True)
def _measure_many(A, X, XI, Ts, out):
    S = np.empty(NS)
    _reset_state(S)
    for k in range(X.shape[0]):
        x = (X[k, 0], X[k, 1], X[k, 2], X[k, 3], X[k, 4], X[k, 5])
        xi = XI[k]
        y = _measure(A, S, x, xi[0], xi[1], xi[2], xi[3], xi[4], xi[5], xi[6], Ts)
        for j in range(6):
            out[k, j] = y[j]


@njit(cache=True, nogil=True)
def _actuate_many(A, U, out):
    for k in range(U.shape[0]):
        out[k, 0], out[k, 1] = _actuate(A, U[k, 0], U[k, 1])


def measure_sequence(
    config: ArtefactConfig,
    states: np.ndarray,
    seed: int = 0,
    params: PlantParams | None = None,
    Ts: float = 1e-3,
) -> np.ndarray:
    """Measured vectors y_k of true states x_k sampled every ``Ts`` from rest of the stages.

    Parameters
    ----------
    config
        The artefact profile.
    states
        (n, 6) true states [p11, p12, p22, p11', p12', p22'] (rad, rad/s) at t_k = k Ts.
    seed
        Run seed (section-4 pot and tach streams).
    params
        Plant parameters (reduction ratio, torque constant); default plant if ``None``.
    Ts
        Sample period (s).

    Returns
    -------
    numpy.ndarray
        (n, 6) [p11m, p12m, p22m, v11m, v12m, v22m].
    """
    params = PlantParams.default() if params is None else params
    X = np.ascontiguousarray(states, dtype=float)
    if X.ndim != 2 or X.shape[1] != 6:
        raise ValueError(f"states must have shape (n, 6), got {X.shape}")
    gp, gt, _ = streams(seed)
    XI = noise_blocks(config.random_stages, gp, gt, X.shape[0])
    out = np.empty_like(X)
    _measure_many(config.to_array(params, Ts), X, XI, float(Ts), out)
    return out


def actuate_sequence(config: ArtefactConfig, commands: np.ndarray,
                     params: PlantParams | None = None) -> np.ndarray:
    """Applied link-side torques (N m) of commands (n, 2) in units of ``current_unit_a``."""
    params = PlantParams.default() if params is None else params
    U = np.ascontiguousarray(commands, dtype=float)
    if U.ndim != 2 or U.shape[1] != 2:
        raise ValueError(f"commands must have shape (n, 2), got {U.shape}")
    out = np.empty_like(U)
    _actuate_many(config.to_array(params), U, out)
    return out
