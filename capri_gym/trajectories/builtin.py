"""The paper's trajectories 1, 2 and 3 (capri-model.md section 7), closed form.

Trajectories 1 and 2 are sines of a phase theta(t) whose frequency ramps up as
f(t) = omega (1 - e^{-a t})^4:

    traj 1:  p12d = A sin(theta),         p11d = -p12d
    traj 2:  p12d = A2 sin(2 theta),      p11d = A sin(theta)

with theta = f(t) t (``phase="literal"``, default) or theta = int_0^t f (``"integral"``).
Trajectory 3 is a square wave g (amplitude A, period P, +A first) through the filter
(b/(s+b))^n, at rest at t = 0: p12d = sum_j Delta_j S(t - t_j), t_j = j P/2, p11d = -p12d,
with S the Erlang step response. For n = 1 (the printed filter) the derivatives are the
right derivatives of the pieces; the impulses at the switching instants are ignored.

All derivatives are closed form and vectorised over t; before t = 0 every reference is
at rest (all orders 0). Option defaults live in ``configs/trajectories.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from dataclasses import dataclass
from functools import cache
from typing import Any, ClassVar

import numpy as np
from numba import njit
from scipy.special import gammainc

from capri_gym.trajectories.base import (
    ClosedFormReference,
    check_choice,
    check_int,
    check_real,
)

__all__ = [
    "Trajectory1",
    "Trajectory2",
    "Trajectory3",
    "PHASES",
    "SQUARES",
    "ramp_derivatives",
    "theta_derivatives",
    "sin_derivatives",
    "erlang_step_derivatives",
]

PHASES = ("literal", "integral")
SQUARES = ("symmetric", "offset")
_RAMP_COEFFS = (1, -4, 6, -4, 1)  # (1 - v)^4 = sum_j c_j v^j, v = e^{-a t}


# ---- trajectories 1 and 2: the ramped phase and sin of it ------------------------------
@cache
def _ramp_polynomials(orders: int) -> tuple[dict[tuple[int, int], int], ...]:
    """d^m/dt^m (u^4) / a^m as {(p, q): c} meaning sum c u^p v^q; u = 1 - e^{-at}, v = e^{-at}.

    Uses d/dt (u^p v^q) = a (p u^{p-1} v^{q+1} - q u^p v^q). Every term is a product of
    non-negative factors, so small t (u -> 0) and large t (v -> 0) lose no precision.
    """
    polys = [{(4, 0): 1}]
    for _ in range(1, orders):
        new: defaultdict[tuple[int, int], int] = defaultdict(int)
        for (p, q), c in polys[-1].items():
            if p:
                new[(p - 1, q + 1)] += c * p
            if q:
                new[(p, q)] -= c * q
        polys.append({key: c for key, c in new.items() if c})
    return tuple(polys)


@njit(cache=True, nogil=True)
def _c_library(kind: int, x: np.ndarray, p: float) -> np.ndarray:
    """exp (kind 0), expm1 (1) or pow(., p) (2) of each element of the 1-D x, one C-library
    call per element (a compiled ``math`` call is the C library's, even in a vectorised loop)."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        if kind == 0:
            out[i] = math.exp(x[i])
        elif kind == 1:
            out[i] = math.expm1(x[i])
        else:
            out[i] = math.pow(x[i], p)
    return out


def libm(name: str, x: np.ndarray, p: float = 0.0) -> np.ndarray:
    """``exp``, ``expm1`` or ``pow`` (to the power p) of the C library, elementwise on x.

    NumPy's ``exp``, ``expm1`` and ``**`` dispatch on AVX-512 hosts to vector code that differs
    from the C library in the last bit (on AVX2 hosts they are the C library's): the reference
    samples, hence every result, would depend on the host. Through the C library they do not.
    """
    x = np.ascontiguousarray(x, dtype=float)
    return _c_library(("exp", "expm1", "pow").index(name), x.ravel(), float(p)).reshape(x.shape)


def power(x: np.ndarray, p: int) -> np.ndarray:
    """x ** p for an integer p >= 0 as NumPy computes it on an AVX2 host, on any host: its
    fast paths (p = 0, 1, 2: ones, x, x * x), else the C library's ``pow`` (:func:`libm`)."""
    x = np.asarray(x, dtype=float)
    if p == 0:
        return np.ones_like(x)
    if p == 1:
        return x.copy()
    if p == 2:
        return x * x
    return libm("pow", x, p)


def ramp_derivatives(t: np.ndarray, a: float, omega: float, orders: int) -> np.ndarray:
    """Derivatives 0..orders-1 of f(t) = omega (1 - e^{-a t})^4.

    Returns
    -------
    numpy.ndarray
        Shape ``(orders, *t.shape)``; rad/s, rad/s^2, ...
    """
    u = -libm("expm1", -a * t)
    v = libm("exp", -a * t)
    u_pow = [power(u, p) for p in range(5)]
    v_pow = [power(v, q) for q in range(orders)]
    out = np.zeros((orders,) + t.shape)
    for m, poly in enumerate(_ramp_polynomials(orders)):
        for (p, q), c in poly.items():
            out[m] += c * u_pow[p] * v_pow[q]
        out[m] *= omega * a**m
    return out


def theta_derivatives(t: np.ndarray, phase: str, a: float, omega: float, orders: int) -> np.ndarray:
    """Derivatives 0..orders-1 of the phase theta(t) (rad, rad/s, ...), 0 for t < 0.

    ``"literal"``: theta = f t, theta^(m) = f^(m) t + m f^(m-1).
    ``"integral"``: theta = int_0^t f, theta^(m) = f^(m-1).
    """
    tc = np.maximum(t, 0.0)
    th = np.empty((orders,) + t.shape)
    if phase == "literal":
        f = ramp_derivatives(tc, a, omega, orders)
        th[0] = f[0] * tc
        for m in range(1, orders):
            th[m] = f[m] * tc + m * f[m - 1]
    else:
        f = ramp_derivatives(tc, a, omega, orders - 1)
        th[0] = tc + sum(c * -libm("expm1", -j * a * tc) / (j * a)
                         for j, c in enumerate(_RAMP_COEFFS) if j)
        th[0] *= omega
        th[1:] = f
    return th * (t >= 0.0)


def sin_derivatives(theta: np.ndarray) -> np.ndarray:
    """Derivatives of sin(theta(t)) from those of theta (Faa di Bruno, Bell polynomials).

    Parameters
    ----------
    theta
        Shape ``(orders, ...)``: theta and its derivatives 0..orders-1 (rad, rad/s, ...).

    Returns
    -------
    numpy.ndarray
        Same shape: sin(theta) and its time derivatives (1/s^m).
    """
    s, c = np.sin(theta[0]), np.cos(theta[0])
    dsin = (s, c, -s, -c)  # sin^(k) = dsin[k % 4]
    bell = {(0, 0): np.ones_like(s)}
    out = np.zeros_like(theta)
    out[0] = s
    for m in range(1, theta.shape[0]):
        for k in range(1, m + 1):
            bell[m, k] = sum(
                math.comb(m - 1, i - 1) * theta[i] * bell[m - i, k - 1]
                for i in range(1, m - k + 2)
                if (m - i, k - 1) in bell
            )
            out[m] += dsin[k % 4] * bell[m, k]
    return out


@dataclass(frozen=True, kw_only=True)
class _RampedSine(ClosedFormReference):
    """Common part of trajectories 1 and 2: the ramped phase theta(t)."""

    phase: str
    a: float
    omega: float
    amplitude: float
    trajectory: ClassVar[str] = ""

    def __post_init__(self) -> None:
        check_choice(self.phase, "phase", PHASES)
        object.__setattr__(self, "a", check_real(self.a, "a", "1/s", positive=True))
        object.__setattr__(self, "omega", check_real(self.omega, "omega", "rad/s"))
        object.__setattr__(self, "amplitude", check_real(self.amplitude, "amplitude", "rad"))

    @property
    def name(self) -> str:
        """``"traj1"`` or ``"traj2"``."""
        return f"traj{self.trajectory}"

    def describe(self) -> dict[str, Any]:
        """``{"trajectory": "1"|"2", <options>}``; ``make_reference(**)`` rebuilds it."""
        return {"trajectory": self.trajectory, **dataclasses.asdict(self)}

    def _theta(self, t: np.ndarray) -> np.ndarray:
        return theta_derivatives(t, self.phase, self.a, self.omega, self.orders)


@dataclass(frozen=True, kw_only=True)
class Trajectory1(_RampedSine):
    """Trajectory 1: p12d = amplitude sin(theta), p11d = -p12d (rad).

    Parameters
    ----------
    phase
        ``"literal"`` (theta = f t) or ``"integral"`` (theta = int_0^t f).
    a
        Ramp rate of f (1/s), > 0.
    omega
        Final frequency of f (rad/s).
    amplitude
        Amplitude of p12d (rad).
    """

    trajectory: ClassVar[str] = "1"

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        p12 = self.amplitude * sin_derivatives(self._theta(t))
        return np.stack([-p12, p12])


@dataclass(frozen=True, kw_only=True)
class Trajectory2(_RampedSine):
    """Trajectory 2: p12d = amplitude2 sin(2 theta), p11d = amplitude sin(theta) (rad).

    Parameters are those of :class:`Trajectory1`, with ``amplitude`` the amplitude of
    p11d (0.8 rad in the paper) and ``amplitude2`` that of p12d (0.4 rad).
    """

    amplitude2: float
    trajectory: ClassVar[str] = "2"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "amplitude2", check_real(self.amplitude2, "amplitude2", "rad"))

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        theta = self._theta(t)
        p11 = self.amplitude * sin_derivatives(theta)
        p12 = self.amplitude2 * sin_derivatives(2.0 * theta)
        return np.stack([p11, p12])


# ---- trajectory 3: filtered square wave ------------------------------------------------
def erlang_step_derivatives(tau: np.ndarray, n: int, b: float, orders: int) -> np.ndarray:
    """Step response S of (b/(s+b))^n and its right derivatives 0..orders-1, 0 for tau < 0.

    S(tau) = 1 - e^{-x} sum_{i<n} x^i/i!, x = b tau, and for m >= 1
    S^(m)(tau) = b^m e^{-x} sum_{i=0}^{min(m-1, n-1)} C(m-1, i) (-1)^(m-1-i) x^(n-1-i)/(n-1-i)!
    (the (m-1)-th derivative of the Erlang density). Units 1, 1/s, 1/s^2, ...
    """
    on = tau >= 0.0
    x = b * np.where(on, tau, 0.0)
    e = libm("exp", -x)
    scaled = [power(x, i) / math.factorial(i) for i in range(n)]  # x^i / i!
    out = np.empty((orders,) + tau.shape)
    out[0] = gammainc(n, x)
    for m in range(1, orders):
        k = m - 1
        acc = sum(math.comb(k, i) * (-1) ** (k - i) * scaled[n - 1 - i] for i in range(min(k, n - 1) + 1))
        out[m] = b**m * e * acc
    return np.where(on, out, 0.0)


@dataclass(frozen=True, kw_only=True)
class Trajectory3(ClosedFormReference):
    """Trajectory 3: p12d = (b/(s+b))^n applied to a square wave, p11d = -p12d (rad).

    Parameters
    ----------
    square
        ``"symmetric"``: +amplitude on [0, P/2), -amplitude on [P/2, P), ... (steps of
        2 amplitude); ``"offset"``: amplitude then 0 (steps of amplitude).
    n
        Filter order, >= 1 (1 = the printed first-order filter, velocity jumps b x step).
    b
        Filter pole (1/s), > 0.
    period
        Square-wave period P (s), > 0.
    amplitude
        Square-wave amplitude (rad).
    """

    square: str
    n: int
    b: float
    period: float
    amplitude: float
    trajectory: ClassVar[str] = "3"

    def __post_init__(self) -> None:
        check_choice(self.square, "square", SQUARES)
        object.__setattr__(self, "n", check_int(self.n, "n", 1))
        object.__setattr__(self, "b", check_real(self.b, "b", "1/s", positive=True))
        object.__setattr__(self, "period", check_real(self.period, "period", "s", positive=True))
        object.__setattr__(self, "amplitude", check_real(self.amplitude, "amplitude", "rad"))

    @property
    def name(self) -> str:
        """``"traj3"``."""
        return "traj3"

    def describe(self) -> dict[str, Any]:
        """``{"trajectory": "3", <options>}``; ``make_reference(**)`` rebuilds it."""
        return {"trajectory": self.trajectory, **dataclasses.asdict(self)}

    def switches(self, t_end: float) -> list[tuple[float, float]]:
        """Switching instants t_j = j P/2 <= t_end (s) and steps Delta_j of g (rad)."""
        half = 0.5 * self.period
        step = 2.0 * self.amplitude if self.square == "symmetric" else self.amplitude
        count = math.floor(t_end / half) + 1 if t_end >= 0.0 else 0
        return [(j * half, self.amplitude if j == 0 else step * (-1) ** j) for j in range(count)]

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        p12 = np.zeros((self.orders,) + t.shape)
        for t_j, delta in self.switches(float(t.max(initial=0.0))):
            p12 += delta * erlang_step_derivatives(t - t_j, self.n, self.b, self.orders)
        return np.stack([-p12, p12])
