"""Python front end of the compiled core: validated inputs in, traces out.

:func:`run_batch` is the batched evaluator every experiment uses (N lanes, each with its
own true plant, belief, gains, artefact array and seed); :func:`open_loop` integrates the
plant alone for a torque sequence.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
from numba.typed import List

from capri_gym.artefacts.config import (
    AUTO_SUBSTEPS,
    STREAM_POT,
    STREAM_TACH,
    ArtefactConfig,
    auto_substeps,
    streams,
)
from capri_gym.artefacts.philox import check_noise
from capri_gym.controllers.laws import NO
from capri_gym.model.dynamics import NP, plant_array
from capri_gym.model.params import PlantParams
from capri_gym.sim import core

__all__ = ["SimConfig", "BatchResult", "run_batch", "open_loop", "auto_substeps"]



@dataclass(frozen=True)
class SimConfig:
    """Sampling, integration and divergence settings.

    Attributes
    ----------
    Ts
        Control period (s), 1 ms in the paper.
    substeps
        RK4 steps per control period, or ``None`` (default) for :func:`auto_substeps` of the
        artefact profile: 2 (0.5 ms), 6 with motor friction (its tanh is stiff), more where a
        computation delay needs a finer grid. Both agree with the spec's reference of 10
        substeps to better than 1e-6 rad in max |e12| over 20 s for every controller (measured
        by ``capri bench``); set 10 to run the reference itself.
    T
        Episode length (s).
    max_angle, max_speed
        Divergence bounds on |p11|, |p12|, |p22| (rad) and on the speeds (rad/s).
    """

    Ts: float = 1e-3
    substeps: int | None = None
    T: float = 20.0
    max_angle: float = 20.0
    max_speed: float = 500.0

    def __post_init__(self) -> None:
        for name in ("Ts", "T", "max_angle", "max_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SimConfig.{name} must be finite and > 0, got {v!r}")
        if self.substeps is not None and (
            isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer))
            or self.substeps < 1
        ):
            raise ValueError(
                f"SimConfig.substeps must be None (auto) or an integer >= 1, got {self.substeps!r}"
            )
        if abs(self.T / self.Ts - round(self.T / self.Ts)) > 1e-9:
            raise ValueError(f"SimConfig.T={self.T!r} must be a multiple of Ts={self.Ts!r}")

    def resolved(self, artefacts: ArtefactConfig) -> SimConfig:
        """This config with ``substeps`` fixed for ``artefacts`` (unchanged when already set)."""
        if self.substeps is not None:
            return self
        return dataclasses.replace(self, substeps=auto_substeps(artefacts, self.Ts))

    @property
    def n_steps(self) -> int:
        """Number of control periods; samples are k = 0 .. n_steps."""
        return int(round(self.T / self.Ts))

    @property
    def t(self) -> np.ndarray:
        """Sample times t_k = k Ts (s), shape (n_steps + 1,)."""
        return np.arange(self.n_steps + 1) * self.Ts


@dataclass
class BatchResult:
    """Traces and status of N lanes.

    Attributes
    ----------
    err
        (N, n+1, 3): e11, e12 on the true angles and e12m on the measured p12 (rad);
        ``None`` on the metrics-only path (``run_scenario(traces=False)``).
    cmd
        (N, n, 2): computed current commands Ic1, Ic2 before saturation (A); ``None`` there.
    full
        (N, n+1, 17) with columns ``core.FULL_COLS`` when recorded, else ``None``.
    status
        (N,) divergence codes (``core.REASONS``), 0 = completed.
    t_end
        (N,) time the lane stopped (s).
    """

    err: np.ndarray | None
    cmd: np.ndarray | None
    full: np.ndarray | None
    status: np.ndarray
    t_end: np.ndarray

    @property
    def diverged(self) -> np.ndarray:
        """(N,) bool."""
        return self.status != core.OK

    def reasons(self) -> list[str]:
        """Human-readable reason per lane ('' when completed)."""
        return [core.REASONS[int(s)] for s in self.status]


def _rows(values: np.ndarray | Sequence, n: int, width: int, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim == 1:
        a = np.broadcast_to(a, (n, a.shape[0]))
    if a.shape != (n, width):
        raise ValueError(f"{name} must have shape ({width},) or ({n}, {width}), got {a.shape}")
    if not np.all(np.isfinite(a)) and name != "artefact arrays":
        raise ValueError(f"{name} must be finite")
    return np.array(a, dtype=float, order="C")  # writable copy: one compiled signature


def _generators(seeds: np.ndarray, copy_of: np.ndarray | None = None) -> tuple[List, List]:
    """The pot and tach streams of each lane (one ``streams`` call per lane).

    With ``copy_of``, lane i whose ``copy_of[i] != i`` gets lane ``copy_of[i]``'s generator
    objects instead of its own: for a lane that never draws (it copies that lane's numbers).
    """
    pot: list[np.random.Generator] = []
    tach: list[np.random.Generator] = []
    for i, seed in enumerate(seeds.tolist()):
        j = i if copy_of is None else int(copy_of[i])
        if j == i:
            g = streams(int(seed))
            pot.append(g[STREAM_POT])
            tach.append(g[STREAM_TACH])
        else:
            pot.append(pot[j])
            tach.append(tach[j])
    return List(pot), List(tach)


def lane_arrays(gains: np.ndarray, options: np.ndarray, plants: np.ndarray, beliefs: np.ndarray,
                artefacts: np.ndarray, ref: np.ndarray, x0: np.ndarray,
                seeds: Sequence[int] | np.ndarray, sim: SimConfig, caller: str) -> tuple:
    """The validated per-lane arrays of a batch (arguments as :func:`run_batch`).

    Returns
    -------
    tuple
        (seeds (N,) int64, ref (n+1, 2, 5), G (N, G), o (NO,), P (N, NP), Pb (N, NP),
        A (N, NA), X0 (N, 6)), each a C-contiguous writable float64 copy (seeds int64).
    """
    if sim.substeps is None:
        raise ValueError(f"{caller} needs SimConfig.substeps set: use sim.resolved(artefacts)")
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    n = seeds.shape[0]
    n_steps = sim.n_steps
    ref = np.require(ref, dtype=float, requirements=["C", "W"])
    if ref.shape != (n_steps + 1, 2, 5):
        raise ValueError(f"ref must have shape ({n_steps + 1}, 2, 5) for T={sim.T}, got {ref.shape}")
    gains = np.asarray(gains, dtype=float)
    G = _rows(gains, n, gains.shape[-1], "gains")
    o = np.ascontiguousarray(options, dtype=float)
    if o.shape != (NO,):
        raise ValueError(f"options must have shape ({NO},), got {o.shape}")
    P = _rows(plants, n, NP, "plant arrays")
    Pb = _rows(beliefs, n, NP, "belief arrays")
    A = _rows(artefacts, n, artefacts.shape[-1], "artefact arrays")
    X0 = _rows(x0, n, 6, "x0")
    return seeds, ref, G, o, P, Pb, A, X0


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _run_chunks(kernel: Callable[..., None], n: int, args: tuple, granule: int = 1,
                per_thread: int = 8) -> None:
    """Run ``kernel(lo, hi, *args)`` over lanes 0 .. n-1 on ``numba.get_num_threads()`` threads.

    The kernels release the GIL, so the threads run on separate cores. Lanes go out in
    chunks of about 1/``per_thread`` of a thread's share, which balances lanes that stop
    early; chunk bounds are multiples of ``granule`` (the lane-vector kernels run whole tiles).
    """
    units = n // granule
    threads = min(numba.get_num_threads(), units)
    if threads <= 1:
        kernel(0, n, *args)
        return
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="capri-lanes")
    size = max(1, units // (per_thread * threads)) * granule
    jobs = [_POOLS[threads].submit(kernel, lo, min(lo + size, n), *args) for lo in range(0, n, size)]
    for job in jobs:
        job.result()


def run_batch(
    cid: int,
    gains: np.ndarray,
    options: np.ndarray,
    plants: np.ndarray,
    beliefs: np.ndarray,
    artefacts: np.ndarray,
    ref: np.ndarray,
    x0: np.ndarray,
    seeds: Sequence[int] | np.ndarray,
    sim: SimConfig = SimConfig(),
    record_full: bool = False,
    noise: str = "pcg64",
) -> BatchResult:
    """Run N closed-loop lanes through the compiled core in one call.

    Parameters
    ----------
    cid
        Controller id (:attr:`capri_gym.controllers.Controller.cid`, from the registry).
    gains
        (N, G) or (G,) gain vectors in link-side SI.
    options
        (NO,) controller options (``laws.O_*``).
    plants, beliefs
        (N, NP) or (NP,) true and belief plant arrays (:func:`capri_gym.model.plant_array`).
    artefacts
        (N, NA) or (NA,) artefact arrays (:meth:`ArtefactConfig.to_array`).
    ref
        (n+1, 2, 5) reference samples (``Reference.sample(sim.T, sim.Ts)``).
    x0
        (N, 6) or (6,) initial states.
    seeds
        (N,) non-negative run seeds (noise streams of section 4).
    sim
        Sampling and integration settings.
    record_full
        Also return the full trace (states, measurements, torques, V).
    noise
        The pot and tach noise: ``"pcg64"`` (default; each seed's PCG64 streams, section 4 of
        capri-artefacts.md) or ``"philox"`` (counter-based, :mod:`capri_gym.artefacts.philox`:
        another random sequence, the same statistics).
    """
    check_noise(noise)
    seeds, ref, G, o, P, Pb, A, X0 = lane_arrays(gains, options, plants, beliefs, artefacts, ref, x0,
                                                 seeds, sim, "run_batch")
    n, n_steps = seeds.shape[0], sim.n_steps
    err = np.empty((n, n_steps + 1, 3))
    cmd = np.empty((n, n_steps, 2))
    full = np.empty((n, n_steps + 1, core.NFULL)) if record_full else np.empty((1, 1, core.NFULL))
    status = np.zeros(n, dtype=np.int64)
    t_end = np.zeros(n)
    philox = noise == "philox"
    gens = _generators(seeds[:1]) if philox else _generators(seeds)  # philox: one, unused
    args = (P, Pb, G, o, A, ref, X0, *gens, philox, seeds.astype(np.uint64), n_steps,
            int(sim.substeps), float(sim.Ts),
            float(sim.max_angle), float(sim.max_speed), err, cmd, full, bool(record_full),
            status, t_end)
    _run_chunks(core.lanes_kernel(cid), n, args)
    return BatchResult(err, cmd, full if record_full else None, status, t_end)


def open_loop(
    params: PlantParams,
    x0: np.ndarray,
    taus: np.ndarray,
    Ts: float = 1e-3,
    substeps: int = AUTO_SUBSTEPS,
) -> np.ndarray:
    """Integrate the plant alone under held torques.

    Parameters
    ----------
    params
        Plant parameters.
    x0
        (6,) initial state.
    taus
        (n, 2) link-side torques (N m), taus[k] held on [k Ts, (k+1) Ts).
    Ts, substeps
        Hold period (s) and RK4 steps per period.

    Returns
    -------
    numpy.ndarray
        (n+1, 6) states at t_k.
    """
    x0 = np.asarray(x0, dtype=float)
    taus = np.ascontiguousarray(taus, dtype=float)
    if x0.shape != (6,):
        raise ValueError(f"x0 must have shape (6,), got {x0.shape}")
    if taus.ndim != 2 or taus.shape[1] != 2:
        raise ValueError(f"taus must have shape (n, 2), got {taus.shape}")
    SimConfig(Ts=Ts, substeps=substeps, T=Ts)
    out = np.empty((taus.shape[0] + 1, 6))
    core._open_loop(plant_array(params), x0, taus, int(substeps), float(Ts), out)
    return out



