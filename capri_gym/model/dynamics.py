"""Closed-form dynamics of the Capri arm (capri-model.md section 2), written once.

The compiled kernels (leading underscore) work on scalars and a flat parameter array
``P`` (layout below, built by :func:`plant_array`); the simulation core, the controllers
(with their *belief* parameters) and the public numpy functions all call these kernels.

State order: x = [p11, p12, p22, p11', p12', p22'] (rad, rad/s); p12 and p22 are absolute
angles in the base frame. Torques tau = [tau1, tau2] are link side (N m).
"""

from __future__ import annotations

import ctypes
import math
from collections import namedtuple
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from capri_gym._jit import INLINE, INLINE_GENERATED
from capri_gym.model.params import PlantParams
from capri_gym.model.trig import cos_sin_poly

__all__ = [
    "Friction",
    "plant_array",
    "accelerations",
    "energy",
    "inertia_matrix",
    "coriolis_matrix",
    "flexible_mode",
    "inverse_dynamics",
    "P_D11", "P_D22", "P_H", "P_J22", "P_K", "P_FRIC", "NP",
    "link_accel", "cos_sin", "cos_sin_of", "LanePlant", "FastLanePlant",
]

# Layout of the compiled parameter array P (float64).
P_D11, P_D22, P_H, P_J22, P_K = 0, 1, 2, 3, 4
P_FRIC = 5  # 1.0: motor friction on (then P_B1..P_VS2 are used)
P_B1, P_FC1, P_VS1, P_B2, P_FC2, P_VS2 = 6, 7, 8, 9, 10, 11
NP = 12


@dataclass(frozen=True)
class Friction:
    """Unmodelled motor friction f(v) = b v + Fc tanh(v / vs), link side, per chain.

    Attributes
    ----------
    b : (float, float)
        Viscous coefficients of chains 1 and 2 (N m s/rad).
    Fc : (float, float)
        Coulomb levels (N m).
    vs : (float, float)
        Regularisation speeds of the sign function (rad/s), > 0.
    """

    b: tuple[float, float] = (6.25e-3, 6.25e-3)
    Fc: tuple[float, float] = (0.25, 0.25)
    vs: tuple[float, float] = (0.01, 0.01)

    def __post_init__(self) -> None:
        for name in ("b", "Fc", "vs"):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ValueError(f"Friction.{name} must be two finite values >= 0, got {v!r}")
        if min(self.vs) <= 0:
            raise ValueError(f"Friction.vs must be > 0, got {self.vs!r}")


def plant_array(params: PlantParams, friction: Friction | None = None) -> np.ndarray:
    """Flat float64 parameter array of length ``NP`` for the compiled kernels."""
    P = np.zeros(NP)
    P[P_D11], P[P_D22], P[P_H] = params.d11, params.d22, params.h
    P[P_J22], P[P_K] = params.J22, params.k
    if friction is not None:
        P[P_FRIC] = 1.0
        P[P_B1], P[P_FC1], P[P_VS1] = friction.b[0], friction.Fc[0], friction.vs[0]
        P[P_B2], P[P_FC2], P[P_VS2] = friction.b[1], friction.Fc[1], friction.vs[1]
    return P


# ---- cos and sin in one libm call ----------------------------------------------------------
def _process_has_sincos() -> bool:
    # the JIT links against the symbols of this process (where Python has loaded libm), so
    # look there, not for a libm file; ctypes.util.find_library also ran ldconfig (4 ms)
    try:
        return hasattr(ctypes.CDLL(None), "sincos")
    except (OSError, TypeError):  # TypeError: no global symbol table (Windows)
        return False


HAS_SINCOS = _process_has_sincos()
"""Whether the process has the C library's ``sincos`` (glibc: yes; then compiled code calls it)."""


def cos_sin(x: float) -> tuple[float, float]:
    """(cos x, sin x). Compiled code calls libm's ``sincos`` where there is one.

    glibc's ``sincos`` returns the bits of its ``cos`` and ``sin``
    (tests/test_capri_gym/model/test_model.py checks it on a million angles) at the cost of
    about one of them: the RK4 period, with a sin and a cos per stage, takes 28 % less time
    (measured side by side, 2 substeps). LLVM fuses the two calls itself only in simple code,
    not in the inlined core.
    """
    return math.cos(x), math.sin(x)


@intrinsic
def _sincos(typingctx, x):
    """libm's ``sincos(x, &s, &c)`` as an expression returning (cos x, sin x)."""
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        d = llvm_ir.DoubleType()
        fnty = llvm_ir.FunctionType(llvm_ir.VoidType(), [d, d.as_pointer(), d.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "sincos")
        s_ptr, c_ptr = cgutils.alloca_once(builder, d), cgutils.alloca_once(builder, d)
        builder.call(fn, [args[0], s_ptr, c_ptr])
        return context.make_tuple(builder, signature.return_type,
                                  [builder.load(c_ptr), builder.load(s_ptr)])

    return sig, codegen


@overload(cos_sin, jit_options=INLINE)
def _cos_sin_overload(x):
    if HAS_SINCOS:
        return lambda x: _sincos(x)
    return lambda x: (math.cos(x), math.sin(x))


class LanePlant(NamedTuple):
    """A plant array as a tuple of floats (the ``P_*`` layout): how the lane kernels pass a
    lane's true or belief plant, so that no array is made per lane and per period.

    Its type also picks the trig of the model (:func:`cos_sin_of`): ``LanePlant`` the exact
    libm values, :class:`FastLanePlant` the vector polynomial.
    """

    d11: float
    d22: float
    h: float
    J22: float
    k: float
    fric: float
    b1: float
    fc1: float
    vs1: float
    b2: float
    fc2: float
    vs2: float


FastLanePlant = namedtuple("FastLanePlant", LanePlant._fields)
""":class:`LanePlant` of the ``fast`` trig mode (same fields)."""


assert LanePlant._fields[P_VS2] == "vs2" and len(LanePlant._fields) == NP


@intrinsic
def _llvm_sincos(typingctx, x):
    """LLVM's ``llvm.sincos`` intrinsic: (cos x, sin x).

    On a scalar it is the C library's ``sincos`` call; in a loop the vectoriser widens it to
    ``llvm.sincos.v4f64``, which the code generator scalarises into the same calls: the values
    are the libm ones bit for bit, and the arithmetic around them is vector code.
    """
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        d = llvm_ir.DoubleType()
        fnty = llvm_ir.FunctionType(llvm_ir.LiteralStructType([d, d]), [d])
        fn = builder.module.declare_intrinsic("llvm.sincos", [d], fnty)
        both = builder.call(fn, [args[0]])
        return context.make_tuple(builder, signature.return_type,
                                  [builder.extract_value(both, 1), builder.extract_value(both, 0)])

    return sig, codegen


def cos_sin_of(P, x: float) -> tuple[float, float]:
    """(cos x, sin x) in the trig mode of the plant P's type.

    A plant array (the scalar core) and a :class:`LanePlant` give the libm values (``sincos``);
    a :class:`FastLanePlant` gives the vectorisable polynomial of
    :func:`capri_gym.model.trig.cos_sin_poly`.
    """
    return math.cos(x), math.sin(x)


@overload(cos_sin_of, jit_options=INLINE)
def _cos_sin_of_overload(P, x):
    if isinstance(P, types.NamedUniTuple) and P.instance_class is FastLanePlant:
        return lambda P, x: cos_sin_poly(x)
    if isinstance(P, types.NamedUniTuple) and P.instance_class is LanePlant:
        return lambda P, x: _llvm_sincos(x)
    return lambda P, x: cos_sin(x)


# ---- compiled kernels ---------------------------------------------------------------------
@njit(**INLINE)
def link_accel(P, p11, p12, p22, v11, v12, tau1):
    """Link accelerations (p11'', p12'') from D a = w (section 2), rad/s^2.

    Compiled, inlined: the model-based control laws call it with their belief array.
    """
    c, s = cos_sin_of(P, p12 - p11)
    hc = P[P_H] * c
    hs = P[P_H] * s
    w1 = tau1 + hs * v12 * v12
    w2 = -hs * v11 * v11 - P[P_K] * (p12 - p22)
    inv_det = 1.0 / (P[P_D11] * P[P_D22] - hc * hc)
    a11 = (P[P_D22] * w1 - hc * w2) * inv_det
    a12 = (P[P_D11] * w2 - hc * w1) * inv_det
    return a11, a12


@njit(**INLINE)
def _accel(P, p11, p12, p22, v11, v12, v22, tau1, tau2):
    """Accelerations (p11'', p12'', p22'') for link-side torques, without friction."""
    a11, a12 = link_accel(P, p11, p12, p22, v11, v12, tau1)
    a22 = (tau2 + P[P_K] * (p12 - p22)) / P[P_J22]
    return a11, a12, a22


@njit(**INLINE)
def _rhs(P, x0, x1, x2, x3, x4, x5, tau1, tau2):
    """State derivative, with the motor friction of P when it is switched on."""
    if P[P_FRIC] != 0.0:
        tau1 = tau1 - (P[P_B1] * x3 + P[P_FC1] * math.tanh(x3 / P[P_VS1]))
        tau2 = tau2 - (P[P_B2] * x5 + P[P_FC2] * math.tanh(x5 / P[P_VS2]))
    a11, a12, a22 = _accel(P, x0, x1, x2, x3, x4, x5, tau1, tau2)
    return x3, x4, x5, a11, a12, a22


@njit(**INLINE)
def _rk4(P, x, tau1, tau2, dt):
    """One classical RK4 step of length dt (s) with torques held; x is a 6-tuple.

    The four stages are one loop with one call site of the right-hand side (when numba
    copied every call site's IR, one site instead of four cut a kernel's compile time by a
    quarter; the right-hand side is now typed once, :mod:`capri_gym._jit`). The arithmetic is
    that of the four written-out stages, bit for bit.
    """
    x0, x1, x2, x3, x4, x5 = x
    k0 = k1 = k2 = k3 = k4 = k5 = 0.0  # slope of the previous stage
    s0 = s1 = s2 = s3 = s4 = s5 = 0.0  # weighted sum of the slopes
    h2 = 0.5 * dt
    for a, w in ((0.0, 1.0), (h2, 2.0), (h2, 2.0), (dt, 1.0)):
        k0, k1, k2, k3, k4, k5 = _rhs(P, x0 + a * k0, x1 + a * k1, x2 + a * k2, x3 + a * k3,
                                      x4 + a * k4, x5 + a * k5, tau1, tau2)
        s0, s1, s2 = s0 + w * k0, s1 + w * k1, s2 + w * k2
        s3, s4, s5 = s3 + w * k3, s4 + w * k4, s5 + w * k5
    d6 = dt / 6.0
    return x0 + d6 * s0, x1 + d6 * s1, x2 + d6 * s2, x3 + d6 * s3, x4 + d6 * s4, x5 + d6 * s5


def _integrate_period(P, x, tau_prev1, tau_prev2, tau1, tau2, n_delay, substeps, Ts):
    """Integrate one control period Ts with ``substeps`` RK4 steps (zero-order hold).

    Substeps j < n_delay use the previous applied torque (computation delay), the others
    the new one. With runtime ``substeps`` it is a loop with one call site of :func:`_rk4`
    (for the compile time); where ``substeps`` and ``n_delay`` are compile-time constants (the
    lane kernels) the substeps are written out, which the loop vectoriser needs. The
    arithmetic is the same either way.
    """
    dt = Ts / substeps
    for j in range(substeps):
        t1, t2 = (tau_prev1, tau_prev2) if j < n_delay else (tau1, tau2)
        x = _rk4(P, x, t1, t2, dt)
    return x

_WRITTEN_OUT: dict[tuple[int, int], object] = {}
_RK4_STAGES = (("0.0", "1.0"), ("h2", "2.0"), ("h2", "2.0"), ("dt", "1.0"))
"""(a, w) of the four stages of :func:`_rk4`, as source text for :func:`_written_out`."""


def _written_out(substeps: int, n_delay: int):
    """:func:`_integrate_period` with its substeps and the RK4 stages of :func:`_rk4` written
    out (generated once per pair): the same operations on the same values, in straight-line
    code. LLVM unrolls the stage loop itself only while the right-hand side is small (with
    libm's sincos, not with the inlined vector polynomial of the fast trig)."""
    key = (substeps, n_delay)
    if key not in _WRITTEN_OUT:
        lines = ["def integrate(P, x, tau_prev1, tau_prev2, tau1, tau2, n_delay, substeps, Ts):",
                 "    dt = Ts / substeps",
                 "    h2 = 0.5 * dt",
                 "    d6 = dt / 6.0",
                 "    x0, x1, x2, x3, x4, x5 = x"]
        for j in range(substeps):
            t1, t2 = ("tau_prev1", "tau_prev2") if j < n_delay else ("tau1", "tau2")
            lines += ["    k0 = k1 = k2 = k3 = k4 = k5 = 0.0",
                      "    s0 = s1 = s2 = s3 = s4 = s5 = 0.0"]
            for a, w in _RK4_STAGES:
                lines += [f"    a, w = {a}, {w}",
                          "    k0, k1, k2, k3, k4, k5 = _rhs(P, x0 + a * k0, x1 + a * k1, "
                          f"x2 + a * k2, x3 + a * k3, x4 + a * k4, x5 + a * k5, {t1}, {t2})",
                          "    s0, s1, s2 = s0 + w * k0, s1 + w * k1, s2 + w * k2",
                          "    s3, s4, s5 = s3 + w * k3, s4 + w * k4, s5 + w * k5"]
            lines.append("    x0, x1, x2, x3, x4, x5 = (x0 + d6 * s0, x1 + d6 * s1, x2 + d6 * s2, "
                         "x3 + d6 * s3, x4 + d6 * s4, x5 + d6 * s5)")
        lines.append("    return x0, x1, x2, x3, x4, x5")
        scope: dict = {"_rhs": _rhs}
        exec("\n".join(lines), scope)  # noqa: S102 - generated from two integers
        _WRITTEN_OUT[key] = scope["integrate"]
    return _WRITTEN_OUT[key]


@overload(_integrate_period, prefer_literal=True, jit_options=INLINE_GENERATED)
def _integrate_period_overload(P, x, tau_prev1, tau_prev2, tau1, tau2, n_delay, substeps, Ts):
    if isinstance(substeps, types.IntegerLiteral) and isinstance(n_delay, types.IntegerLiteral):
        return _written_out(substeps.literal_value, n_delay.literal_value)
    return _integrate_period  # runtime substeps: the loop above, compiled as it is


@njit(**INLINE)
def _energy(P, x0, x1, x2, x3, x4, x5):
    """Total energy E = 1/2 p1'^T D p1' + 1/2 J22 p22'^2 + 1/2 k (p12 - p22)^2 (J)."""
    hc = P[P_H] * math.cos(x1 - x0)
    kin = 0.5 * (P[P_D11] * x3 * x3 + 2.0 * hc * x3 * x4 + P[P_D22] * x4 * x4)
    dq = x1 - x2
    return kin + 0.5 * P[P_J22] * x5 * x5 + 0.5 * P[P_K] * dq * dq


@njit(cache=True)
def _accel_many(P, X, T, out):
    for i in range(X.shape[0]):
        a11, a12, a22 = _accel(P, X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5],
                               T[i, 0], T[i, 1])
        out[i, 0], out[i, 1], out[i, 2] = a11, a12, a22


@njit(cache=True)
def _energy_many(P, X, out):
    for i in range(X.shape[0]):
        out[i] = _energy(P, X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5])


# ---- public numpy front ends -----------------------------------------------------------------
def _as_last_dim(a: np.ndarray | list, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def accelerations(params: PlantParams, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Accelerations of p11, p12, p22 (rad/s^2).

    Parameters
    ----------
    params
        Plant parameters.
    x
        States, shape (..., 6): [p11, p12, p22, p11', p12', p22'] (rad, rad/s).
    tau
        Link-side torques, shape (..., 2) with the same leading shape as ``x`` (N m).

    Returns
    -------
    numpy.ndarray
        Shape (..., 3): [p11'', p12'', p22''].
    """
    x = _as_last_dim(x, 6, "x")
    tau = _as_last_dim(tau, 2, "tau")
    if x.shape[:-1] != tau.shape[:-1]:
        raise ValueError(f"x {x.shape} and tau {tau.shape} must share their leading shape")
    X = np.ascontiguousarray(x.reshape(-1, 6))
    out = np.empty((X.shape[0], 3))
    _accel_many(plant_array(params), X, np.ascontiguousarray(tau.reshape(-1, 2)), out)
    return out.reshape(x.shape[:-1] + (3,))


def energy(params: PlantParams, x: np.ndarray) -> np.ndarray:
    """Total mechanical energy (J) of states of shape (..., 6); returns shape (...)."""
    x = _as_last_dim(x, 6, "x")
    X = np.ascontiguousarray(x.reshape(-1, 6))
    out = np.empty(X.shape[0])
    _energy_many(plant_array(params), X, out)
    return out.reshape(x.shape[:-1])


def inertia_matrix(params: PlantParams, p1: np.ndarray) -> np.ndarray:
    """D(p1) of section 2 for link angles p1 = [p11, p12], shape (..., 2) -> (..., 2, 2)."""
    p1 = _as_last_dim(p1, 2, "p1")
    hc = params.h * np.cos(p1[..., 1] - p1[..., 0])
    D = np.empty(p1.shape[:-1] + (2, 2))
    D[..., 0, 0], D[..., 1, 1] = params.d11, params.d22
    D[..., 0, 1] = D[..., 1, 0] = hc
    return D


def coriolis_matrix(params: PlantParams, p1: np.ndarray, p1dot: np.ndarray) -> np.ndarray:
    """C(p1, p1') of section 2 (Christoffel form), shape (..., 2, 2), N m s/rad."""
    p1 = _as_last_dim(p1, 2, "p1")
    p1dot = _as_last_dim(p1dot, 2, "p1dot")
    hs = params.h * np.sin(p1[..., 1] - p1[..., 0])
    C = np.zeros(np.broadcast_shapes(p1.shape, p1dot.shape)[:-1] + (2, 2))
    C[..., 0, 1] = -hs * p1dot[..., 1]
    C[..., 1, 0] = hs * p1dot[..., 0]
    return C


def flexible_mode(params: PlantParams, phi: float = 0.0) -> float:
    """Natural frequency of the flexible mode linearised at rest and relative angle phi.

    omega^2 = k (1/d22* + 1/J22) with d22* = d22 - h^2 cos^2(phi) / d11 (section 4).

    Returns
    -------
    float
        rad/s.
    """
    d22s = params.d22 - params.h**2 * math.cos(phi) ** 2 / params.d11
    return math.sqrt(params.k * (1.0 / d22s + 1.0 / params.J22))


def inverse_dynamics(params: PlantParams, p1d: np.ndarray) -> dict[str, np.ndarray]:
    """Exact feed-forward along a desired link motion (the plant is flat in p1).

    Parameters
    ----------
    params
        Plant parameters.
    p1d
        Desired link angles and derivatives, shape (2, >=5, ...): [p11d, p12d] x orders 0..4
        (rad, rad/s, ...), as returned by a reference of :mod:`capri_gym.trajectories`.

    Returns
    -------
    dict
        ``tau`` (2, ...) link-side torques (N m); ``p22`` (3, ...) motor-2 angle and its first
        two derivatives along the motion (rad, rad/s, rad/s^2).
    """
    p1d = np.asarray(p1d, dtype=float)
    if p1d.ndim < 2 or p1d.shape[0] != 2 or p1d.shape[1] < 5:
        raise ValueError(f"p1d must have shape (2, >=5, ...), got {p1d.shape}")
    (q1, v1, a1, j1, s1), (q2, v2, a2, j2, s2) = p1d[0, :5], p1d[1, :5]
    h, d11, d22, k, J22 = params.h, params.d11, params.d22, params.k, params.J22
    phi, dphi, ddphi = q2 - q1, v2 - v1, a2 - a1
    c, s = np.cos(phi), np.sin(phi)
    tau1 = d11 * a1 + h * c * a2 - h * s * v2**2
    Y = h * c * a1 + d22 * a2 + h * s * v1**2
    dY = -h * s * dphi * a1 + h * c * j1 + d22 * j2 + h * c * dphi * v1**2 + 2 * h * s * v1 * a1
    ddY = (
        -h * c * dphi**2 * a1 - h * s * ddphi * a1 - 2 * h * s * dphi * j1
        + h * c * s1 + d22 * s2
        - h * s * dphi**2 * v1**2 + h * c * ddphi * v1**2 + 4 * h * c * dphi * v1 * a1
        + 2 * h * s * a1**2 + 2 * h * s * v1 * j1
    )
    p22 = np.stack([q2 + Y / k, v2 + dY / k, a2 + ddY / k])
    tau2 = J22 * p22[2] + Y
    return {"tau": np.stack([tau1, tau2]), "p22": p22}
