"""N closed-loop lanes stepped by one compiled call: the engine of the single and vector env.

An env step is up to ``action_repeat`` of the simulation core's own control periods,
:func:`capri_gym.sim.kernels.period`, with the action in place of the controller
(``CID_EXTERNAL``): actuate (limit, DAC, delay), integrate [t_k, t_k + Ts), check divergence,
measure at t_(k+1); the step's rewards, terms and violations are summed in the same call
(``ACC``). A reset seeds the lane's section-4 streams from its run seed and draws its noise in
compiled code too (:mod:`capri_gym.artefacts.pcg64`: NumPy's PCG64 streams and normals, bit
for bit), as the episode needs the rows: 16 at the reset, then refills that double up to the
chunk. The numbers are those of the core's routine (:func:`capri_gym.sim.kernels.draw_noise`)
on the same streams.

Array layouts (lane i = row i): ``IDX[i]`` = [k, noise row, status, active]; ``OUT[i]`` =
[reward, tracking e11 term, tracking e12 term, input term, termination term, e11, e12, e12m];
``REW[i]`` = the task's reward of the period just run (the lanes' own reward, or with the
tracking terms capped at ``K_CAP`` and a diverging period costing ``K_PENALTY``:
:meth:`capri_gym.env.task.TaskOptions.period_reward`); ``COST[i]`` = the constraint
monitor's violations of the period just run (current, link speed, deflection:
:class:`capri_gym.env.task.ConstraintLimits`, computed here for every lane, from its action and
state columns); ``K`` = the constants ``K_*``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from capri_gym._jit import INLINE
from capri_gym.artefacts.pcg64 import draw_noise_native, seed_stream
from capri_gym.env.layout import NOBS, OBS_PREV, OBS_REF, OBS_Y, observation_bounds
from capri_gym.env.setup import EnvSetup
from capri_gym.env.task import SCALED_BOUND
from capri_gym.metrics import PAPER_ERR_UNIT
from capri_gym.sim.kernels import (
    A_IUNIT,
    A_POT_ON,
    A_TACH_ON,
    CID_EXTERNAL,
    NA,
    NONFINITE_STATE,
    NP,
    NS,
    NXI,
    OK,
    measure_once,
    period,
    reset_state,
)

__all__ = ["LaneBatch", "OUT_NAMES"]

I_K, I_POS, I_STATUS, I_ACTIVE = 0, 1, 2, 3
OUT_NAMES = ("reward", "reward_e11", "reward_e12", "reward_input", "reward_termination",
             "e11", "e12", "e12m")
NOUT = len(OUT_NAMES)
O_REW, O_R11, O_R12, O_RU, O_RT, O_E11, O_E12, O_E12M = range(NOUT)
# Columns of the lane array L: plant, artefacts, stage state, state, measurement, action, outputs.
L_P = 0
L_A = L_P + NP
L_S = L_A + NA
L_X = L_S + NS
L_Y = L_X + 6
L_U = L_Y + 6
L_OUT = L_U + 2
NL = L_OUT + NOUT
# Constants array K: settings, then the observation bounds.
K_SUBSTEPS, K_TS, K_MAXANG, K_MAXSPD, K_W11, K_W12, K_WU, K_WTERM, K_RECORD = range(9)
K_HIGH = 9
K_LIMITS = K_HIGH + NOBS  # current (2.4 A units), link speed (rad/s), deflection (rad)
K_CAP = K_LIMITS + 3  # cap of each tracking term per period (inf: uncapped, the lanes' reward)
K_PENALTY = K_CAP + 1  # reward of a diverging period under a cap (minus this)
NK = K_PENALTY + 1
NCOST = 3
FIRST_ROWS = 16  # noise rows drawn at a reset; later refills double up to the chunk
# Columns of a step's sums ACC: task reward, reward terms (e11, e12, input, termination),
# violations (current, speed, deflection), periods run.
ACC_REW, ACC_TERMS, ACC_COST, ACC_RAN = 0, 1, 5, 8
NACC = ACC_RAN + 1
# Trace columns (row k): e11, e12, e12m at t_k; Ic1, Ic2 of period k (A, before saturation).
NTR = 5
BAD_ACTION = -1


@njit(**INLINE)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True, nogil=True)
def _observe(L, i, r, K, obs):
    """The observation and the errors of the lane's state and measurement columns at t_k.

    Not inlined: reset and step share one compiled copy.
    """
    for j in range(6):
        obs[OBS_Y + j] = _clip(L[i, L_Y + j], -K[K_HIGH + OBS_Y + j], K[K_HIGH + OBS_Y + j])
    for j in range(2):
        for m in range(5):
            c = OBS_REF + 5 * j + m
            obs[c] = _clip(r[j, m], -K[K_HIGH + c], K[K_HIGH + c])
    obs[OBS_PREV] = _clip(L[i, L_U], -1.0, 1.0)
    obs[OBS_PREV + 1] = _clip(L[i, L_U + 1], -1.0, 1.0)
    L[i, L_OUT + O_E11] = L[i, L_X] - r[0, 0]
    L[i, L_OUT + O_E12] = L[i, L_X + 1] - r[1, 0]
    L[i, L_OUT + O_E12M] = L[i, L_Y + 1] - r[1, 0]


@njit(**INLINE)
def _record_errors(L, i, TR, k):
    TR[i, k, 0] = L[i, L_OUT + O_E11]
    TR[i, k, 1] = L[i, L_OUT + O_E12]
    TR[i, k, 2] = L[i, L_OUT + O_E12M]


@njit(**INLINE)
def _state(L, i, c):
    return (L[i, c], L[i, c + 1], L[i, c + 2], L[i, c + 3], L[i, c + 4], L[i, c + 5])


@njit(cache=True, nogil=True)
def _reset_lanes(L, IDX, XI, ref, K, OBS, TR, lanes, seeds, x0, plants, ST, FILL, run_seeds):
    """Start lanes ``lanes[m]`` at run seed ``seeds[m]``, state ``x0[m]`` and plant
    ``plants[m]`` (or ``plants[0]`` for every lane, if it has one row): seed their pot and tach
    streams (``ST[i]``, NumPy's streams 0 and 1 of the seed, :mod:`capri_gym.artefacts.pcg64`),
    draw their first :data:`FIRST_ROWS` noise rows, reset the stage memory, the outputs and the
    trace rows the last episode wrote, measure and observe t_0."""
    record = K[K_RECORD] != 0.0
    for m in range(lanes.shape[0]):
        i = lanes[m]
        run_seeds[i] = seeds[m]
        p = m if plants.shape[0] > 1 else 0
        for c in range(L_A - L_P):  # loops, not slice assignments: those compile numpy's
            L[i, L_P + c] = plants[p, c]  # broadcasting machinery, seconds of first compile
        for c in range(L_Y - L_X):
            L[i, L_X + c] = x0[m, c]
        if record:  # rows beyond the last episode's are still NaN
            for k in range(IDX[i, I_K] + 1):
                for c in range(TR.shape[2]):
                    TR[i, k, c] = math.nan
        seed_stream(run_seeds[i], 0, ST[i, 0])
        seed_stream(run_seeds[i], 1, ST[i, 1])
        FILL[i] = min(FIRST_ROWS, XI.shape[1])
        draw_noise_native(L[i, L_A + A_POT_ON] != 0.0, L[i, L_A + A_TACH_ON] != 0.0, ST[i, 0], ST[i, 1],
                          XI[i], 0, FILL[i])
        reset_state(L[i, L_S:L_X])
        L[i, L_U], L[i, L_U + 1] = 0.0, 0.0
        for c in range(NOUT):
            L[i, L_OUT + c] = 0.0
        y = measure_once(L[i, L_A:L_S], L[i, L_S:L_X], _state(L, i, L_X), XI[i], 0, K[K_TS])
        for j in range(6):
            L[i, L_Y + j] = y[j]
        _observe(L, i, ref[0], K, OBS[i])
        IDX[i, I_K], IDX[i, I_POS], IDX[i, I_STATUS], IDX[i, I_ACTIVE] = 0, 1, OK, 1
        if record:
            _record_errors(L, i, TR, 0)


@njit(cache=True, nogil=True)
def _refill_lane(L, IDX, XI, ST, FILL, i):
    """Lane i has used its ``FILL[i]`` noise rows (a period reads one): draw the next ones
    into the front of ``XI[i]``, twice as many as last time up to the chunk. Each stream is
    read in sequence, so the numbers are those of one long draw whatever the refill sizes:
    noise is drawn as the episode needs it, not at the reset."""
    FILL[i] = min(XI.shape[1], 2 * FILL[i])
    draw_noise_native(L[i, L_A + A_POT_ON] != 0.0, L[i, L_A + A_TACH_ON] != 0.0, ST[i, 0], ST[i, 1],
                      XI[i], 0, FILL[i])
    IDX[i, I_POS] = 0


@njit(**INLINE)
def _excess(v, limit):
    """max(|v| / limit - 1, 0): the violation of ``limit``, relative to it."""
    return max(abs(v) / limit - 1.0, 0.0)


@njit(**INLINE)
def _finite_cost(c):
    return c if math.isfinite(c) else SCALED_BOUND  # a diverged lane's violation, as the numpy form


@njit(**INLINE)
def _lane_cost(L, i, K, COST):
    """The constraint violations of lane i's action and state columns into ``COST[i]``."""
    cur, spd, defl = K[K_LIMITS], K[K_LIMITS + 1], K[K_LIMITS + 2]
    COST[i, 0] = _finite_cost(_excess(L[i, L_U], cur) + _excess(L[i, L_U + 1], cur))
    COST[i, 1] = _finite_cost(_excess(L[i, L_X + 3], spd) + _excess(L[i, L_X + 5], spd))
    COST[i, 2] = _finite_cost(_excess(L[i, L_X + 2] - L[i, L_X + 1], defl))


@njit(**INLINE)
def _lane_period(L, IDX, XI, ref, K, OBS, TR, REW, i, substeps, Ts, record, escale):
    """One control period of active lane i under its action columns: state, measurement,
    observation, outputs and the task's reward ``REW[i]``; the lane ends on divergence or at
    the last sample."""
    k = IDX[i, I_K]
    P, A, S = L[i, L_P:L_A], L[i, L_A:L_S], L[i, L_S:L_X]
    u1, u2 = L[i, L_U], L[i, L_U + 1]
    if record:
        TR[i, k, 3] = u1 * A[A_IUNIT]
        TR[i, k, 4] = u2 * A[A_IUNIT]
    pos = IDX[i, I_POS]
    code, x, y, _, _, _, _, _, _, _ = period(
        CID_EXTERNAL, P, P, P, P, A, S, _state(L, i, L_X), _state(L, i, L_Y), ref[k], u1, u2,
        XI[i], pos, substeps, Ts, K[K_MAXANG], K[K_MAXSPD])
    k += 1
    IDX[i, I_K], IDX[i, I_STATUS] = k, code
    if code == NONFINITE_STATE:  # the period kept the last finite state: keep its observation
        OBS[i, OBS_PREV] = _clip(u1, -1.0, 1.0)
        OBS[i, OBS_PREV + 1] = _clip(u2, -1.0, 1.0)
    else:
        for j in range(6):
            L[i, L_X + j] = x[j]
            L[i, L_Y + j] = y[j]
        IDX[i, I_POS] = pos + 1
        _observe(L, i, ref[k], K, OBS[i])
        if record and code == OK:
            _record_errors(L, i, TR, k)
    o = L_OUT
    emax = K[K_HIGH + OBS_Y]  # errors clipped (a diverging step only): finite rewards
    e11, e12 = _clip(L[i, o + O_E11], -emax, emax), _clip(L[i, o + O_E12], -emax, emax)
    c1, c2 = _clip(u1, -1.0, 1.0), _clip(u2, -1.0, 1.0)
    r11 = -K[K_W11] * e11 * e11 * escale
    r12 = -K[K_W12] * e12 * e12 * escale
    ru = -K[K_WU] * (c1 * c1 + c2 * c2)
    rt = -K[K_WTERM] if code != OK else 0.0
    L[i, o + O_R11], L[i, o + O_R12], L[i, o + O_RU], L[i, o + O_RT] = r11, r12, ru, rt
    L[i, o + O_REW] = r11 + r12 + ru + rt
    if K[K_CAP] == math.inf:
        REW[i] = L[i, o + O_REW]
    else:
        cap = K[K_CAP]
        REW[i] = max(r11, -cap) + max(r12, -cap) + ru - (K[K_PENALTY] if code != OK else 0.0)
    if code != OK or k == ref.shape[0] - 1:
        IDX[i, I_ACTIVE] = 0


@njit(cache=True, nogil=True)
def _step_lanes(L, IDX, XI, ref, K, OBS, TR, REW, COST, ACC, repeat, ST, FILL):
    """One env step of every active lane: up to ``repeat`` control periods under its action
    columns (units of A_IUNIT), stopping when the lane ends; then the constraint violations of
    every lane (its action and state columns) into COST.

    ``ACC[i]`` sums lane i's periods of this step, in period order: [task reward, the four
    reward terms, the three violations, periods run] (``ACC_*``; zero for a lane that did not
    run). A lane that has used its noise rows draws the next ones first (:func:`_refill_lane`).

    Returns BAD_ACTION (and changes nothing) if an active lane's action is not finite.
    """
    n = L.shape[0]
    for i in range(n):
        if IDX[i, I_ACTIVE] != 0 and not (math.isfinite(L[i, L_U]) and math.isfinite(L[i, L_U + 1])):
            return BAD_ACTION
    substeps, Ts = int(K[K_SUBSTEPS]), K[K_TS]
    record = K[K_RECORD] != 0.0
    escale = Ts / PAPER_ERR_UNIT
    for i in range(n):
        for c in range(ACC.shape[1]):
            ACC[i, c] = 0.0
        for _ in range(repeat):
            if IDX[i, I_ACTIVE] == 0:
                break
            if IDX[i, I_POS] >= FILL[i]:
                _refill_lane(L, IDX, XI, ST, FILL, i)
            _lane_period(L, IDX, XI, ref, K, OBS, TR, REW, i, substeps, Ts, record, escale)
            _lane_cost(L, i, K, COST)
            ACC[i, ACC_REW] += REW[i]
            for j in range(4):
                ACC[i, ACC_TERMS + j] += L[i, L_OUT + O_R11 + j]
            for j in range(NCOST):
                ACC[i, ACC_COST + j] += COST[i, j]
            ACC[i, ACC_RAN] += 1.0
        if ACC[i, ACC_RAN] == 0.0:  # a lane that did not run: its current violations
            _lane_cost(L, i, K, COST)
    return OK


class LaneBatch:
    """State, noise and traces of N lanes of one :class:`EnvSetup`.

    Parameters
    ----------
    n_lanes
        Number of lanes N.
    setup
        The env settings (artefacts, plants, sampling, reward weights).
    record_traces
        Keep the error and command traces the episode metrics need ((N, n+1, 5) floats).
    chunk
        Periods of noise drawn at once per lane.

    Attributes
    ----------
    P, A, S, X, Y, U, OUT
        (N, .) views of the lane array: true plant, artefacts, stage state, true state x(t_k),
        measurement y(t_k), action, outputs (``OUT_NAMES``).
    REW
        (N,) the task's reward of the last period (``K_CAP``, ``K_PENALTY``), of the lanes stepped.
    COST
        (N, 3) constraint violations of the last step (``task.CONSTRAINT_NAMES``), of every lane.
    OBS
        (N, NOBS) float32 observations.
    """

    def __init__(self, n_lanes: int, setup: EnvSetup, record_traces: bool = True, chunk: int = 1024):
        sim, n = setup.sim, setup.sim.n_steps
        self.setup, self.n_lanes, self.chunk, self.n_steps = setup, n_lanes, chunk, n
        self.L = np.zeros((n_lanes, NL))
        self.P, self.A, self.S = self.L[:, L_P:L_A], self.L[:, L_A:L_S], self.L[:, L_S:L_X]
        self.X, self.Y = self.L[:, L_X:L_Y], self.L[:, L_Y:L_U]
        self.U, self.OUT = self.L[:, L_U:L_OUT], self.L[:, L_OUT:NL]
        self.A[:] = setup.artefact_array()
        self.XI = np.zeros((n_lanes, chunk, NXI))
        self.IDX = np.zeros((n_lanes, 4), dtype=np.int64)
        self.OBS = np.zeros((n_lanes, NOBS), dtype=np.float32)
        self.REW = np.zeros(n_lanes)
        self.COST = np.zeros((n_lanes, NCOST))
        self.ACC = np.zeros((n_lanes, NACC))
        self.record_traces = record_traces
        self.TR = np.full((n_lanes, n + 1, NTR) if record_traces else (1, 1, NTR), np.nan)
        w, task = setup.weights, setup.task
        self.K = np.concatenate([
            [sim.substeps, sim.Ts, sim.max_angle, sim.max_speed, w.e11, w.e12, w.input,
             w.termination, float(record_traces)],
            observation_bounds(sim.max_angle, sim.max_speed).astype(float),
            [setup.task.limits.current, setup.task.limits.speed, setup.task.limits.deflection],
            [math.inf if task.cost_cap is None else task.cost_cap,
             task.termination_penalty(w, sim.n_steps)],
        ])
        self.ref = np.require(setup.samples, requirements=["C", "W"])
        self.run_seeds = np.zeros(n_lanes, dtype=np.uint64)
        self.ST = np.zeros((n_lanes, 2, 4), dtype=np.uint64)  # pot and tach PCG64 states
        self.FILL = np.zeros(n_lanes, dtype=np.int64)  # noise rows drawn ahead (XI[i, :FILL[i]])
        self._plant = None if setup.artefacts.mismatch is not None else setup.plant_arrays([0])
        assert self.K.shape[0] == NK

    # ---- episode control --------------------------------------------------------------
    def set_reference(self, ref: np.ndarray) -> None:
        """Use new (n+1, 2, 5) reference samples (for every lane)."""
        if ref.shape != self.ref.shape:
            raise ValueError(f"reference samples must have shape {self.ref.shape}, got {ref.shape}")
        self.ref = np.require(ref, dtype=float, requirements=["C", "W"])

    def reset(self, lanes: np.ndarray, run_seeds: np.ndarray, x0: np.ndarray) -> None:
        """Start new episodes on ``lanes`` with their run seeds and initial states (N_l, 6).

        Seeds, first noise chunk, stage memory and first observation are set by one compiled
        call (:func:`_reset_lanes`); a plant mismatch is drawn here, from the seed's third
        stream (:meth:`capri_gym.Scenario.plant_arrays`).
        """
        lanes = np.asarray(lanes, dtype=np.int64)
        seeds = np.asarray(run_seeds, dtype=np.uint64)
        plants = self._plant if self._plant is not None else self.setup.plant_arrays([int(s) for s in seeds])
        _reset_lanes(self.L, self.IDX, self.XI, self.ref, self.K, self.OBS, self.TR, lanes, seeds,
                     np.asarray(x0, dtype=np.float64), plants, self.ST, self.FILL, self.run_seeds)

    def step(self, repeat: int = 1) -> None:
        """Advance every active lane by up to ``repeat`` periods under the actions in ``U`` (N, 2);
        ``ACC`` holds the step's sums (``ACC_*``), ``OUT`` and ``REW`` the last period's.

        Raises
        ------
        ValueError
            If an active lane's action is not finite (nothing is changed).
        """
        if _step_lanes(self.L, self.IDX, self.XI, self.ref, self.K, self.OBS, self.TR, self.REW,
                       self.COST, self.ACC, repeat, self.ST, self.FILL) == BAD_ACTION:
            bad = self.U[~np.isfinite(self.U).all(axis=1)]
            raise ValueError(f"actions must be finite (current commands in units of 2.4 A), "
                             f"got {bad.tolist()}")

    # ---- views ------------------------------------------------------------------------
    @property
    def err(self) -> np.ndarray:
        """(N, n+1, 3) view: e11, e12 (true angles) and e12m (measured p12) at t_k (rad)."""
        return self.TR[:, :, :3]

    @property
    def cmd(self) -> np.ndarray:
        """(N, n, 2) view: computed current commands Ic1, Ic2 of periods 0..n-1 (A)."""
        return self.TR[:, :-1, 3:]

    @property
    def k(self) -> np.ndarray:
        """(N,) current sample index of each lane."""
        return self.IDX[:, I_K]

    @property
    def status(self) -> np.ndarray:
        """(N,) divergence code of each lane (``capri_gym.sim.core.REASONS``)."""
        return self.IDX[:, I_STATUS]

    @property
    def active(self) -> np.ndarray:
        """(N,) bool: the lane may be stepped (neither diverged nor at the time limit)."""
        return self.IDX[:, I_ACTIVE] != 0
