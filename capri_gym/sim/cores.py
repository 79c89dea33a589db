"""The one entry point of the compiled cores: N lanes of a closed loop, on the core asked for.

``core="scalar"`` runs :func:`capri_gym.sim.batch.run_batch` (the episode loop per lane, the
default of every command); ``"exact"`` and ``"fast"`` run the lane-vector core
:func:`capri_gym.sim.tiles.run_tiles` in that trig mode (``exact``: the scalar core's bits;
``fast``: the vector trig, within 1 ulp per sin/cos). Why there are two episode loops, and the
tests that they agree, is told in :mod:`capri_gym.sim.tiles`.

Example
-------
>>> from capri_gym.sim.cores import CORES
>>> CORES
('scalar', 'exact', 'fast')
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from capri_gym.sim.batch import BatchResult, SimConfig, run_batch
from capri_gym.sim.tiles import CORES, run_tiles

__all__ = ["CORES", "run_lanes"]


def run_lanes(
    cid: int,
    gains: np.ndarray,
    options: np.ndarray,
    plants: np.ndarray,
    beliefs: np.ndarray,
    artefacts: np.ndarray,
    ref: np.ndarray,
    x0: np.ndarray,
    seeds: Sequence[int] | np.ndarray,
    sim: SimConfig | None = None,
    record_full: bool = False,
    core: str = "scalar",
    noise: str = "pcg64",
) -> BatchResult:
    """Run N closed-loop lanes on ``core`` (one of :data:`CORES`); the arguments and the result
    are :func:`capri_gym.sim.batch.run_batch`'s (``sim`` None: ``SimConfig()``), ``noise`` is
    ``"pcg64"`` or ``"philox"``."""
    sim = SimConfig() if sim is None else sim
    args = (cid, gains, options, plants, beliefs, artefacts, ref, x0, seeds, sim, record_full)
    if core == "scalar":
        return run_batch(*args, noise=noise)
    if core not in CORES:
        raise ValueError(f"core must be one of {CORES}, got {core!r}")
    return run_tiles(*args, trig=core, noise=noise)
