"""Compiled control laws of the seven paper controllers (capri-model.md section 8).

A law is ``law(g, o, Pb, y, r) -> signals``: ``g`` its gain vector in link-side SI (table
gains already converted by ``gain_scale``), ``o`` the option array (layout ``O_*``), ``Pb``
the controller's *belief* plant array (:func:`capri_gym.model.plant_array`), ``y`` the
measured 6-vector [p11, p12, p22, p11', p12', p22'] (tuple or array) and ``r`` the (2, 5)
reference block [p11d, p12d] x orders 0..4 at the current sample. It returns the ``NSIG``
signals of the ``SIG_*`` layout: link-side torques (N m), the controller's Lyapunov function
and the internal signals the checks of section 12 need (nan where undefined).

Each law declares the names of its gain vector, in the order of ``g``, with :func:`law`
beside its code; the registry (:mod:`capri_gym.controllers.registry`) checks them against
``configs/controllers.yaml`` and gives each law its id. Compiled callers reach a law through
:func:`capri_gym.controllers.dispatch.law_of`, which compiles only the law of a constant id.

The model-based laws take their accelerations from the model's own ``link_accel`` with the
belief array; only the 2x2 solve with D for the jerks is written here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

from numba import njit

from capri_gym._jit import INLINE
from capri_gym.model.dynamics import P_D11, P_D22, P_H, P_J22, P_K, cos_sin_of, link_accel

# Option array layout.
O_KC = 0          # C2: stiffness factor kc (N m/rad in controller units)
O_SPB_POS = 1     # SPB: 1 -> correction kp (p12 - p22) (as printed), 0 -> kp (p12' - p22')
O_C4_BASE_P12 = 2  # C4: 1 -> base of p22d = p12 (diverges), 0 -> p12d (default)
O_RIGID_J22 = 3   # SLI/SPB: 1 -> rigid joint-2 inertia d22 + J22 (default), 0 -> d22
O_GAIN_SCALE = 4  # the gain_scale in force (documentation of the run; laws use g in SI)
NO = 8

# Layout of the signal vector of _signals (nan where a controller has no such signal).
SIG_TAU1, SIG_TAU2, SIG_V = 0, 1, 2
SIG_P22D, SIG_DP22D, SIG_DDP22D = 3, 4, 5   # desired motor-2 angle and derivatives
SIG_S11, SIG_S12 = 6, 7                     # Slotine-Li link signals
SIG_AUX = 8                                 # C2: e2, C3: e2b, C4: s22
NSIG = 9
SIGNAL_NAMES = ("tau1", "tau2", "V", "p22d", "dp22d", "ddp22d", "s11", "s12", "aux")

_NAN = math.nan

_F = TypeVar("_F", bound=Callable)


def law(*gain_names: str) -> Callable[[_F], _F]:
    """Declare a compiled law's gain vector: ``@law("kp1", "kp2", ...)`` above ``@njit``.

    Parameters
    ----------
    *gain_names
        The names of ``g[0], g[1], ...`` as the law reads them; the controller's gain
        specification (``configs/controllers.yaml`` or the one given to
        :func:`capri_gym.controllers.register_controller`) must list the same names in the
        same order.

    Returns
    -------
    callable
        A decorator that stores the names on the law as ``gain_names`` and returns it.
    """
    if not gain_names or len(set(gain_names)) != len(gain_names) or \
            not all(isinstance(n, str) and n.isidentifier() for n in gain_names):
        raise ValueError(f"a law's gain names must be distinct identifiers, got {gain_names!r}")

    def declare(fn: _F) -> _F:
        fn.gain_names = tuple(gain_names)
        return fn

    return declare


# ---- shared building blocks ---------------------------------------------------------------
@njit(**INLINE)
def _sl_signals(lam, e, de, rd1, rd2):
    """Slotine-Li signals of one joint: (qr', qr'', s) from error e, e' and desired v, a."""
    return rd1 - lam * e, rd2 - lam * de, de + lam * e


@njit(**INLINE)
def _rigid_sl(d11, d22, hc, hs, v1, v2, qr1a, qr2a, qr1b, qr2b, s1, s2, kd1, kd2):
    """Rigid two-link Slotine-Li torques D qr'' + C qr' - diag(kd1, kd2) s.

    ``hc``/``hs`` = h cos/sin of (q2 - q1); v1, v2 the joint speeds; qr*a = qr', qr*b = qr''.
    Row 2 with d22 = the link inertia is Y of section 8.4.
    """
    tau1 = d11 * qr1b + hc * qr2b - hs * v2 * qr2a - kd1 * s1
    tau2 = hc * qr1b + d22 * qr2b + hs * v1 * qr1a - kd2 * s2
    return tau1, tau2


@njit(**INLINE)
def _solve_D(d11, d22, hc, b1, b2):
    """x = D^-1 b for D = [[d11, hc], [hc, d22]] (same arithmetic as ``link_accel``)."""
    inv_det = 1.0 / (d11 * d22 - hc * hc)
    return (d22 * b1 - hc * b2) * inv_det, (d11 * b2 - hc * b1) * inv_det


@njit(**INLINE)
def _link_energy(d11, d22, hc, s1, s2):
    """1/2 s^T D s (J for s in rad/s)."""
    return 0.5 * (d11 * s1 * s1 + 2.0 * hc * s1 * s2 + d22 * s2 * s2)


@njit(**INLINE)
def _flex_common(lam1, lam2, kd11, kd22, base_p12, Pb, y, r):
    """Section 8.4, shared by controllers 1-4.

    Returns (tau1, p22d, p22d', p22d'', s11, s12, s12', e12, V1) with V1 = 1/2 s1^T D s1;
    the accelerations and jerks are obtained by inverting the belief dynamics with the
    computed tau1 and the measured state. ``base_p12``: base of p22d is p12 (C1-C3) or p12d.
    """
    p11, p12, p22, v11, v12, v22 = y[0], y[1], y[2], y[3], y[4], y[5]
    d11, d22, h, k = Pb[P_D11], Pb[P_D22], Pb[P_H], Pb[P_K]
    e11, de11 = p11 - r[0, 0], v11 - r[0, 1]
    e12, de12 = p12 - r[1, 0], v12 - r[1, 1]
    q11a, q11b, s11 = _sl_signals(lam1, e11, de11, r[0, 1], r[0, 2])
    q12a, q12b, s12 = _sl_signals(lam2, e12, de12, r[1, 1], r[1, 2])
    phi = p12 - p11
    c, s = cos_sin_of(Pb, phi)
    hc, hs = h * c, h * s
    tau1, Y = _rigid_sl(d11, d22, hc, hs, v11, v12, q11a, q12a, q11b, q12b, s11, s12, kd11, kd22)
    # accelerations by inversion, then the third derivatives of the references
    a11, a12 = link_accel(Pb, p11, p12, p22, v11, v12, tau1)
    dphi = v12 - v11
    b11, b12 = a11 - r[0, 2], a12 - r[1, 2]          # e11'', e12''
    q11c, q12c = r[0, 3] - lam1 * b11, r[1, 3] - lam2 * b12
    ds11, ds12 = b11 + lam1 * de11, b12 + lam2 * de12
    dtau1 = (d11 * q11c - hs * dphi * q12b + hc * q12c - hc * dphi * v12 * q12a
             - hs * a12 * q12a - hs * v12 * q12b - kd11 * ds11)
    # jerks: D j = w' - D' a
    dw1 = dtau1 + hc * dphi * v12 * v12 + 2.0 * hs * v12 * a12
    dw2 = -hc * dphi * v11 * v11 - 2.0 * hs * v11 * a11 - k * (v12 - v22)
    j11, j12 = _solve_D(d11, d22, hc, dw1 + hs * dphi * a12, dw2 + hs * dphi * a11)
    q11d, q12d = r[0, 4] - lam1 * (j11 - r[0, 3]), r[1, 4] - lam2 * (j12 - r[1, 3])
    dds12 = (j12 - r[1, 3]) + lam2 * b12
    ddphi = a12 - a11
    dY = (-hs * dphi * q11b + hc * q11c + d22 * q12c + hc * dphi * v11 * q11a
          + hs * a11 * q11a + hs * v11 * q11b - kd22 * ds12)
    ddY = (-hc * dphi * dphi * q11b - hs * ddphi * q11b - 2.0 * hs * dphi * q11c
           + hc * q11d + d22 * q12d
           - hs * dphi * dphi * v11 * q11a + hc * ddphi * v11 * q11a
           + 2.0 * hc * dphi * a11 * q11a + 2.0 * hc * dphi * v11 * q11b
           + hs * j11 * q11a + 2.0 * hs * a11 * q11b + hs * v11 * q11c
           - kd22 * dds12)
    if base_p12:
        base, dbase, ddbase = p12, v12, a12
    else:
        base, dbase, ddbase = r[1, 0], r[1, 1], r[1, 2]
    V1 = _link_energy(d11, d22, hc, s11, s12)
    return tau1, base + Y / k, dbase + dY / k, ddbase + ddY / k, s11, s12, ds12, e12, V1


# ---- the seven laws: each returns the NSIG signals -------------------------------------------
@law("kp1", "kp2", "kd1", "kd2")
@njit(**INLINE)
def pd_law(g, o, Pb, y, r):
    """PD on the motor variables (8.1): g = [kp1, kp2, kd1, kd2]."""
    tau1 = -g[0] * (y[0] - r[0, 0]) - g[2] * (y[3] - r[0, 1])
    tau2 = -g[1] * (y[2] - r[1, 0]) - g[3] * (y[5] - r[1, 1])
    return tau1, tau2, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN


@njit(**INLINE)
def _rigid_joint2(o, Pb):
    """Joint-2 inertia of the rigid model of SLI/SPB (section 8.2 [CHOICE])."""
    return Pb[P_D22] + Pb[P_J22] if o[O_RIGID_J22] != 0.0 else Pb[P_D22]


@law("lam1", "lam2", "kd11", "kd22")
@njit(**INLINE)
def sli_law(g, o, Pb, y, r):
    """Slotine-Li on the motor variables q = (p11, p22) (8.2): g = [lam1, lam2, kd11, kd22]."""
    e1, de1 = y[0] - r[0, 0], y[3] - r[0, 1]
    e2, de2 = y[2] - r[1, 0], y[5] - r[1, 1]
    q1a, q1b, s1 = _sl_signals(g[0], e1, de1, r[0, 1], r[0, 2])
    q2a, q2b, s2 = _sl_signals(g[1], e2, de2, r[1, 1], r[1, 2])
    psi = y[2] - y[0]
    h = Pb[P_H]
    c, s = cos_sin_of(Pb, psi)
    tau1, tau2 = _rigid_sl(Pb[P_D11], _rigid_joint2(o, Pb), h * c, h * s,
                           y[3], y[5], q1a, q2a, q1b, q2b, s1, s2, g[2], g[3])
    return tau1, tau2, _NAN, _NAN, _NAN, _NAN, s1, s2, _NAN


@law("lam1", "lam2", "kp", "kd11", "kd22")
@njit(**INLINE)
def spb_law(g, o, Pb, y, r):
    """Singular-perturbation based (8.3): g = [lam1, lam2, kp, kd11, kd22]."""
    e1, de1 = y[0] - r[0, 0], y[3] - r[0, 1]
    e2, de2 = y[1] - r[1, 0], y[4] - r[1, 1]
    q1a, q1b, s1 = _sl_signals(g[0], e1, de1, r[0, 1], r[0, 2])
    q2a, q2b, s2 = _sl_signals(g[1], e2, de2, r[1, 1], r[1, 2])
    phi = y[1] - y[0]
    h = Pb[P_H]
    c, s = cos_sin_of(Pb, phi)
    tau1, tau2 = _rigid_sl(Pb[P_D11], _rigid_joint2(o, Pb), h * c, h * s,
                           y[3], y[4], q1a, q2a, q1b, q2b, s1, s2, g[3], g[4])
    if o[O_SPB_POS] != 0.0:
        tau2 += g[2] * (y[1] - y[2])
    else:
        tau2 += g[2] * (y[4] - y[5])
    return tau1, tau2, _NAN, _NAN, _NAN, _NAN, s1, s2, _NAN


@law("lam1", "lam2", "k1", "k2", "kd11", "kd22")
@njit(**INLINE)
def c1_law(g, o, Pb, y, r):
    """Cascade, Seibert-Suarez (8.5): g = [lam1, lam2, k1, k2, kd11, kd22].

    V = 1/2 s1^T D s1 + 1/2 J22 p~22'^2 + 1/2 k1 p~22^2 (cascade of V1 and the motor-error
    energy; it is not strictly non-increasing because of the coupling k s12 p~22).
    """
    tau1, p22d, dp22d, ddp22d, s11, s12, ds12, e12, V1 = _flex_common(
        g[0], g[1], g[4], g[5], True, Pb, y, r)
    pt, dpt = y[2] - p22d, y[5] - dp22d
    J22, k = Pb[P_J22], Pb[P_K]
    tau2 = J22 * ddp22d - g[3] * dpt - g[2] * pt + k * (y[2] - y[1])
    V = V1 + 0.5 * J22 * dpt * dpt + 0.5 * g[2] * pt * pt
    return tau1, tau2, V, p22d, dp22d, ddp22d, s11, s12, _NAN


@njit(**INLINE)
def _backstepping(g, kc, Pb, y, r):
    """Controllers 2 and 3 (8.6, 8.7): g = [lam1, lam2, lb2, lb3, kd11, kd22].

    tau2 = k (p22 - p12) + J22 [p22d'' - (lb2 + lb3) p~22' - (1 + lb2 lb3) p~22
    - kc (lb3 s12 + s12')]: C2 with its stiffness factor kc, C3 with kc = 1. Returns the
    section-8.4 signals with e2 = p~22' + lb2 p~22 + kc s12.
    """
    tau1, p22d, dp22d, ddp22d, s11, s12, ds12, e12, V1 = _flex_common(
        g[0], g[1], g[4], g[5], True, Pb, y, r)
    lb2, lb3 = g[2], g[3]
    pt, dpt = y[2] - p22d, y[5] - dp22d
    J22, k = Pb[P_J22], Pb[P_K]
    tau2 = k * (y[2] - y[1]) + J22 * (ddp22d - (lb2 + lb3) * dpt - (1.0 + lb2 * lb3) * pt
                                      - kc * (lb3 * s12 + ds12))
    return tau1, tau2, p22d, dp22d, ddp22d, s11, s12, pt, dpt + lb2 * pt + kc * s12, V1


@law("lam1", "lam2", "lb2", "lb3", "kd11", "kd22")
@njit(**INLINE)
def c2_law(g, o, Pb, y, r):
    """Backstepping (8.6), kc = o[O_KC].

    V = (kc/k) V1 + p~22^2/2 + e2^2/2 (controller units; kc/k = 1/gain_scale with the default
    kc), so that V' = -(kc/k)(kd11 s11^2 + kd22 s12^2) - lb2 p~22^2 - lb3 e2^2 for any kc.
    """
    kc = o[O_KC]
    tau1, tau2, p22d, dp22d, ddp22d, s11, s12, pt, e2, V1 = _backstepping(g, kc, Pb, y, r)
    V = (kc / Pb[P_K]) * V1 + 0.5 * pt * pt + 0.5 * e2 * e2
    return tau1, tau2, V, p22d, dp22d, ddp22d, s11, s12, e2


@law("lam1", "lam2", "lb2", "lb3", "kd11", "kd22")
@njit(**INLINE)
def c3_law(g, o, Pb, y, r):
    """Modified backstepping (8.7): C2's law with kc = 1.

    V = V1 + k p~22^2/2 + k e2b^2/2, e2b = p~22' + lb2 p~22 + s12.
    """
    tau1, tau2, p22d, dp22d, ddp22d, s11, s12, pt, e2b, V1 = _backstepping(g, 1.0, Pb, y, r)
    k = Pb[P_K]
    V = V1 + 0.5 * k * pt * pt + 0.5 * k * e2b * e2b
    return tau1, tau2, V, p22d, dp22d, ddp22d, s11, s12, e2b


@law("lam1", "lam2", "kd11", "kd22", "kd33")
@njit(**INLINE)
def c4_law(g, o, Pb, y, r):
    """Passivity / energy shaping (8.8): g = [lam1, lam2, kd11, kd22, kd33].

    V = 1/2 s1^T D s1 + 1/2 J22 s22^2 + 1/2 k (e12 - p~22)^2, s22 = p~22' + lam2 p~22.
    """
    tau1, p22d, dp22d, ddp22d, s11, s12, ds12, e12, V1 = _flex_common(
        g[0], g[1], g[2], g[3], o[O_C4_BASE_P12] != 0.0, Pb, y, r)
    lam2, kd33 = g[1], g[4]
    pt, dpt = y[2] - p22d, y[5] - dp22d
    J22, k = Pb[P_J22], Pb[P_K]
    s22 = dpt + lam2 * pt
    tau2 = J22 * (ddp22d - lam2 * dpt) + k * (p22d - r[1, 0]) - kd33 * s22
    dq = e12 - pt
    V = V1 + 0.5 * J22 * s22 * s22 + 0.5 * k * dq * dq
    return tau1, tau2, V, p22d, dp22d, ddp22d, s11, s12, s22
