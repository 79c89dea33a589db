"""The lane-vector core: the one control period run across a tile of lanes as SIMD code.

:func:`run_tiles` runs the same closed loop as :func:`capri_gym.sim.batch.run_batch`, with the
same period (:func:`capri_gym.sim.kernels.period_pure`), but lane-major instead of
period-major: per thread a tile of ``TILE`` lanes, and for each control period one loop over
the tile's lanes whose body is the whole period written as straight-line code. LLVM's loop
vectoriser turns that loop into vector code (4 lanes per AVX2 instruction, 8 per AVX-512
instruction where the host has it and LLVM picks zmm); branches on lane data are selects, a
lane that diverged is parked (computed, not stored) and a tile stops when all its lanes have.

Why a second episode loop beside the scalar one (:func:`capri_gym.sim.core.lanes_kernel`):
the scalar loop runs one lane from reset to its end, period after period, and stops the lane
at its own divergence; the vectoriser needs the opposite order, every lane of a tile inside
one period, in lock-step, with the lanes' state in structure-of-arrays blocks and divergence
as a select. Both loops call the same period and the same stages, so they differ only in
order and storage: ``tests/test_capri_gym/sim/test_tiles.py`` checks that the exact tiles
give the scalar core's bits (traces, status, end step) on every profile, with diverging
lanes, and that a lane equals lane k of any batch; ``tests/test_regression_digests.py`` pins
both. The env steps the scalar core's period one call at a time
(``tests/test_capri_gym/env/test_env.py``: the same bits as the batched lanes).
:func:`capri_gym.sim.cores.run_lanes` picks the core.

Layouts (structure of arrays, the lane index last):

- the read-only block: true plants and beliefs ``(NP, N)``, gains ``(G, N)``, initial states
  ``(6, N)``; the artefact array, options and reference are the same for every lane of a call;
- the read-write block of a tile, ``W (NW + CHUNK NTR, TILE)``: state, measurement, stage
  memory, whether the lane runs, its status code and end step; and its trace block
  ``(CHUNK, NTR, TILE)``, copied out to the traces after each chunk;
- the noise of a tile, ``(CHUNK, NXI, TILE)``: ``CHUNK`` periods drawn at a time with the
  PCG64 noise routine (:func:`capri_gym.sim.kernels.draw_noise`) from each lane's PCG64 streams. Lanes
  of one tile that share a seed draw once and share the numbers (the tuner's common random
  numbers: the same bits as drawing per lane). With ``noise="philox"`` the block is computed
  instead, one vector loop over the tile's lanes per period (:mod:`capri_gym.artefacts.philox`);
- traces: the trace block is time-major (what the vector loop writes, contiguous across the
  tile's lanes); after each chunk each lane's rows go straight into the result, lane-major as
  :class:`capri_gym.sim.batch.BatchResult` holds them (errors ``(N, n+1, 3)``, commands
  ``(N, n, 2)``, full trace ``(N, n+1, NFULL)`` when asked), at the lane's place in the call.
  There is no second copy of the traces and no transpose. A lane that shares its tile's seed
  also shares its generator objects: only the lanes that draw get new ones.

Compile-time constants of a kernel (:class:`TileSpec`): the controller, its number of gains,
the RK4 substeps and the delayed substeps, the on/off flags of every artefact stage, motor
friction, the trig mode, whether the full trace is kept and whether the noise is drawn. Their
values are closure variables, so each combination is its own kernel, cached on disk.

Trig modes: ``exact`` uses LLVM's ``llvm.sincos`` (the C library's ``sincos`` per lane, the
arithmetic around it vector code): bit-identical to the scalar core. ``fast`` uses the vector
polynomial of :func:`capri_gym.model.trig.cos_sin_poly` (within 1 ulp of libm) and the
tachometer burst's exp by :func:`capri_gym.model.trig.exp_poly`: the whole period is vector
code with no call in it. Both are checked on the compiled kernels
(``tests/test_capri_gym/sim/test_tiles.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from capri_gym._jit import INLINE
from capri_gym._tuples import col_tuple, named_from, picker, plane_tuple, put_col, put_plane
from capri_gym.artefacts.philox import check_noise, philox_noise
from capri_gym.artefacts.stages import (
    A_DELAY,
    A_FLAGS,
    A_IUNIT,
    A_POT_ON,
    A_TACH_ON,
    NA,
    NS,
    NXI,
    S_START,
    FastLaneArtefacts,
    LaneArtefacts,
    draw_noise,
    measure_stage,
)
from capri_gym.controllers.dispatch import cacheable
from capri_gym.model.dynamics import NP, P_FRIC, FastLanePlant, LanePlant
from capri_gym.sim.batch import BatchResult, SimConfig, _generators, _run_chunks, lane_arrays
from capri_gym.sim.core import NFULL, NONFINITE_COMMAND, OK
from capri_gym.sim.kernels import period_pure

__all__ = ["TILE", "CHUNK", "TRIG_MODES", "CORES", "TileSpec", "tile_kernel", "run_tiles"]

TILE = 16
"""Lanes per tile (a multiple of 8): the lane loop's trip count, a compile-time constant."""
CHUNK = 64
"""Periods of noise drawn per tile at a time."""
TRIG_MODES = ("exact", "fast")
CORES = ("scalar",) + TRIG_MODES
"""The compiled cores of :meth:`capri_gym.scenario.LaneInputs.run`: ``run_batch``, then the
lane-vector core in each trig mode."""
UTILE = np.uint64(TILE)

# rows of the read-write block W of a tile
W_X = 0
W_Y = W_X + 6
W_S = W_Y + 6
W_LIVE = W_S + NS
W_CODE = W_LIVE + 1
W_KEND = W_LIVE + 2
NW = W_LIVE + 3

pick6 = picker(6)
"""a if c else b for states and measurements (6-tuples)."""
pick_state = picker(NS)
"""a if c else b for the stage memory (``NS``-tuples)."""

_FLAG_FIELDS = A_FLAGS
"""The artefact fields that switch a stage on or off: compile-time constants of a kernel
(declared with the stages, :data:`capri_gym.artefacts.stages.A_FLAGS`)."""
assert NP == 12  # the plants' loads below are written out: the plant layout is not a stage's


# ---- the kernel -----------------------------------------------------------------------------
@dataclass(frozen=True)
class TileSpec:
    """The compile-time constants of one lane-vector kernel.

    Attributes
    ----------
    cid
        Controller id (:mod:`capri_gym.controllers.registry`).
    n_gains
        Length of its gain vector.
    substeps, n_delay
        RK4 steps per control period and the substeps that still use the previous torque.
    flags
        Values of the artefact on/off fields ``_FLAG_FIELDS`` (0.0 or 1.0).
    friction
        Whether the true plant has motor friction (``P_FRIC``).
    trig
        ``"exact"`` (libm sincos, bit-identical to the scalar core) or ``"fast"``.
    record_full
        Whether the kernel writes the full trace.
    draws
        Whether the kernel draws its noise (always, but for the period profile's row without
        the draws, ``capri_gym.bench.period_profile``: the noise block then stays zero).
    noise
        ``"pcg64"`` (each lane's PCG64 streams, drawn in scalar code) or ``"philox"`` (the
        counter-based blocks of :mod:`capri_gym.artefacts.philox`, computed in a vector loop).
    """

    cid: int
    n_gains: int
    substeps: int
    n_delay: int
    flags: tuple[float, ...]
    friction: bool
    trig: str = "exact"
    record_full: bool = False
    draws: bool = True
    noise: str = "pcg64"

    def __post_init__(self) -> None:
        check_noise(self.noise)
        if self.trig not in TRIG_MODES:
            raise ValueError(f"trig mode must be one of {TRIG_MODES}, got {self.trig!r}")
        if len(self.flags) != len(_FLAG_FIELDS):
            raise ValueError(f"flags must have {len(_FLAG_FIELDS)} values, got {self.flags!r}")


@njit(cache=True, nogil=True)
def _draw_tile(gens_pot, gens_tach, src, t0, pot_on, tach_on, XD, XT, cnt):
    """The next ``cnt`` noise rows of every lane of the tile at t0 into ``XT[:cnt, :, j]``.

    A lane with ``src[t0 + j] == j`` draws from its own streams; another lane copies the rows of
    tile lane ``src[t0 + j]`` (same seed, so the same numbers).
    """
    for j in range(TILE):
        i = t0 + j
        sj = src[i]
        if sj == j:
            draw_noise(pot_on, tach_on, gens_pot[i], gens_tach[i], XD, 0, cnt)
            for r in range(cnt):
                for c in range(NXI):
                    XT[r, c, j] = XD[r, c]
        else:
            for r in range(cnt):
                for c in range(NXI):
                    XT[r, c, j] = XT[r, c, sj]


@njit(**INLINE)
def _philox_tile(seeds, base, row0, cnt, pot_on, tach_on, XT):
    """Rows row0 .. row0+cnt-1 of every tile lane's Philox noise into ``XT[:cnt, :, j]``: one
    vector loop over the lanes per row (each number computed from (seed, row), no draws)."""
    for kk in range(cnt):
        row = np.uint64(row0 + kk)
        for j in range(UTILE):
            put_plane(XT, kk, j, philox_noise(seeds[base + j], row, pot_on, tach_on))


@njit(cache=True, nogil=True)
def _blank(err, cmd, full, record_full, out, t0, k_from, n_steps):
    """NaN into the trace rows k_from .. n_steps-1 of the tile at t0 (its lanes all stopped)."""
    for j in range(TILE):
        d = out[t0 + j]
        if d < 0:
            continue
        for k in range(k_from, n_steps):
            err[d, k, 0], err[d, k, 1], err[d, k, 2] = math.nan, math.nan, math.nan
            cmd[d, k, 0], cmd[d, k, 1] = math.nan, math.nan
            if record_full:
                for c in range(NFULL):
                    full[d, k, c] = math.nan


@njit(cache=True, nogil=True)
def _copy_out(TB, t0, k0, cnt, record_full, out, err, cmd, full):
    """The trace rows ``TB[:cnt]`` of periods k0 .. k0+cnt-1 of the tile at t0 into the result's
    rows ``out[t0 + j]`` (the vector loop writes only into tile-local blocks; a padding lane has
    ``out`` -1 and is not copied)."""
    for j in range(TILE):
        d = out[t0 + j]
        if d < 0:
            continue
        for kk in range(cnt):
            k = k0 + kk
            err[d, k, 0], err[d, k, 1], err[d, k, 2] = TB[kk, 0, j], TB[kk, 1, j], TB[kk, 2, j]
            cmd[d, k, 0], cmd[d, k, 1] = TB[kk, 3, j], TB[kk, 4, j]
            if record_full:
                for c in range(NFULL):
                    full[d, k, c] = TB[kk, 5 + c, j]


def _make_tile_kernel(spec: TileSpec) -> Callable[..., None]:
    """The compiled kernel of ``spec`` (every field a closure constant)."""
    CID, NG, SUB, DELAY = spec.cid, spec.n_gains, spec.substeps, spec.n_delay
    FLAGS = tuple(float(f) for f in spec.flags)
    flag = dict(zip(_FLAG_FIELDS, FLAGS))
    POT_ON, TACH_ON = flag[A_POT_ON], flag[A_TACH_ON]
    FRIC = 1.0 if spec.friction else 0.0
    FULL = bool(spec.record_full)
    DRAWS = bool(spec.draws)
    PHILOX = spec.noise == "philox"
    POT, TACH = POT_ON != 0.0, TACH_ON != 0.0
    Plant = FastLanePlant if spec.trig == "fast" else LanePlant
    Arts = FastLaneArtefacts if spec.trig == "fast" else LaneArtefacts
    NAN = math.nan
    NAN6 = (NAN, NAN, NAN, NAN, NAN, NAN)
    NTR = 5 + (NFULL if FULL else 0)

    @njit(cache=cacheable(CID), nogil=True, error_model="numpy", boundscheck=False)
    def run_tiles(lo, hi, P, Pb, G, o, Aa, ref, X0, gens_pot, gens_tach, src, seeds, n_steps, Ts,
                  max_angle, max_speed, out, err, cmd, full, status, kend):
        A = named_from(Arts, Aa, NA, A_FLAGS, FLAGS)  # the on/off fields as constants
        iunit = A[A_IUNIT]
        pot_on, tach_on = POT_ON != 0.0, TACH_ON != 0.0
        W = np.empty((NW, TILE))
        TB = np.empty((CHUNK, NTR, TILE))
        XT = np.zeros((CHUNK, NXI, TILE))
        XD = np.zeros((CHUNK, NXI))
        for t0 in range(lo, hi, TILE):
            base = np.uint64(t0)
            one = np.int64(1)  # the reset row: a runtime count, or the helper compiles twice
            if PHILOX:
                _philox_tile(seeds, base, np.int64(0), one, POT, TACH, XT)
            elif DRAWS:
                _draw_tile(gens_pot, gens_tach, src, t0, pot_on, tach_on, XD, XT, one)
            for j in range(TILE):
                i = t0 + j
                x = (X0[0, i], X0[1, i], X0[2, i], X0[3, i], X0[4, i], X0[5, i])
                y, s = measure_stage(A, S_START, x, plane_tuple(XT, 0, j, NXI), Ts)
                put_col(W, W_X, j, x)
                put_col(W, W_Y, j, y)
                put_col(W, W_S, j, s)
                W[W_LIVE, j], W[W_CODE, j], W[W_KEND, j] = 1.0, 0.0, float(n_steps)
            k_next = n_steps
            for k0 in range(0, n_steps, CHUNK):
                cnt = min(CHUNK, n_steps - k0)
                if PHILOX:
                    _philox_tile(seeds, base, k0 + 1, cnt, POT, TACH, XT)
                elif DRAWS:
                    _draw_tile(gens_pot, gens_tach, src, t0, pot_on, tach_on, XD, XT, cnt)
                for kk in range(cnt):
                    k = k0 + kk
                    rk = ref[k]
                    r00, r10 = rk[0, 0], rk[1, 0]
                    Tk = TB[kk]
                    for j in range(UTILE):  # the vector loop: unsigned indices, no wraparound
                        i = base + j
                        x = col_tuple(W, W_X, j, 6)
                        y = col_tuple(W, W_Y, j, 6)
                        s = col_tuple(W, W_S, j, NS)
                        live = W[W_LIVE, j] != 0.0
                        Pj = Plant(P[0, i], P[1, i], P[2, i], P[3, i], P[4, i], FRIC, P[6, i],
                                   P[7, i], P[8, i], P[9, i], P[10, i], P[11, i])
                        Pbj = Plant(Pb[0, i], Pb[1, i], Pb[2, i], Pb[3, i], Pb[4, i], Pb[5, i],
                                    Pb[6, i], Pb[7, i], Pb[8, i], Pb[9, i], Pb[10, i], Pb[11, i])
                        g = col_tuple(G, 0, i, NG)
                        xi = plane_tuple(XT, kk, j, NXI)
                        code, xn, yn, sn, c1, c2, tau1, tau2, ta1, ta2, V = period_pure(
                            CID, g, o, Pbj, Pj, A, s, x, y, rk, 0.0, 0.0, xi, SUB, DELAY, Ts,
                            max_angle, max_speed)
                        ran = live & (code != NONFINITE_COMMAND)
                        Tk[0, j] = x[0] - r00 if ran else NAN
                        Tk[1, j] = x[1] - r10 if ran else NAN
                        Tk[2, j] = y[1] - r10 if ran else NAN
                        Tk[3, j] = c1 * iunit if ran else NAN
                        Tk[4, j] = c2 * iunit if ran else NAN
                        if FULL:
                            put_col(Tk, 5, j, pick6(ran, x, NAN6))
                            put_col(Tk, 11, j, pick6(ran, y, NAN6))
                            Tk[17, j] = tau1 if ran else NAN
                            Tk[18, j] = tau2 if ran else NAN
                            Tk[19, j] = ta1 if ran else NAN
                            Tk[20, j] = ta2 if ran else NAN
                            Tk[21, j] = V if ran else NAN
                        stop = live & (code != OK)
                        put_col(W, W_X, j, pick6(live, xn, x))
                        put_col(W, W_Y, j, pick6(live, yn, y))
                        put_col(W, W_S, j, pick_state(live, sn, s))
                        W[W_LIVE, j] = 0.0 if stop else W[W_LIVE, j]
                        W[W_CODE, j] = float(code) if stop else W[W_CODE, j]
                        end = float(k) if code == NONFINITE_COMMAND else float(k + 1)
                        W[W_KEND, j] = end if stop else W[W_KEND, j]
                _copy_out(TB, t0, k0, cnt, FULL, out, err, cmd, full)
                running = 0
                for j in range(TILE):
                    running += W[W_LIVE, j] != 0.0
                if running == 0:
                    k_next = k0 + cnt
                    break
            _blank(err, cmd, full, FULL, out, t0, k_next, n_steps)
            rn = ref[n_steps]
            for j in range(TILE):
                d = out[t0 + j]
                if d < 0:
                    continue
                live = W[W_LIVE, j] != 0.0
                err[d, n_steps, 0] = W[W_X, j] - rn[0, 0] if live else NAN
                err[d, n_steps, 1] = W[W_X + 1, j] - rn[1, 0] if live else NAN
                err[d, n_steps, 2] = W[W_Y + 1, j] - rn[1, 0] if live else NAN
                if FULL:
                    for c in range(W_S - W_X):  # x and y: the full trace's first 12 columns
                        full[d, n_steps, c] = W[W_X + c, j] if live else NAN
                    for c in range(W_S - W_X, NFULL):
                        full[d, n_steps, c] = NAN
                status[d] = int(W[W_CODE, j])
                kend[d] = W[W_KEND, j]

    return run_tiles


_KERNELS: dict[TileSpec, Callable[..., None]] = {}
_NO_FULL = np.empty((1, 1, NFULL))
"""The full-trace argument of a kernel that keeps none (never written)."""


def tile_kernel(spec: TileSpec) -> Callable[..., None]:
    """The compiled lane-vector kernel of ``spec`` (compiled on first use, cached on disk).

    ``kernel(lo, hi, P, Pb, G, o, A, ref, X0, gens_pot, gens_tach, src, seeds, n_steps, Ts,
    max_angle, max_speed, out, err, cmd, full, status, kend)`` runs the tiles of lanes lo .. hi-1 (lo, hi
    multiples of ``TILE``) in the layouts of the module docstring, and writes lane i's traces,
    status and end step (periods) into row ``out[i]`` of the results (none for ``out[i] < 0``,
    a padding lane); it releases the GIL.
    """
    if spec not in _KERNELS:
        _KERNELS[spec] = _make_tile_kernel(spec)
    return _KERNELS[spec]


# ---- front end ------------------------------------------------------------------------------
def _tile_sources(seeds: np.ndarray) -> np.ndarray:
    """For each lane, the tile-local index of the first lane of its tile with the same seed."""
    src = np.empty(seeds.shape[0], dtype=np.int64)
    for t0 in range(0, seeds.shape[0], TILE):
        first: dict[int, int] = {}
        for j, seed in enumerate(seeds[t0:t0 + TILE].tolist()):
            src[t0 + j] = first.setdefault(seed, j)
    return src


def _soa(rows: np.ndarray, n_pad: int) -> np.ndarray:
    """(N, W) lane rows -> (W, n_pad) columns, the last lane repeated into the padding."""
    out = np.empty((rows.shape[1], n_pad))
    out[:, :rows.shape[0]] = rows.T
    out[:, rows.shape[0]:] = rows[-1][:, None]
    return out


def run_tiles(
    cid: int,
    gains: np.ndarray,
    options: np.ndarray,
    plants: np.ndarray,
    beliefs: np.ndarray,
    artefacts: np.ndarray,
    ref: np.ndarray,
    x0: np.ndarray,
    seeds: np.ndarray,
    sim: SimConfig,
    record_full: bool = False,
    trig: str = "exact",
    noise: str = "pcg64",
) -> BatchResult:
    """:func:`capri_gym.sim.batch.run_batch` on the lane-vector kernels.

    Same arguments and result (a :class:`capri_gym.sim.batch.BatchResult`, ``noise`` as
    there), plus ``trig`` (``"exact"``: bit-identical to ``run_batch`` for either noise;
    ``"fast"``: see the module docstring). Lanes
    are grouped by artefact array and motor friction (compile-time constants of a kernel) and
    sorted by seed inside a group, so that the lanes of a tile share their noise draws; each
    lane's computation is its own, so its result does not depend on the batch.
    """
    if trig not in TRIG_MODES:
        raise ValueError(f"trig must be one of {TRIG_MODES}, got {trig!r}")
    check_noise(noise)
    seeds, ref, G, o, P, Pb, A, X0 = lane_arrays(gains, options, plants, beliefs, artefacts, ref, x0,
                                                 seeds, sim, "run_tiles")
    n, n_steps = seeds.shape[0], sim.n_steps
    err = np.empty((n, n_steps + 1, 3))
    cmd = np.empty((n, n_steps, 2))
    full = np.empty((n, n_steps + 1, NFULL)) if record_full else None
    status = np.zeros(n, dtype=np.int64)
    kend = np.zeros(n)
    keys = np.concatenate([A, P[:, P_FRIC:P_FRIC + 1] != 0.0], axis=1)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    for gi in range(int(group.max()) + 1):
        lanes = np.flatnonzero(group.reshape(-1) == gi)
        lanes = lanes[np.argsort(seeds[lanes], kind="stable")]  # a tile's lanes share seeds
        m = lanes.shape[0]
        n_pad = -(-m // TILE) * TILE
        Ag = np.ascontiguousarray(A[lanes[0]])
        spec = TileSpec(cid=int(cid), n_gains=G.shape[1], substeps=int(sim.substeps),
                        n_delay=int(Ag[A_DELAY]), flags=tuple(float(Ag[f] != 0.0) for f in _FLAG_FIELDS),
                        friction=bool(P[lanes[0], P_FRIC] != 0.0), trig=trig,
                        record_full=bool(record_full), noise=noise)
        sg = np.concatenate([seeds[lanes], np.repeat(seeds[lanes[-1]], n_pad - m)])
        src = _tile_sources(sg)
        out = np.concatenate([lanes, np.full(n_pad - m, -1, dtype=np.int64)])  # result row per lane
        # philox computes every lane's numbers: one unused generator pair stands in (typing)
        gens = _generators(sg[:1]) if noise == "philox" else _generators(
            sg, np.arange(n_pad) // TILE * TILE + src)
        args = (_soa(P[lanes], n_pad), _soa(Pb[lanes], n_pad), _soa(G[lanes], n_pad), o, Ag, ref,
                _soa(X0[lanes], n_pad), *gens, src, sg.astype(np.uint64), n_steps, float(sim.Ts),
                float(sim.max_angle), float(sim.max_speed), out, err, cmd,
                full if full is not None else _NO_FULL, status, kend)
        _run_chunks(tile_kernel(spec), n_pad, args, granule=TILE, per_thread=4)
    t_end = kend * sim.Ts
    return BatchResult(err, cmd, full, status, t_end)
