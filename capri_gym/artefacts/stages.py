"""Compiled sensor and actuator stages of the Capri rig (capri-artefacts.md sections 2-3).

Every stage reads its parameters from one flat float64 array ``A`` (layout below, packed by
:meth:`capri_gym.artefacts.ArtefactConfig.to_array`) and keeps its memory in a per-lane
float64 state array ``S``. With every stage off the measurement is the exact state and the
actuator only clips the current: the nominal loop of the model specification.

Command convention: the actuator input ``u`` is the commanded current in units of the
nominal current limit (u = 1 <-> ``A[A_IUNIT]`` = 2.4 A), the Gymnasium action. A
controller's torque is converted with :func:`_command_from_torque`, so a controller driving
the env and the same controller inside the core pass through the same arithmetic.
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit, types
from numba.extending import overload

from capri_gym._jit import INLINE
from capri_gym._tuples import put_vector, vector_tuple, with_items
from capri_gym.model.trig import exp_poly


# ---- the layouts, declared once, by name --------------------------------------------------------
class Layout:
    """Offsets of a flat float64 layout, handed out in declaration order.

    Each ``field()`` is the next offset; a stage's fields are declared by name where the stage
    is (``A_TACH_G = ARTEFACTS.field()``), so a new stage adds its declarations and its compiled
    function, and the sizes (:data:`NA`, :data:`NS`), the starting state (:data:`S_START`)
    and the on/off fields (:data:`A_FLAGS`) follow. The kernels load and store the layouts
    with :mod:`capri_gym._tuples`, whose written-out code takes its length from the sizes.

    Example
    -------
    >>> L = Layout()
    >>> (L.field(), L.field(start=-1.0), L.size, L.start)
    (0, 1, 2, (0.0, -1.0))
    """

    def __init__(self) -> None:
        self._start: list[float] = []
        self._flags: list[int] = []

    def field(self, start: float = 0.0, flag: bool = False) -> int:
        """The next offset; ``start`` is the field's value in a fresh state, ``flag`` marks a
        stage's on/off switch (a compile-time constant of the lane kernels)."""
        self._start.append(float(start))
        if flag:
            self._flags.append(len(self._start) - 1)
        return len(self._start) - 1

    def channels(self, count: int, start: tuple[float, ...]) -> tuple[tuple[int, ...], ...]:
        """``count`` channels of ``len(start)`` fields each, channel by channel: the offsets of
        every channel's fields."""
        return tuple(tuple(self.field(v) for v in start) for _ in range(count))

    @property
    def size(self) -> int:
        """Number of fields."""
        return len(self._start)

    @property
    def start(self) -> tuple[float, ...]:
        """Every field's starting value, in layout order."""
        return tuple(self._start)

    @property
    def flags(self) -> tuple[int, ...]:
        """Offsets of the on/off fields, in layout order."""
        return tuple(self._flags)


# ---- the artefact array A: every stage's parameters --------------------------------------------
ARTEFACTS = Layout()
A_NKT = ARTEFACTS.field()          # N Kt: link-side torque per ampere (N m/A)
A_IUNIT = ARTEFACTS.field()        # current of u = 1 (A)
A_IMAX1 = ARTEFACTS.field()        # software current limit, joint 1 (A); inf = none
A_IMAX2 = ARTEFACTS.field()        # joint 2
A_DAC_ON = ARTEFACTS.field(flag=True)
A_DAC_STEP = ARTEFACTS.field()     # 2 I_fs / 2^bits (A)
A_DAC_LEVELS = ARTEFACTS.field()   # 2^(bits-1)
A_ENC_ON = ARTEFACTS.field(flag=True)
A_ENC_STEP = ARTEFACTS.field()     # link-side count (rad)
A_POT_ON = ARTEFACTS.field(flag=True)
A_POT_G = ARTEFACTS.field()        # V/rad
A_POT_SIGMA = ARTEFACTS.field()    # rad RMS
A_POT_STEP = ARTEFACTS.field()     # ADC step (V)
A_POT_LEVELS = ARTEFACTS.field()
A_POT_ABS = ARTEFACTS.field(flag=True)  # 1: absolute mounting
A_VEL_ON = ARTEFACTS.field(flag=True)   # estimate p12' from the measured p12 (else exact p12')
A_VEL_ALPHA = ARTEFACTS.field()    # low-pass coefficient, 1 = raw backward difference
A_TACH_ON = ARTEFACTS.field(flag=True)
A_TACH_G = ARTEFACTS.field()       # V per link rad/s
A_TACH_U = ARTEFACTS.field()       # range (V)
A_TACH_R = ARTEFACTS.field()       # multiplicative ripple RMS (-)
A_TACH_SA = ARTEFACTS.field()      # additive noise RMS (V)
A_TACH_CLIP = ARTEFACTS.field(flag=True)  # 1: clip at +-U, with burst
A_BURST_A = ARTEFACTS.field()      # V RMS
A_BURST_TAU = ARTEFACTS.field()    # s
A_BURST_NLEN = ARTEFACTS.field()   # samples
A_BURST_NMIN = ARTEFACTS.field()   # samples
A_TACH_STEP = ARTEFACTS.field()    # ADC step (V)
A_TACH_LEVELS = ARTEFACTS.field()
A_DELAY = ARTEFACTS.field()        # computation delay in integration substeps
NA = ARTEFACTS.size
"""Length of the artefact array."""
A_FLAGS = ARTEFACTS.flags
"""The fields that switch a stage on or off: compile-time constants of a lane kernel."""

LaneArtefacts = namedtuple("LaneArtefacts", [f"a{i}" for i in range(NA)])
"""An artefact array as a tuple (the lane kernels); its type picks libm's exp (:func:`exp_of`)."""
FastLaneArtefacts = namedtuple("FastLaneArtefacts", [f"a{i}" for i in range(NA)])
""":data:`LaneArtefacts` of the fast mode: the vectorisable exp of :mod:`capri_gym.model.trig`."""


def exp_of(A, x: float) -> float:
    """exp(x) in the mode of the artefact array A's type (libm; vector polynomial for a
    :data:`FastLaneArtefacts`)."""
    return math.exp(x)


@overload(exp_of, jit_options=INLINE)
def _exp_of_overload(A, x):
    if isinstance(A, types.NamedUniTuple) and A.instance_class is FastLaneArtefacts:
        return lambda A, x: exp_poly(x)
    return lambda A, x: math.exp(x)


# ---- the per-lane stage state S: every stage's memory -------------------------------------------
STAGE_MEMORY = Layout()
S_P12M_PREV = STAGE_MEMORY.field()  # the last measured p12 (rad)
S_V12M = STAGE_MEMORY.field()       # the p12' estimate (rad/s)
S_HAS_PREV = STAGE_MEMORY.field()   # 1 once a p12 has been measured
# tachometer channels 0 (p11') and 1 (p22'): saturated at the last sample, length of the
# saturated run (samples), samples since the burst began (-1: none)
(S_SAT, S_RUN, S_SINCE), (S_SAT1, S_RUN1, S_SINCE1) = STAGE_MEMORY.channels(2, start=(0.0, 0.0, -1.0))
S_TAU_PREV1 = STAGE_MEMORY.field()  # the previous period's applied torques (N m), for the delay
S_TAU_PREV2 = STAGE_MEMORY.field()
NS = STAGE_MEMORY.size
"""Length of the stage state."""
S_START = STAGE_MEMORY.start
"""The stage state of a fresh run (section 3): no history, tachometers unsaturated, no burst."""
S_MEASURE = (S_P12M_PREV, S_V12M, S_HAS_PREV, S_SAT, S_RUN, S_SINCE, S_SAT1, S_RUN1, S_SINCE1)
"""The memory that :func:`measure_stage` updates (the measurement chain's)."""
S_DELAY = (S_TAU_PREV1, S_TAU_PREV2)
"""The memory of the computation delay (the actuator's), updated by the period."""

# ---- layout of one period's noise block (a row of XI) ------------------------------------------
NXI = 7
"""Width of one period's noise block: [xi_pot, tach (2 channels x [ripple, additive, burst])]."""


@njit(**INLINE)
def draw_noise(pot_on, tach_on, gp, gt, XI, lo, hi):
    """Draw rows lo .. hi-1 of ``XI``: the next periods' noise blocks of a run (section 4).

    The noise routine of the ``pcg64`` noise (the ``philox`` noise computes its rows instead,
    :func:`capri_gym.artefacts.philox.philox_noise`): the core draws one row per period, the
    env a chunk of rows at once (``artefacts.noise_blocks``), from the run's pot stream ``gp``
    and tach stream ``gt`` in period order, so both see the same numbers. Column 0 is the pot
    block, columns 1-6 the tach block [p11' channel, p22' channel] x [ripple, additive, burst];
    a stage that is off (``pot_on``, ``tach_on`` false) leaves its columns at 0 and does not
    touch its stream.
    """
    for k in range(lo, hi):
        XI[k, 0] = gp.standard_normal() if pot_on else 0.0
        for j in range(1, NXI):
            XI[k, j] = gt.standard_normal() if tach_on else 0.0


@njit(cache=True, nogil=True)
def _reset_state(S):
    """Initial stage states (section 3): :data:`S_START`."""
    put_vector(S, 0, S_START)


@njit(**INLINE)
def _quantise(u, step, levels, bounded):
    """Mid-tread signed quantiser Q(u; L, b) with L = step, 2^(b-1) = levels."""
    q = math.floor(u / step + 0.5)
    if bounded:
        if q < -levels:
            q = -levels
        elif q > levels - 1.0:
            q = levels - 1.0
    return step * q


@njit(**INLINE)
def tach_channel(A, sat, run, since, v, xi0, xi1, xi2, Ts):
    """One tachometer channel, pure: link-side speed v (rad/s) -> (reading, sat, run, since).

    ``sat``, ``run``, ``since`` are the channel's memory (saturated at the last sample, length
    of the saturated run, samples since the burst began or -1); the updated memory is returned.
    Straight-line apart from selects, so that the lane kernels vectorise it.
    """
    G = A[A_TACH_G]
    U = A[A_TACH_U]
    u = G * v * (1.0 + A[A_TACH_R] * xi0) + A[A_TACH_SA] * xi1
    if A[A_TACH_CLIP] == 0.0:
        return _quantise(u, A[A_TACH_STEP], A[A_TACH_LEVELS], False) / G, sat, run, since
    is_sat = abs(u) >= U
    if sat != 0.0 and not is_sat and run >= A[A_BURST_NMIN]:
        since = 0.0
    elif since >= 0.0:
        since += 1.0
    run = run + 1.0 if is_sat else 0.0
    sat = 1.0 if is_sat else 0.0
    if 0.0 <= since < A[A_BURST_NLEN]:
        u += A[A_BURST_A] * exp_of(A, -since * Ts / A[A_BURST_TAU]) * xi2
    u = min(max(u, -U), U)
    return _quantise(u, A[A_TACH_STEP], A[A_TACH_LEVELS], True) / G, sat, run, since


@njit(**INLINE)
def measure_stage(A, s, x, xi, Ts):
    """Measured vector y of the true state x, pure: (y, s') from the stage memory s.

    Steps 2-5 of section 3: encoders, potentiometer (noise ``xi[0]``), p12' estimate,
    tachometers (``xi[1:7]`` = [p11' channel, p22' channel] x [ripple, additive, burst]).

    Parameters
    ----------
    A
        Artefact array (or tuple) of the ``A_*`` layout.
    s
        The stage memory, an ``NS``-tuple of the ``S_*`` layout.
    x
        True state 6-tuple (rad, rad/s).
    xi
        The period's noise block, a 7-tuple (or a row of ``NXI`` values).
    Ts
        Control period (s).

    Returns
    -------
    tuple
        (y, s'): y = (p11m, p12m, p22m, v11m, v12m, v22m) (rad, rad/s) and the updated
        memory (the computation-delay entries pass through).
    """
    p11, p12, p22, v11, v12, v22 = x
    p12m_prev, v12m, has_prev = s[S_P12M_PREV], s[S_V12M], s[S_HAS_PREV]
    if A[A_ENC_ON] != 0.0:
        st = A[A_ENC_STEP]
        p11m = st * math.floor(p11 / st + 0.5)
        p22m = st * math.floor(p22 / st + 0.5)
    else:
        p11m, p22m = p11, p22
    if A[A_POT_ON] != 0.0:
        G = A[A_POT_G]
        ang = p12 if A[A_POT_ABS] != 0.0 else p12 - p11
        phim = _quantise(G * (ang + A[A_POT_SIGMA] * xi[0]), A[A_POT_STEP],
                         A[A_POT_LEVELS], True) / G
        p12m = phim if A[A_POT_ABS] != 0.0 else p11m + phim
    else:
        p12m = p12
    if A[A_VEL_ON] != 0.0:
        d = (p12m - p12m_prev) / Ts if has_prev != 0.0 else 0.0
        v12m = v12m + A[A_VEL_ALPHA] * (d - v12m)
        p12m_prev = p12m
        has_prev = 1.0
        v12_out = v12m
    else:
        v12_out = v12
    sat0, run0, since0 = s[S_SAT], s[S_RUN], s[S_SINCE]
    sat1, run1, since1 = s[S_SAT1], s[S_RUN1], s[S_SINCE1]
    if A[A_TACH_ON] != 0.0:
        v11m, sat0, run0, since0 = tach_channel(A, sat0, run0, since0, v11, xi[1], xi[2], xi[3], Ts)
        v22m, sat1, run1, since1 = tach_channel(A, sat1, run1, since1, v22, xi[4], xi[5], xi[6], Ts)
    else:
        v11m, v22m = v11, v22
    s_new = with_items(s, S_MEASURE, (p12m_prev, v12m, has_prev, sat0, run0, since0, sat1, run1, since1))
    return (p11m, p12m, p22m, v11m, v12_out, v22m), s_new


@njit(**INLINE)
def load_state(S):
    """The stage memory array S as an ``NS``-tuple (for the pure stages)."""
    return vector_tuple(S, 0, NS)


@njit(**INLINE)
def store_state(S, s):
    """Write the ``NS``-tuple s into the stage memory array S."""
    put_vector(S, 0, s)


@njit(**INLINE)
def _measure(A, S, x, xi_pot, t0, t1, t2, t3, t4, t5, Ts):
    """:func:`measure_stage` on the stage memory array S (updated in place); returns y."""
    y, s = measure_stage(A, load_state(S), x, (xi_pot, t0, t1, t2, t3, t4, t5), Ts)
    store_state(S, s)
    return y


@njit(**INLINE)
def _command_from_torque(A, tau1, tau2):
    """Controller torque (N m, link side) -> actuator command u (units of A[A_IUNIT])."""
    scale = A[A_NKT] * A[A_IUNIT]
    return tau1 / scale, tau2 / scale


@njit(**INLINE)
def _actuate(A, u1, u2):
    """Software current limit and DAC (2.1, 2.6): command u -> applied torques (N m)."""
    i1 = min(max(u1 * A[A_IUNIT], -A[A_IMAX1]), A[A_IMAX1])
    i2 = min(max(u2 * A[A_IUNIT], -A[A_IMAX2]), A[A_IMAX2])
    if A[A_DAC_ON] != 0.0:
        i1 = _quantise(i1, A[A_DAC_STEP], A[A_DAC_LEVELS], True)
        i2 = _quantise(i2, A[A_DAC_STEP], A[A_DAC_LEVELS], True)
    return A[A_NKT] * i1, A[A_NKT] * i2
