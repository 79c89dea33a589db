"""The compiled kernels of one control period, under public names: the one kernel namespace.

Compiled callers outside their own module (the episode loop of :mod:`capri_gym.sim.core`,
the env's lanes, the artefact chains, ``capri bench``, ``capri_gym.bench.period_profile``) take
the kernels from here. :func:`period_pure` is the control period, composed once and written
straight-line (state in, state out, the outcome chosen by selects); :func:`period` is the same
function on a stage-memory array. The episode loop and the env's step call :func:`period`,
the lane-vector kernels (:mod:`capri_gym.sim.tiles`) :func:`period_pure`, so the env, the
batched evaluator and the lane-vector core are the same computation by construction.

One period from t_k to t_(k+1) (capri-artefacts.md section 3), given the measurement y_k:

1. law: the controller's torques from y_k and the reference r_k (or, for the env, the
   agent's action: ``cid = CID_EXTERNAL``), checked finite;
2. command: torque -> current command u (units of ``A[A_IUNIT]``);
3. actuate: current limit, DAC, computation delay;
4. integrate: RK4 substeps over [t_k, t_(k+1));
5. check: divergence status of x_(k+1);
6. measure: y_(k+1) from x_(k+1) with the period's noise block (drawn beforehand by
   :func:`draw_noise` for the ``pcg64`` noise, or computed by
   :func:`capri_gym.artefacts.philox.philox_noise` for the ``philox`` noise).

Divergence policy (one, for both callers): a non-finite command stops before actuating; a
non-finite state keeps the last finite state and measurement (nothing is measured); a bound
exceeded returns the new state measured. The episode loop blanks its traces from the failing
sample on, the env keeps the last finite observation.

Layouts, each declared once where its kernels live and re-exported here: the artefact array
``A_*`` (:mod:`capri_gym.artefacts.stages`), the stage state ``S_*``, the noise block
``NXI``, the plant array ``P_*`` / ``NP`` (:mod:`capri_gym.model.dynamics`), the option array
``O_*`` (:mod:`capri_gym.controllers.laws`); the state and measurement columns
:data:`STATE_COLS`, :data:`MEAS_COLS` and the status codes below.
"""

from __future__ import annotations

import math

from numba import njit, types
from numba.extending import overload

from capri_gym._jit import INLINE
from capri_gym._tuples import row_tuple, with_items
from capri_gym.artefacts.stages import (
    A_DELAY,
    A_IUNIT,
    A_POT_ON,
    A_TACH_ON,
    NA,
    NS,
    NXI,
    S_DELAY,
    S_TAU_PREV1,
    S_TAU_PREV2,
    _measure,
    draw_noise,
    load_state,
    store_state,
)
from capri_gym.artefacts.stages import _actuate as actuate
from capri_gym.artefacts.stages import _command_from_torque as command_from_torque
from capri_gym.artefacts.stages import _reset_state as reset_state
from capri_gym.artefacts.stages import measure_stage as _measure_stage
from capri_gym.controllers.dispatch import CID_EXTERNAL, law_of
from capri_gym.model.dynamics import NP
from capri_gym.model.dynamics import _integrate_period as integrate_period
from capri_gym.model.dynamics import _rhs as rhs

__all__ = [
    "period", "period_pure", "measure", "measure_once", "advance", "check", "draw_noise", "reset_state",
    "actuate", "command_from_torque", "integrate_period", "rhs", "law_of", "CID_EXTERNAL",
    "OK", "NONFINITE_STATE", "ANGLE_BOUND", "SPEED_BOUND", "NONFINITE_COMMAND", "REASONS",
    "STATE_COLS", "MEAS_COLS", "A_IUNIT", "A_POT_ON", "A_TACH_ON", "NA", "NS", "NXI", "NP",
]

OK, NONFINITE_STATE, ANGLE_BOUND, SPEED_BOUND, NONFINITE_COMMAND = 0, 1, 2, 3, 4
"""Divergence status codes; 0 = ran to the end."""
REASONS = {
    OK: "",
    NONFINITE_STATE: "non-finite state",
    ANGLE_BOUND: "angle bound exceeded",
    SPEED_BOUND: "speed bound exceeded",
    NONFINITE_COMMAND: "non-finite control command",
}
STATE_COLS = ("p11", "p12", "p22", "v11", "v12", "v22")
"""The state x: link-1 angle, link-2 absolute angle, motor-2 chain angle (rad, link side),
then their speeds (rad/s)."""
MEAS_COLS = tuple(f"{c}m" for c in STATE_COLS)
"""The measured vector y, same order."""


@njit(**INLINE)
def check(x, max_angle, max_speed):
    """Divergence status of a state 6-tuple (``OK`` = fine), branch-free (selects only)."""
    finite = (math.isfinite(x[0]) & math.isfinite(x[1]) & math.isfinite(x[2])
              & math.isfinite(x[3]) & math.isfinite(x[4]) & math.isfinite(x[5]))
    angle = (abs(x[0]) > max_angle) | (abs(x[1]) > max_angle) | (abs(x[2]) > max_angle)
    speed = (abs(x[3]) > max_speed) | (abs(x[4]) > max_speed) | (abs(x[5]) > max_speed)
    return NONFINITE_STATE if not finite else (ANGLE_BOUND if angle else (SPEED_BOUND if speed else OK))


@njit(**INLINE)
def advance(P, A, S, x, u1, u2, substeps, Ts):
    """Actuate the command u (current-limit units) and integrate one period (steps 3-4)."""
    ta1, ta2 = actuate(A, u1, u2)
    x = integrate_period(P, x, S[S_TAU_PREV1], S[S_TAU_PREV2], ta1, ta2, int(A[A_DELAY]), substeps, Ts)
    S[S_TAU_PREV1] = ta1
    S[S_TAU_PREV2] = ta2
    return x, ta1, ta2


@njit(**INLINE)
def measure(A, S, x, XI, row, Ts):
    """Measure the state 6-tuple x with the noise block ``XI[row]`` (step 6)."""
    return _measure(A, S, x, XI[row, 0], XI[row, 1], XI[row, 2], XI[row, 3], XI[row, 4],
                    XI[row, 5], XI[row, 6], Ts)


@njit(cache=True, nogil=True)
def measure_once(A, S, x, XI, row, Ts):
    """:func:`measure`, not inlined: the first sample of an episode (one shared compiled copy)."""
    return measure(A, S, x, XI, row, Ts)


def _command(cid, g, o, Pb, A, y, r, u1, u2):
    """(u1, u2, tau1, tau2, V, finite) of the period: the law's command, or the given action."""
    if cid == CID_EXTERNAL:
        return u1, u2, math.nan, math.nan, math.nan, True
    tau1, tau2, V = law_of(cid, g, o, Pb, y, r)
    c1, c2 = command_from_torque(A, tau1, tau2)
    return c1, c2, tau1, tau2, V, math.isfinite(tau1) and math.isfinite(tau2)


@overload(_command, prefer_literal=True, jit_options=INLINE)
def _command_overload(cid, g, o, Pb, A, y, r, u1, u2):
    """The external action compiles no law; a controller id only its own (``law_of``)."""
    if isinstance(cid, types.IntegerLiteral) and cid.literal_value == CID_EXTERNAL:
        return lambda cid, g, o, Pb, A, y, r, u1, u2: (u1, u2, math.nan, math.nan, math.nan, True)

    def impl(cid, g, o, Pb, A, y, r, u1, u2):
        tau1, tau2, V = law_of(cid, g, o, Pb, y, r)
        c1, c2 = command_from_torque(A, tau1, tau2)
        return c1, c2, tau1, tau2, V, math.isfinite(tau1) and math.isfinite(tau2)

    return impl


@njit(**INLINE)
def period_pure(cid, g, o, Pb, P, A, s, x, y, r, u1, u2, xi, substeps, n_delay, Ts, max_angle,
                max_speed):
    """One control period from t_k to t_(k+1), pure and straight-line: the one period.

    Every stage is computed and the outcome selected (see the module docstring), so that the
    lane kernels (:mod:`capri_gym.sim.tiles`) vectorise it across lanes; :func:`period` is the
    same computation on a stage-memory array.

    Parameters
    ----------
    cid
        Controller id (a compile-time constant in every caller), or ``CID_EXTERNAL``: the
        command is the action (u1, u2) and ``g``, ``o``, ``Pb`` are not read.
    g, o, Pb
        Gains (link-side SI), options and belief plant (array or
        :class:`capri_gym.model.dynamics.LanePlant`) of the law.
    P, A
        True plant and artefact array (arrays or tuples of their layouts).
    s
        The lane's stage memory, an ``NS``-tuple.
    x, y
        State and measurement 6-tuples at t_k.
    r
        (2, 5) reference block at t_k.
    u1, u2
        The action (units of ``A[A_IUNIT]``) when ``cid == CID_EXTERNAL``.
    xi
        The noise block of the measurement at t_(k+1) (7 values).
    substeps, n_delay
        RK4 steps per period and delayed substeps (compile-time constants in the lane kernels).
    Ts, max_angle, max_speed
        Period (s), divergence bounds (rad, rad/s).

    Returns
    -------
    tuple
        (status, x, y, s, u1, u2, tau1, tau2, ta1, ta2, V): status of x_(k+1); state,
        measurement and stage memory at t_(k+1) (x, y of t_k for ``NONFINITE_COMMAND`` and
        ``NONFINITE_STATE``, s of t_k for ``NONFINITE_COMMAND``); the command (units of
        ``A[A_IUNIT]``); the law's torques (N m), the applied torques (N m, nan for a
        non-finite command) and the law's V (nan where undefined).
    """
    c1, c2, tau1, tau2, V, finite = _command(cid, g, o, Pb, A, y, r, u1, u2)
    ta1, ta2 = actuate(A, c1, c2)
    xn = integrate_period(P, x, s[S_TAU_PREV1], s[S_TAU_PREV2], ta1, ta2, n_delay, substeps, Ts)
    code = check(xn, max_angle, max_speed)
    yn, sm = _measure_stage(A, s, xn, xi, Ts)
    if not finite:
        return NONFINITE_COMMAND, x, y, s, c1, c2, tau1, tau2, math.nan, math.nan, V
    if code == NONFINITE_STATE:
        kept = with_items(s, S_DELAY, (ta1, ta2))
        return code, x, y, kept, c1, c2, tau1, tau2, ta1, ta2, V
    moved = with_items(sm, S_DELAY, (ta1, ta2))
    return code, xn, yn, moved, c1, c2, tau1, tau2, ta1, ta2, V


@njit(**INLINE)
def period(cid, g, o, Pb, P, A, S, x, y, r, u1, u2, XI, row, substeps, Ts, max_angle, max_speed):
    """:func:`period_pure` on the stage-memory array S (updated in place), noise ``XI[row]``.

    Returns
    -------
    tuple
        (status, x, y, u1, u2, tau1, tau2, ta1, ta2, V) as :func:`period_pure`, without s.
    """
    xi = row_tuple(XI, row, NXI)
    code, x, y, s, c1, c2, tau1, tau2, ta1, ta2, V = period_pure(
        cid, g, o, Pb, P, A, load_state(S), x, y, r, u1, u2, xi, substeps, int(A[A_DELAY]), Ts,
        max_angle, max_speed)
    store_state(S, s)
    return code, x, y, c1, c2, tau1, tau2, ta1, ta2, V
