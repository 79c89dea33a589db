"""The compiled simulation core: one control period, the episode loop, batched lanes.

Everything that simulates the Capri loop runs these functions: the Gymnasium env (one lane,
one period per call through :func:`_advance` and :func:`_measure_step`), ``rollout`` and the
batched evaluator of the tuner (:func:`lanes_kernel`, lanes in parallel). One period at
t_k = k Ts (capri-artefacts.md section 3): measure (drawing the period's noise blocks),
control, command, actuate (limit, DAC), integrate over [t_k, t_k + Ts) with RK4 substeps,
check for divergence.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from capri_gym.artefacts.stages import (
    A_DELAY,
    A_IUNIT,
    A_POT_ON,
    A_TACH_ON,
    NS,
    S_TAU_PREV1,
    S_TAU_PREV2,
    _actuate,
    _command_from_torque,
    _measure,
    _reset_state,
)
from capri_gym.controllers.laws import law_of
from capri_gym.model.dynamics import _integrate_period

# Divergence reasons (status codes); 0 = ran to the end.
OK, NONFINITE_STATE, ANGLE_BOUND, SPEED_BOUND, NONFINITE_COMMAND = 0, 1, 2, 3, 4
REASONS = {
    OK: "",
    NONFINITE_STATE: "non-finite state",
    ANGLE_BOUND: "angle bound exceeded",
    SPEED_BOUND: "speed bound exceeded",
    NONFINITE_COMMAND: "non-finite control command",
}
# Columns of the traces.
ERR_COLS = ("e11", "e12", "e12m")
CMD_COLS = ("Ic1", "Ic2")
FULL_COLS = (
    "p11", "p12", "p22", "v11", "v12", "v22",
    "p11m", "p12m", "p22m", "v11m", "v12m", "v22m",
    "tau1_cmd", "tau2_cmd", "tau1", "tau2", "V",
)
NFULL = len(FULL_COLS)


@njit(cache=True, nogil=True, inline="always")
def _check(x, max_angle, max_speed):
    """Divergence status of a state 6-tuple (0 = fine)."""
    for i in range(6):
        if not math.isfinite(x[i]):
            return NONFINITE_STATE
    for i in range(3):
        if abs(x[i]) > max_angle:
            return ANGLE_BOUND
    for i in range(3, 6):
        if abs(x[i]) > max_speed:
            return SPEED_BOUND
    return OK


@njit(cache=True, nogil=True, inline="always")
def _advance(P, A, S, x, u1, u2, substeps, Ts):
    """Actuate the command u (current-limit units) and integrate one period (steps 7-8)."""
    ta1, ta2 = _actuate(A, u1, u2)
    x = _integrate_period(P, x, S[S_TAU_PREV1], S[S_TAU_PREV2], ta1, ta2,
                          int(A[A_DELAY]), substeps, Ts)
    S[S_TAU_PREV1] = ta1
    S[S_TAU_PREV2] = ta2
    return x, ta1, ta2


@njit(cache=True, nogil=True, inline="always")
def _measure_step(A, S, x, xi, Ts):
    """Measure x with a pre-drawn noise block xi = [pot, tach x 6] (steps 2-5)."""
    return _measure(A, S, x, xi[0], xi[1], xi[2], xi[3], xi[4], xi[5], xi[6], Ts)


@njit(cache=True, nogil=True, inline="always")
def _draw_block(A, gp, gt, xi):
    """Draw one period's noise block from the lane's streams (only the stages that are on)."""
    xi[0] = gp.standard_normal() if A[A_POT_ON] != 0.0 else 0.0
    for j in range(6):
        xi[1 + j] = gt.standard_normal() if A[A_TACH_ON] != 0.0 else 0.0


@njit(cache=True, nogil=True, inline="always")
def _run_lane(P, Pb, cid, g, o, A, ref, x0, gp, gt, n_steps, substeps, Ts,
              max_angle, max_speed, err, cmd, full, record_full):
    """One closed-loop episode of one lane; fills the traces, returns (status, t_end).

    Inlined into the lanes kernel of :func:`lanes_kernel`, where ``cid`` is a compile-time
    constant, so that only the law of that controller is compiled into it.
    """
    S = np.empty(NS)
    xi = np.zeros(7)
    _reset_state(S)
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5])
    iunit = A[A_IUNIT]
    for k in range(n_steps + 1):
        _draw_block(A, gp, gt, xi)
        y = _measure_step(A, S, x, xi, Ts)
        r = ref[k]
        err[k, 0] = x[0] - r[0, 0]
        err[k, 1] = x[1] - r[1, 0]
        err[k, 2] = y[1] - r[1, 0]
        if record_full:
            for i in range(6):
                full[k, i] = x[i]
                full[k, 6 + i] = y[i]
        if k == n_steps:
            break
        tau1, tau2, V = law_of(cid, g, o, Pb, y, r)
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            _fill_nan(err, cmd, full, record_full, k)
            return NONFINITE_COMMAND, k * Ts
        u1, u2 = _command_from_torque(A, tau1, tau2)
        cmd[k, 0] = u1 * iunit
        cmd[k, 1] = u2 * iunit
        x, ta1, ta2 = _advance(P, A, S, x, u1, u2, substeps, Ts)
        if record_full:
            full[k, 12], full[k, 13], full[k, 14], full[k, 15], full[k, 16] = tau1, tau2, ta1, ta2, V
        code = _check(x, max_angle, max_speed)
        if code != OK:
            _fill_nan(err, cmd, full, record_full, k + 1)
            return code, (k + 1) * Ts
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
    """The lanes kernel of controller ``cid`` (its only closure variable)."""

    @njit(cache=True, nogil=True)
    def run_lanes(lo, hi, P, Pb, G, o, A, ref, X0, gens_pot, gens_tach, n_steps, substeps, Ts,
                  max_angle, max_speed, err, cmd, full, record_full, status, t_end):
        for i in range(lo, hi):
            fi = i if record_full else 0
            code, te = _run_lane(P[i], Pb[i], cid, G[i], o, A[i], ref, X0[i], gens_pot[i],
                                 gens_tach[i], n_steps, substeps, Ts, max_angle, max_speed,
                                 err[i], cmd[i], full[fi], record_full)
            status[i] = code
            t_end[i] = te

    return run_lanes


_LANES_KERNELS: dict[int, Callable[..., None]] = {}


def lanes_kernel(cid: int) -> Callable[..., None]:
    """The compiled kernel that runs lanes lo .. hi-1 of a batch of controller ``cid``.

    ``kernel(lo, hi, P, Pb, G, o, A, ref, X0, gens_pot, gens_tach, n_steps, substeps, Ts,
    max_angle, max_speed, err, cmd, full, record_full, status, t_end)``; lane i uses row i of
    every per-lane array. It releases the GIL: :func:`capri_gym.sim.batch.run_batch` runs
    chunks of lanes on a thread per core.

    There is one kernel per controller, with the id a compile-time constant, so that only that
    controller's law is typed and compiled into it (:func:`capri_gym.controllers.laws.law_of`).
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
        x = _integrate_period(P, x, taus[k, 0], taus[k, 1], taus[k, 0], taus[k, 1], 0,
                              substeps, Ts)
        for i in range(6):
            out[k + 1, i] = x[i]
