"""Where a control period's time goes, stage by stage, in the scalar and the lane-vector core.

The period is built up stage by stage in both cores, side by side in one process.

Usage: ``python -m capri_gym.bench.period_profile [controller ...] [--profile NAME]
[--repeats N] [--T SECONDS] [--out FILE]`` (defaults: pd sli c4, paper, 9 repeats, 20 s).

A profiler that samples Python frames (py-spy, line_profiler) sees one compiled call per
batch, so this script measures the compiled period itself. It compiles loops over an episode
(20 s by default), each calling the core's own kernels (:mod:`capri_gym.sim.kernels`) and
each adding one stage to the previous loop, in the order of the period (capri-artefacts.md
section 3):

1. the plant alone, integrated under a torque that does not depend on the state
   (0.01 sin(k Ts), 0.01 N m);
2. the controller's law on the exact state (closed loop);
3. the measurement stages;
4. torque -> current command -> limit, DAC, delay (the actuator);
5. the error and command traces;
6. the divergence check;
7. the noise draws: the core's episode loop itself (the full period of the batched evaluator
   and the env);
8. row 7 with the counter-based noise of :mod:`capri_gym.artefacts.philox`
   (``noise="philox"``) in place of the PCG64 draws: its increment is against row 7, so a
   negative one is what computing the noise in a vector loop saves over drawing it.

Each row is built twice:

- *scalar*: one lane (seed 0) in the scalar core's style, row 7 being one lane of
  :func:`capri_gym.sim.core.lanes_kernel` (``kernels.period`` after ``kernels.draw_noise``);
  ns per period;
- *lane*: a tile of ``TILE`` = 16 lanes (seeds 0 .. 15, each lane its own seed, plant and
  noise streams, as ``capri bench``) in the style of :mod:`capri_gym.sim.tiles`: structure
  of arrays with the lane index last, per period one loop ``for j in range(UTILE)`` whose body
  is the period's stages as straight-line code (lane tuples, selects, the substeps and delay
  compile-time constants so that ``_integrate_period`` writes RK4 out, ``error_model="numpy"``,
  no bounds checks), which LLVM vectorises (4 lanes per AVX2 ymm instruction, 8 per AVX-512
  zmm one: LLVM picks the width for the host; a Zen 4 host gets zmm). Rows 1-5 compose
  the stages (``law_of``, ``measure_stage``, ``command_from_torque``, ``actuate``,
  ``integrate_period``) by hand; row 6 is the tile kernel itself with its noise draws switched
  off (``TileSpec(draws=False)``: :func:`capri_gym.sim.kernels.period_pure`, which adds the
  divergence check and the non-finite command, with the kernel's parking selects and early
  stop, on a noise block of zeros); row 7 is the tile kernel as the core runs it
  (:func:`capri_gym.sim.tiles.tile_kernel` on one tile, one thread), which adds the noise
  draws. The lane rows run in both trig modes, ``exact`` (:class:`LanePlant`,
  :data:`LaneArtefacts`: libm's sincos and exp per lane) and ``fast`` (:class:`FastLanePlant`,
  :data:`FastLaneArtefacts`: the vector polynomials of :mod:`capri_gym.model.trig`); ns per
  lane-period = time / (periods x 16).

Rows 1-5 of the scalar profile measure on a noise block of zeros, as the lane rows 1-6 do
(the arithmetic of a stage does not depend on the noise values). The lane loops are compiled
here without the disk cache, so their assembly can be inspected (:func:`vector_counts`: the
packed ``vmulpd`` on ymm registers against scalar ``vmulsd``, and the libm calls left), and so
is row 6's kernel; the tile kernels of rows 7 and 8 come from the disk cache (its vector code is
checked in ``tests/test_capri_gym/sim/test_tiles.py``). ``--levels 1 7`` measures only some rows.

All loops, scalar and lane, run interleaved, repeat after repeat, in one process, so that
the machine's drift hits every row alike; the table gives medians. Each stage's cost is the
difference to the row above. In the scalar core the stages form one chain of dependent
floating-point operations (the next state needs the measurement, the law and the actuator of
this one), so a difference is what the stage adds to that chain's latency, not its
instruction count; in the lane core each instruction serves 4 or 8 lanes and the vector
iterations of a tile are independent chains, so a difference there says more about the
stage's instruction count (the two are not separated here).

The lane rows time the compiled loops alone, on trace arrays allocated once. ``run_tiles``
(and ``python -m capri_gym.bench.tiles``) also pays its front end per call: lane grouping,
new generators, new trace arrays and their transposes into the result; a fixed cost that
weighs on short runs of few lanes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numba.core.caching import NullCache
from numba.typed import List

from capri_gym._tuples import col_tuple, named_from, plane_tuple, put_col, with_items
from capri_gym.artefacts.config import streams
from capri_gym.artefacts.stages import (
    A_DELAY,
    A_FLAGS,
    NA,
    NS,
    NXI,
    S_DELAY,
    S_START,
    S_TAU_PREV1,
    S_TAU_PREV2,
    FastLaneArtefacts,
    LaneArtefacts,
    measure_stage,
)
from capri_gym.bench.suite import _batch_inputs
from capri_gym.model.dynamics import P_FRIC, FastLanePlant, LanePlant
from capri_gym.provenance import provenance
from capri_gym.sim import kernels as kn
from capri_gym.sim.batch import _generators, lane_arrays
from capri_gym.sim.core import NFULL, lanes_kernel
from capri_gym.sim.tiles import (
    _FLAG_FIELDS,
    CHUNK,
    NW,
    TILE,
    TRIG_MODES,
    UTILE,
    W_CODE,
    W_KEND,
    W_LIVE,
    W_S,
    W_X,
    W_Y,
    TileSpec,
    _copy_out,
    _make_tile_kernel,
    _soa,
    _tile_sources,
    tile_kernel,
)

__all__ = ["STAGES", "COLUMNS", "profile", "vector_counts", "format_markdown", "main"]

STAGES = ("plant alone (open loop)", "+ law on the exact state", "+ measurement", "+ actuator",
          "+ traces", "+ divergence check", "+ noise draws (= the core's period)",
          "row 7, Philox noise computed instead of drawn (noise='philox')")
COLUMNS = ("scalar",) + TRIG_MODES
"""The measured cores: the scalar core (ns per period), the lane-vector core in each trig mode
(ns per lane-period)."""


# ---- the scalar rows ------------------------------------------------------------------------
def _loop(cid: int, level: int):
    """The period with the first ``level`` < 7 stages of STAGES switched on (one lane)."""

    @njit(nogil=True)
    def run(P, Pb, g, o, A, ref, x0, gp, gt, n_steps, substeps, Ts, err, cmd):
        S = np.empty(kn.NS)
        XI = np.zeros((1, kn.NXI))
        kn.reset_state(S)
        x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5])
        iunit = A[kn.A_IUNIT]
        for k in range(n_steps):
            r = ref[k]
            y = kn.measure(A, S, x, XI, 0, Ts) if level >= 3 else x
            if level >= 5:
                err[k, 0], err[k, 1], err[k, 2] = x[0] - r[0, 0], x[1] - r[1, 0], y[1] - r[1, 0]
            if level >= 2:
                tau1, tau2, _ = kn.law_of(cid, g, o, Pb, y, r)
            else:
                tau1, tau2 = 0.01 * math.sin(k * Ts), 0.01
            if level >= 4:
                u1, u2 = kn.command_from_torque(A, tau1, tau2)
                if level >= 5:
                    cmd[k, 0], cmd[k, 1] = u1 * iunit, u2 * iunit
                x, _, _ = kn.advance(P, A, S, x, u1, u2, substeps, Ts)
            else:
                x = kn.integrate_period(P, x, tau1, tau2, tau1, tau2, 0, substeps, Ts)
            if level >= 6 and kn.check(x, 20.0, 500.0) != 0:
                return k
        return n_steps

    return run


_NO_SEEDS = np.zeros(1, dtype=np.uint64)
"""The core's Philox seeds argument, unused with PCG64 noise."""


def _core(cid: int, philox: bool = False):
    """Rows 7 and 8: one lane of the core's own lanes kernel (episode loop over
    ``kernels.period``), PCG64 draws or Philox noise (of seed 0)."""
    kernel = lanes_kernel(cid)
    status, t_end = np.zeros(1, dtype=np.int64), np.zeros(1)

    gens: dict[int, List] = {}

    def run(P, Pb, g, o, A, ref, x0, gp, gt, n_steps, substeps, Ts, err, cmd):
        if id(gp) not in gens:
            gens.clear()
            gens[id(gp)], gens[id(gt)] = List([gp]), List([gt])
        kernel(0, 1, P[None], Pb[None], g[None], o, A[None], ref, x0[None], gens[id(gp)],
               gens[id(gt)], philox, _NO_SEEDS, n_steps, substeps, Ts, 20.0, 500.0, err[None], cmd[None],
               np.empty((1, 1, NFULL)), False, status, t_end)

    return run


# ---- the lane rows --------------------------------------------------------------------------
def _lane_loop(spec: TileSpec, level: int) -> Callable[..., None]:
    """One tile (lanes 0 .. TILE-1) with the first ``level`` <= 5 stages of STAGES switched on.

    ``run(P, Pb, G, o, Aa, ref, X0, XT, n_steps, Ts, max_angle, max_speed, out, err, cmd, full)``
    in the layouts of :mod:`capri_gym.sim.tiles` (``XT`` a ``(CHUNK, NXI, TILE)`` noise block,
    read as the tile kernel reads its draws). Every field of ``spec`` and ``level`` are closure
    constants: the branches on ``LEVEL`` are removed before typing, so each loop holds only its
    stages.
    """
    CID, NG, SUB, DELAY = spec.cid, spec.n_gains, spec.substeps, spec.n_delay
    FLAGS = tuple(float(f) for f in spec.flags)
    FRIC = 1.0 if spec.friction else 0.0
    Plant = FastLanePlant if spec.trig == "fast" else LanePlant
    Arts = FastLaneArtefacts if spec.trig == "fast" else LaneArtefacts
    LEVEL = int(level)

    @njit(nogil=True, error_model="numpy", boundscheck=False)
    def run(P, Pb, G, o, Aa, ref, X0, XT, n_steps, Ts, max_angle, max_speed, out, err, cmd, full):
        A = named_from(Arts, Aa, NA, A_FLAGS, FLAGS)
        iunit = A[kn.A_IUNIT]
        W = np.empty((NW, TILE))
        TB = np.empty((CHUNK, 5, TILE))
        for j in range(TILE):
            x = col_tuple(X0, 0, j, 6)
            put_col(W, W_X, j, x)
            put_col(W, W_Y, j, x)
            put_col(W, W_S, j, S_START)
            W[W_LIVE, j], W[W_CODE, j], W[W_KEND, j] = 1.0, 0.0, float(n_steps)
        for k0 in range(0, n_steps, CHUNK):
            cnt = min(CHUNK, n_steps - k0)
            for kk in range(cnt):
                k = k0 + kk
                rk = ref[k]
                r00, r10 = rk[0, 0], rk[1, 0]
                Tk = TB[kk]
                ol1, ol2 = 0.01 * math.sin(k * Ts), 0.01  # the open-loop torque of row 1
                for j in range(UTILE):  # the vector loop
                    x = col_tuple(W, W_X, j, 6)
                    y = col_tuple(W, W_Y, j, 6)
                    s = col_tuple(W, W_S, j, NS)
                    Pj = Plant(P[0, j], P[1, j], P[2, j], P[3, j], P[4, j], FRIC, P[6, j],
                               P[7, j], P[8, j], P[9, j], P[10, j], P[11, j])
                    if LEVEL >= 2:
                        Pbj = Plant(Pb[0, j], Pb[1, j], Pb[2, j], Pb[3, j], Pb[4, j], Pb[5, j],
                                    Pb[6, j], Pb[7, j], Pb[8, j], Pb[9, j], Pb[10, j], Pb[11, j])
                        g = col_tuple(G, 0, j, NG)
                        tau1, tau2, V = kn.law_of(CID, g, o, Pbj, y if LEVEL >= 3 else x, rk)
                    else:
                        tau1, tau2 = ol1, ol2
                    if LEVEL >= 4:
                        c1, c2 = kn.command_from_torque(A, tau1, tau2)
                        ta1, ta2 = kn.actuate(A, c1, c2)
                        xn = kn.integrate_period(Pj, x, s[S_TAU_PREV1], s[S_TAU_PREV2], ta1, ta2, DELAY, SUB,
                                                 Ts)
                    else:
                        c1, c2, ta1, ta2 = tau1, tau2, tau1, tau2
                        xn = kn.integrate_period(Pj, x, tau1, tau2, tau1, tau2, 0, SUB, Ts)
                    put_col(W, W_X, j, xn)
                    if LEVEL >= 3:
                        yn, sm = measure_stage(A, s, xn, plane_tuple(XT, kk, j, NXI), Ts)
                        put_col(W, W_Y, j, yn)
                        put_col(W, W_S, j, with_items(sm, S_DELAY, (ta1, ta2)))
                    if LEVEL >= 5:
                        Tk[0, j] = x[0] - r00
                        Tk[1, j] = x[1] - r10
                        Tk[2, j] = y[1] - r10
                        Tk[3, j] = c1 * iunit
                        Tk[4, j] = c2 * iunit
            if LEVEL >= 5:
                _copy_out(TB, 0, k0, cnt, False, out, err, cmd, full)

    return run


def _lane_inputs(controller: str, artefacts: str, T: float) -> dict[str, Any]:
    """The arrays of one tile (seeds 0 .. TILE-1) in the layouts of :mod:`capri_gym.sim.tiles`,
    and its :class:`TileSpec` (without the trig mode), as :func:`capri_gym.sim.tiles.run_tiles`
    builds them."""
    inp = _batch_inputs(controller, TILE, T, artefacts)
    sim = inp.sim
    seeds, ref, G, o, P, Pb, A, X0 = lane_arrays(inp.gains_si, inp.options, inp.plants, inp.beliefs,
                                                 inp.artefacts, inp.ref, inp.x0, inp.seeds, sim,
                                                 "period_profile")
    if np.unique(A, axis=0).shape[0] != 1 or np.unique(P[:, P_FRIC]).shape[0] != 1:
        raise ValueError("the lanes of the profile's tile must share artefacts and friction")
    n = sim.n_steps
    spec = dict(cid=int(inp.controller.cid), n_gains=G.shape[1], substeps=int(sim.substeps),
                n_delay=int(A[0, A_DELAY]), flags=tuple(float(A[0, f] != 0.0) for f in _FLAG_FIELDS),
                friction=bool(P[0, P_FRIC] != 0.0))
    arrays = dict(P=_soa(P, TILE), Pb=_soa(Pb, TILE), G=_soa(G, TILE), o=o, A=np.ascontiguousarray(A[0]),
                  ref=ref, X0=_soa(X0, TILE), n=n, Ts=float(sim.Ts), max_angle=float(sim.max_angle),
                  max_speed=float(sim.max_speed), out=np.arange(TILE),
                  err=np.empty((TILE, n + 1, 3)), cmd=np.empty((TILE, n, 2)), full=np.empty((1, 1, NFULL)))
    return {"spec": spec, "arrays": arrays, "seeds": seeds}


def _lane_rows(spec: TileSpec, a: dict[str, Any], seeds: np.ndarray,
               levels: Sequence[int]) -> tuple[list, list]:
    """The calls (each of no arguments) of the TILE-lane rows ``levels`` (1-based) and their
    compiled loops, for :func:`vector_counts`.

    Rows 1-5 are :func:`_lane_loop`; row 6 is the tile kernel itself with its noise draws off
    (``TileSpec(draws=False)``: the period, its check and the parking on a noise block of
    zeros), compiled here without the disk cache so that its code can be inspected; row 7 is
    the tile kernel as the core runs it (from the disk cache), row 8 the same with Philox noise.
    """
    XT = np.zeros((CHUNK, kn.NXI, TILE))
    largs = (a["P"], a["Pb"], a["G"], a["o"], a["A"], a["ref"], a["X0"], XT, a["n"], a["Ts"],
             a["max_angle"], a["max_speed"], a["out"], a["err"], a["cmd"], a["full"])
    kargs = (0, TILE, a["P"], a["Pb"], a["G"], a["o"], a["A"], a["ref"], a["X0"],
             *_generators(seeds), _tile_sources(seeds), seeds.astype(np.uint64),
             a["n"], a["Ts"], a["max_angle"], a["max_speed"], a["out"], a["err"], a["cmd"], a["full"],
             np.zeros(TILE, dtype=np.int64), np.zeros(TILE))
    calls: list[Callable[[], None]] = []
    loops: list[Callable[..., None] | None] = []
    for level in levels:
        if level <= 5:
            run = _lane_loop(spec, level)
            calls.append(lambda run=run: run(*largs))
            loops.append(run)
        elif level == 6:
            run = _make_tile_kernel(dataclasses.replace(spec, draws=False))
            run._cache = NullCache()  # compiled here: a kernel from the disk cache keeps no code
            calls.append(lambda run=run: run(*kargs))
            loops.append(run)
        else:
            run = tile_kernel(spec if level == 7 else dataclasses.replace(spec, noise="philox"))
            calls.append(lambda run=run: run(*kargs))
            loops.append(None)  # from the disk cache: no code to inspect
    return calls, loops


def vector_counts(loop: Callable[..., None]) -> dict[str, int]:
    """Instruction counts in the compiled code of a lane loop (compiled without the disk
    cache: a kernel loaded from the cache keeps no IR or assembly).

    Returns
    -------
    dict
        From the assembly: ``vmulpd_ymm`` and ``vmulpd_zmm``, packed double multiplies on ymm
        (4 lanes, AVX2) and zmm registers (8 lanes, AVX-512; LLVM picks the width for the
        host); ``vmulsd``, scalar double multiplies. From the LLVM IR: ``vector_libm``, calls
        of a vector ``sincos``, ``sin``, ``cos`` or ``exp`` intrinsic, each of which the code
        generator splits into one libm call per lane.
    """
    asm = "\n".join(loop.inspect_asm(sig) for sig in loop.signatures)
    ir = "\n".join(loop.inspect_llvm(sig) for sig in loop.signatures)
    return {"vmulpd_ymm": len(re.findall(r"\bvmulpd\s+[^\n]*%ymm", asm)),
            "vmulpd_zmm": len(re.findall(r"\bvmulpd\s+[^\n]*%zmm", asm)),
            "vmulsd": len(re.findall(r"\bvmulsd\s", asm)),
            "vector_libm": len(re.findall(r"call [^@\n]*@llvm\.(?:sincos|sin|cos|exp)\.v\d+f64\(", ir))}


def profile(controller: str, artefacts: str = "paper", repeats: int = 9, T: float = 20.0,
            levels: Sequence[int] | None = None) -> dict[str, Any]:
    """Median time per period of each cumulative stage, scalar and lane form (module docstring).

    Parameters
    ----------
    controller
        Registry name; its paper gains on trajectory 1.
    artefacts
        Artefact profile name.
    repeats
        Interleaved repeats of every loop (after one compiling call each).
    T
        Episode length (s).
    levels
        The rows to measure, 1-based numbers of ``STAGES`` (default: all eight).

    Returns
    -------
    dict
        ``ns_per_period`` (scalar core, ns per period, seed 0) and ``ns_per_lane_period``
        (``{"exact": ..., "fast": ...}``, ns per lane-period, one tile of seeds 0 .. 15, one
        thread), each stage -> cumulative median; ``vector_counts`` of the lane loops per trig
        mode (:func:`vector_counts`; not for the row-7 kernel, which comes from the disk cache);
        the settings.
    """
    levels = tuple(range(1, len(STAGES) + 1)) if levels is None else tuple(sorted(set(levels)))
    if not levels or not all(isinstance(v, int) and 1 <= v <= len(STAGES) for v in levels):
        raise ValueError(f"levels must be stage numbers 1 .. {len(STAGES)}, got {levels!r}")
    stages = [STAGES[v - 1] for v in levels]
    inp = _batch_inputs(controller, 1, T, artefacts)
    sim = inp.sim
    n = sim.n_steps
    gp, gt, _ = streams(0)
    err, cmd = np.empty((n + 1, 3)), np.empty((n, 2))
    ref = np.array(inp.ref)
    args = (inp.plants[0], inp.beliefs, inp.gains_si[0], inp.options, inp.artefacts, ref, inp.x0,
            gp, gt, n, sim.substeps, sim.Ts, err, cmd)
    scalar = [_loop(inp.controller.cid, v) if v < 7 else _core(inp.controller.cid, v == 8)
              for v in levels]
    calls: dict[str, list[Callable[[], Any]]] = {"scalar": [lambda run=run: run(*args) for run in scalar]}
    lanes = _lane_inputs(controller, artefacts, T)
    compiled = {}
    for trig in TRIG_MODES:
        calls[trig], compiled[trig] = _lane_rows(TileSpec(**lanes["spec"], trig=trig), lanes["arrays"],
                                                 lanes["seeds"], levels)
    for column in COLUMNS:
        for call in calls[column]:
            call()  # compile
    times: dict[str, list[list[float]]] = {c: [[] for _ in calls[c]] for c in COLUMNS}
    for _ in range(repeats):
        for column in COLUMNS:
            for call, ts in zip(calls[column], times[column]):
                t0 = time.perf_counter()
                call()
                ts.append(time.perf_counter() - t0)
    per = {"scalar": n, "exact": n * TILE, "fast": n * TILE}
    medians = {c: dict(zip(stages, (statistics.median(ts) / per[c] * 1e9 for ts in times[c])))
               for c in COLUMNS}
    counts = {trig: {stage: vector_counts(loop) for stage, loop in zip(stages, compiled[trig])
                     if loop is not None} for trig in TRIG_MODES}
    return {"controller": controller, "artefacts": artefacts, "substeps": sim.substeps,
            "repeats": repeats, "T": T, "lanes": TILE, "lane_seeds": lanes["seeds"].tolist(),
            "ns_per_period": medians["scalar"],
            "ns_per_lane_period": {trig: medians[trig] for trig in TRIG_MODES},
            "vector_counts": counts}


def _cell(value: float, prev: float) -> str:
    return f"{value:.0f} ({value - prev:+.0f})"


def format_markdown(rows: list[dict[str, Any]]) -> str:
    """One table per controller: cumulative ns per (lane-)period, each stage's increment in
    brackets, and the ratio scalar / fast lane; then the vector check of the lane loops."""
    out = []
    for row in rows:
        out.append(f"### {row['controller']}, artefacts {row['artefacts']}, {row['substeps']} substeps "
                   f"(medians of {row['repeats']}, {row['T']:g} s episodes)\n")
        out.append("| stage | scalar ns/period | exact lane ns/lane-period | fast lane ns/lane-period "
                   "| ratio scalar/fast |")
        out.append("| --- | --- | --- | --- | --- |")
        series = [row["ns_per_period"]] + [row["ns_per_lane_period"][t] for t in TRIG_MODES]
        prev = [0.0] * len(series)
        for name in row["ns_per_period"]:
            values = [s[name] for s in series]
            cells = " | ".join(_cell(v, p) for v, p in zip(values, prev))
            out.append(f"| {name} | {cells} | {values[0] / values[-1]:.1f} |")
            prev = values
        out.append("")
        for trig in TRIG_MODES:
            counts = row["vector_counts"][trig]
            text = ", ".join(f"{c['vmulpd_ymm']}/{c['vmulpd_zmm']}/{c['vmulsd']}/{c['vector_libm']}"
                             for c in counts.values())
            out.append(f"Lane loops of rows 1-6, {trig}: vmulpd on ymm / on zmm / scalar "
                       f"vmulsd / vector libm calls (split per lane): {text}.  ")
        out.append("")
    return "\n".join(out)


def main() -> None:
    """Profile the controllers named on the command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="*", default=["pd", "sli", "c4"])
    parser.add_argument("--profile", default="paper", help="artefact profile (default: paper)")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--T", type=float, default=20.0, help="episode length in s (default: 20)")
    parser.add_argument("--levels", type=int, nargs="+", default=None,
                        help="rows to measure, 1-8 (default: all)")
    parser.add_argument("--out", type=Path, help="also write the table (Markdown) and FILE.json")
    a = parser.parse_args()
    rows = [profile(c, a.profile, a.repeats, a.T, a.levels) for c in a.controllers]
    text = format_markdown(rows)
    print(text)
    if a.out is not None:
        prov = provenance(command="python -m capri_gym.bench.period_profile " + " ".join(a.controllers),
                          trajectory=1, gains="paper:1 (each controller's trajectory-1 table gains)",
                          seed="scalar rows: 0; lane rows: one tile of seeds 0-15 (one each)",
                          artefacts=a.profile, threads=1, episode_s=a.T)
        a.out.write_text(f"# Where a control period's time goes\n\n{text}\n```json\n"
                         f"{json.dumps(prov, indent=2, default=str)}\n```\n")
        a.out.with_suffix(".json").write_text(json.dumps({"rows": rows, "provenance": prov}, indent=2,
                                                         default=str))


if __name__ == "__main__":
    main()
