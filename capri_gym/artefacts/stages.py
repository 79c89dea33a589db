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

from numba import njit

# ---- layout of the artefact array A -----------------------------------------------------------
A_NKT = 0        # N Kt: link-side torque per ampere (N m/A)
A_IUNIT = 1      # current of u = 1 (A)
A_IMAX1 = 2      # software current limit, joint 1 (A); inf = none
A_IMAX2 = 3      # joint 2
A_DAC_ON = 4
A_DAC_STEP = 5   # 2 I_fs / 2^bits (A)
A_DAC_LEVELS = 6  # 2^(bits-1)
A_ENC_ON = 7
A_ENC_STEP = 8   # link-side count (rad)
A_POT_ON = 9
A_POT_G = 10     # V/rad
A_POT_SIGMA = 11  # rad RMS
A_POT_STEP = 12  # ADC step (V)
A_POT_LEVELS = 13
A_POT_ABS = 14   # 1: absolute mounting
A_VEL_ON = 15    # estimate p12' from the measured p12 (else exact p12')
A_VEL_ALPHA = 16  # low-pass coefficient, 1 = raw backward difference
A_TACH_ON = 17
A_TACH_G = 18    # V per link rad/s
A_TACH_U = 19    # range (V)
A_TACH_R = 20    # multiplicative ripple RMS (-)
A_TACH_SA = 21   # additive noise RMS (V)
A_TACH_CLIP = 22  # 1: clip at +-U, with burst
A_BURST_A = 23   # V RMS
A_BURST_TAU = 24  # s
A_BURST_NLEN = 25  # samples
A_BURST_NMIN = 26  # samples
A_TACH_STEP = 27  # ADC step (V)
A_TACH_LEVELS = 28
A_DELAY = 29     # computation delay in integration substeps
NA = 30

# ---- layout of the per-lane stage state S -------------------------------------------------------
S_P12M_PREV = 0
S_V12M = 1
S_HAS_PREV = 2
S_SAT = 3        # channel c: S_SAT + 3 c
S_RUN = 4
S_SINCE = 5
S_TAU_PREV1 = 9
S_TAU_PREV2 = 10
NS = 11

# ---- layout of one period's noise block (a row of XI) ------------------------------------------
NXI = 7
"""Width of one period's noise block: [xi_pot, tach (2 channels x [ripple, additive, burst])]."""


@njit(cache=True, nogil=True, inline="always")
def draw_noise(pot_on, tach_on, gp, gt, XI, lo, hi):
    """Draw rows lo .. hi-1 of ``XI``: the next periods' noise blocks of a run (section 4).

    The one noise routine: the core draws one row per period, the env a chunk of rows at
    once (``artefacts.noise_blocks``), from the run's pot stream ``gp`` and tach stream ``gt``
    in period order, so both see the same numbers. Column 0 is the pot block, columns 1-6 the
    tach block [p11' channel, p22' channel] x [ripple, additive, burst]; a stage that is off
    (``pot_on``, ``tach_on`` false) leaves its columns at 0 and does not touch its stream.
    """
    for k in range(lo, hi):
        XI[k, 0] = gp.standard_normal() if pot_on else 0.0
        for j in range(1, NXI):
            XI[k, j] = gt.standard_normal() if tach_on else 0.0


@njit(cache=True, nogil=True)
def _reset_state(S):
    """Initial stage states (section 3): no history, tachometers unsaturated, no burst."""
    for i in range(NS):
        S[i] = 0.0
    S[S_SINCE] = -1.0
    S[S_SINCE + 3] = -1.0


@njit(cache=True, nogil=True, inline="always")
def _quantise(u, step, levels, bounded):
    """Mid-tread signed quantiser Q(u; L, b) with L = step, 2^(b-1) = levels."""
    q = math.floor(u / step + 0.5)
    if bounded:
        if q < -levels:
            q = -levels
        elif q > levels - 1.0:
            q = levels - 1.0
    return step * q


@njit(cache=True, nogil=True, inline="always")
def _tach_channel(A, S, c, v, xi0, xi1, xi2, Ts):
    """One tachometer channel c (0: p11', 1: p22'), link-side speed v (rad/s) -> reading."""
    G = A[A_TACH_G]
    U = A[A_TACH_U]
    u = G * v * (1.0 + A[A_TACH_R] * xi0) + A[A_TACH_SA] * xi1
    if A[A_TACH_CLIP] == 0.0:
        return _quantise(u, A[A_TACH_STEP], A[A_TACH_LEVELS], False) / G
    sat = abs(u) >= U
    o = 3 * c
    if S[S_SAT + o] != 0.0 and not sat and S[S_RUN + o] >= A[A_BURST_NMIN]:
        S[S_SINCE + o] = 0.0
    elif S[S_SINCE + o] >= 0.0:
        S[S_SINCE + o] += 1.0
    S[S_RUN + o] = S[S_RUN + o] + 1.0 if sat else 0.0
    S[S_SAT + o] = 1.0 if sat else 0.0
    n = S[S_SINCE + o]
    if 0.0 <= n < A[A_BURST_NLEN]:
        u += A[A_BURST_A] * math.exp(-n * Ts / A[A_BURST_TAU]) * xi2
    u = min(max(u, -U), U)
    return _quantise(u, A[A_TACH_STEP], A[A_TACH_LEVELS], True) / G


@njit(cache=True, nogil=True, inline="always")
def _measure(A, S, x, xi_pot, t0, t1, t2, t3, t4, t5, Ts):
    """Measured vector y = [p11m, p12m, p22m, v11m, v12m, v22m] of the true state x.

    Steps 2-5 of section 3: encoders, potentiometer (noise xi_pot), p12' estimate,
    tachometers (block t0..t5 = [p11' channel, p22' channel] x [ripple, additive, burst]).
    """
    p11, p12, p22, v11, v12, v22 = x
    if A[A_ENC_ON] != 0.0:
        st = A[A_ENC_STEP]
        p11m = st * math.floor(p11 / st + 0.5)
        p22m = st * math.floor(p22 / st + 0.5)
    else:
        p11m, p22m = p11, p22
    if A[A_POT_ON] != 0.0:
        G = A[A_POT_G]
        ang = p12 if A[A_POT_ABS] != 0.0 else p12 - p11
        phim = _quantise(G * (ang + A[A_POT_SIGMA] * xi_pot), A[A_POT_STEP],
                         A[A_POT_LEVELS], True) / G
        p12m = phim if A[A_POT_ABS] != 0.0 else p11m + phim
    else:
        p12m = p12
    if A[A_VEL_ON] != 0.0:
        d = (p12m - S[S_P12M_PREV]) / Ts if S[S_HAS_PREV] != 0.0 else 0.0
        S[S_V12M] = S[S_V12M] + A[A_VEL_ALPHA] * (d - S[S_V12M])
        S[S_P12M_PREV] = p12m
        S[S_HAS_PREV] = 1.0
        v12m = S[S_V12M]
    else:
        v12m = v12
    if A[A_TACH_ON] != 0.0:
        v11m = _tach_channel(A, S, 0, v11, t0, t1, t2, Ts)
        v22m = _tach_channel(A, S, 1, v22, t3, t4, t5, Ts)
    else:
        v11m, v22m = v11, v22
    return p11m, p12m, p22m, v11m, v12m, v22m


@njit(cache=True, nogil=True, inline="always")
def _command_from_torque(A, tau1, tau2):
    """Controller torque (N m, link side) -> actuator command u (units of A[A_IUNIT])."""
    scale = A[A_NKT] * A[A_IUNIT]
    return tau1 / scale, tau2 / scale


@njit(cache=True, nogil=True, inline="always")
def _actuate(A, u1, u2):
    """Software current limit and DAC (2.1, 2.6): command u -> applied torques (N m)."""
    i1 = min(max(u1 * A[A_IUNIT], -A[A_IMAX1]), A[A_IMAX1])
    i2 = min(max(u2 * A[A_IUNIT], -A[A_IMAX2]), A[A_IMAX2])
    if A[A_DAC_ON] != 0.0:
        i1 = _quantise(i1, A[A_DAC_STEP], A[A_DAC_LEVELS], True)
        i2 = _quantise(i2, A[A_DAC_STEP], A[A_DAC_LEVELS], True)
    return A[A_NKT] * i1, A[A_NKT] * i2
