"""The compiled simulation core: the episode loop over :func:`kernels.period`, batched lanes.

Everything that simulates the Capri loop runs the one period of
:func:`capri_gym.sim.kernels.period`: the Gymnasium env (one period per call, the action in
place of the law), ``rollout`` and the batched evaluator of the tuner (:func:`lanes_kernel`,
lanes in parallel, one episode per lane: measure t_0, then one period after another, each
drawing its noise block first).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from capri_gym._jit import INLINE
from capri_gym.artefacts.philox import philox_noise
from capri_gym.controllers.dispatch import cacheable
from capri_gym.sim.kernels import (
    A_IUNIT,
    A_POT_ON,
    A_TACH_ON,
    ANGLE_BOUND,
    MEAS_COLS,
    NONFINITE_COMMAND,
    NONFINITE_STATE,
    NS,
    NXI,
    OK,
    REASONS,
    SPEED_BOUND,
    STATE_COLS,
    draw_noise,
    integrate_period,
    measure_once,
    period,
    reset_state,
)

__all__ = ["lanes_kernel", "OK", "NONFINITE_STATE", "ANGLE_BOUND", "SPEED_BOUND",
           "NONFINITE_COMMAND", "REASONS", "ERR_COLS", "CMD_COLS", "FULL_COLS", "NFULL"]

# Columns of the traces.
ERR_COLS = ("e11", "e12", "e12m")
CMD_COLS = ("Ic1", "Ic2")
FULL_COLS = STATE_COLS + MEAS_COLS + ("tau1_cmd", "tau2_cmd", "tau1", "tau2", "V")
NFULL = len(FULL_COLS)


@njit(**INLINE)
def _record(err, full, record_full, k, x, y, r):
    """The errors (and the full trace's x, y) of sample k."""
    err[k, 0] = x[0] - r[0, 0]
    err[k, 1] = x[1] - r[1, 0]
    err[k, 2] = y[1] - r[1, 0]
    if record_full:
        for i in range(6):
            full[k, i] = x[i]
            full[k, 6 + i] = y[i]


@njit(**INLINE)
def _noise_row(philox, seed, row, pot_on, tach_on, gp, gt, XI):
    """Row 0 of ``XI``: the noise block of the run's row ``row`` (0 at reset, k + 1 in period
    k), drawn from the PCG64 streams in sequence or computed by Philox from (seed, row)."""
    if philox:
        (XI[0, 0], XI[0, 1], XI[0, 2], XI[0, 3], XI[0, 4], XI[0, 5],
         XI[0, 6]) = philox_noise(seed, np.uint64(row), pot_on, tach_on)
    else:
        draw_noise(pot_on, tach_on, gp, gt, XI, 0, 1)


@njit(**INLINE)
def _run_lane(P, Pb, cid, g, o, A, ref, x0, gp, gt, philox, seed, n_steps, substeps, Ts,
              max_angle, max_speed, err, cmd, full, record_full):
    """One closed-loop episode of one lane; fills the traces, returns (status, t_end).

    Inlined into the lanes kernel of :func:`lanes_kernel`, where ``cid`` is a compile-time
    constant, so that only the law of that controller is compiled into it.
    """
    S = np.empty(NS)
    XI = np.zeros((1, NXI))
    reset_state(S)
    pot_on, tach_on = A[A_POT_ON] != 0.0, A[A_TACH_ON] != 0.0
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5])
    _noise_row(philox, seed, 0, pot_on, tach_on, gp, gt, XI)
    y = measure_once(A, S, x, XI, 0, Ts)
    _record(err, full, record_full, 0, x, y, ref[0])
    iunit = A[A_IUNIT]
    for k in range(n_steps):
        _noise_row(philox, seed, k + 1, pot_on, tach_on, gp, gt, XI)
        code, x, y, u1, u2, tau1, tau2, ta1, ta2, V = period(
            cid, g, o, Pb, P, A, S, x, y, ref[k], 0.0, 0.0, XI, 0, substeps, Ts, max_angle, max_speed)
        if code == NONFINITE_COMMAND:
            _fill_nan(err, cmd, full, record_full, k)
            return code, k * Ts
        cmd[k, 0] = u1 * iunit
        cmd[k, 1] = u2 * iunit
        if record_full:
            full[k, 12], full[k, 13], full[k, 14], full[k, 15], full[k, 16] = tau1, tau2, ta1, ta2, V
        if code != OK:
            _fill_nan(err, cmd, full, record_full, k + 1)
            return code, (k + 1) * Ts
        _record(err, full, record_full, k + 1, x, y, ref[k + 1])
    if record_full:
        for i in range(12, 17):
            full[n_steps, i] = math.nan
    return OK, n_steps * Ts


@njit(cache=True, nogil=True)
def _fill_nan(err, cmd, full, record_full, k0):
    """Blank the traces from sample k0 on (after a divergence)."""
    err[k0:] = math.nan
    cmd[k0:] = math.nan
    if record_full:
        full[k0:] = math.nan


def _make_lanes_kernel(cid: int):
    """The lanes kernel of controller ``cid`` (its only closure variable); on the disk cache
    when the law's source is part of the cache key (:func:`capri_gym.controllers.dispatch.cacheable`)."""

    @njit(cache=cacheable(cid), nogil=True)
    def run_lanes(lo, hi, P, Pb, G, o, A, ref, X0, gens_pot, gens_tach, philox, seeds, n_steps,
                  substeps, Ts, max_angle, max_speed, err, cmd, full, record_full, status, t_end):
        for i in range(lo, hi):
            fi = i if record_full else 0
            gi = 0 if philox else i
            code, te = _run_lane(P[i], Pb[i], cid, G[i], o, A[i], ref, X0[i], gens_pot[gi],
                                 gens_tach[gi], philox, seeds[i], n_steps, substeps, Ts, max_angle, max_speed,
                                 err[i], cmd[i], full[fi], record_full)
            status[i] = code
            t_end[i] = te

    return run_lanes


_LANES_KERNELS: dict[int, Callable[..., None]] = {}


def lanes_kernel(cid: int) -> Callable[..., None]:
    """The compiled kernel that runs lanes lo .. hi-1 of a batch of controller ``cid``.

    ``kernel(lo, hi, P, Pb, G, o, A, ref, X0, gens_pot, gens_tach, philox, seeds, n_steps,
    substeps, Ts, max_angle, max_speed, err, cmd, full, record_full, status, t_end)``; lane i
    uses row i of every per-lane array (with ``philox``, the noise of ``seeds[i]`` (uint64) by
    :mod:`capri_gym.artefacts.philox`, and only entry 0 of the generator lists, unused). It
    releases the GIL: :func:`capri_gym.sim.batch.run_batch` runs chunks of lanes on a thread
    per core.

    There is one kernel per controller, with the id a compile-time constant, so that only that
    controller's law is typed and compiled into it (:func:`capri_gym.controllers.dispatch.law_of`).
    With a runtime id the compiler evaluated every law's arithmetic and selected the result
    (measured: PD's law cost 71 ns per period instead of 4). Each kernel compiles on first
    use and is cached on disk (its closure holds only the integer id).
    """
    cid = int(cid)
    if cid not in _LANES_KERNELS:
        _LANES_KERNELS[cid] = _make_lanes_kernel(cid)
    return _LANES_KERNELS[cid]


@njit(cache=True, nogil=True)
def _open_loop(P, x0, taus, substeps, Ts, out):
    """Plant alone: torques taus[k] (N m) held on [k Ts, (k+1) Ts); states into out."""
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5])
    for i in range(6):
        out[0, i] = x[i]
    for k in range(taus.shape[0]):
        x = integrate_period(P, x, taus[k, 0], taus[k, 1], taus[k, 0], taus[k, 1], 0,
                             substeps, Ts)
        for i in range(6):
            out[k + 1, i] = x[i]
