"""The :class:`Reference` protocol and what every reference shares.

A reference gives the desired link angles ``[p11d, p12d]`` and their time derivatives.
Layout of every evaluation: ``ref(t)[joint, order, ...]`` with ``joint`` 0 = p11d, 1 = p12d
and ``order`` m = d^m/dt^m (rad, rad/s, rad/s^2, ...), trailing axes = ``np.shape(t)``.
``ref.sample(T, Ts)`` is the layout the compiled simulation core consumes:
``(n + 1, 2, 5)``, float64, C-contiguous, at t_k = k Ts, orders 0..4.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Reference", "ClosedFormReference", "SampledMixin", "SAMPLE_ORDERS", "BUILTIN_ORDERS"]

SAMPLE_ORDERS = 5
"""Derivative orders 0..4 are what :meth:`Reference.sample` returns (the controllers need 4)."""

BUILTIN_ORDERS = 6
"""Orders 0..5 are available from the closed-form references (order 5 serves the checks)."""


@runtime_checkable
class Reference(Protocol):
    """Desired link angles [p11d, p12d] (rad) and their time derivatives.

    Attributes
    ----------
    name
        Short identifier (``"traj1"``, ``"traj3"``, a user name).
    orders
        Number of derivative orders returned by ``__call__`` (orders 0..orders-1).
    """

    name: str
    orders: int

    def __call__(self, t: ArrayLike) -> np.ndarray:
        """Shape ``(2, orders, *np.shape(t))``: [p11d, p12d] x orders, t in s."""
        ...

    def sample(self, T: float, Ts: float) -> np.ndarray:
        """Shape ``(round(T/Ts) + 1, 2, 5)`` at t_k = k Ts, C-contiguous float64."""
        ...

    def describe(self) -> dict[str, Any]:
        """The resolved definition (for provenance)."""
        ...


# ---- validation helpers (shared by the built-in and the user references) ---------------
def check_real(value: Any, name: str, unit: str, positive: bool = False) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` saying what is allowed."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if ok and (not positive or value > 0):
        return float(value)
    need = "a finite real number" + (" > 0" if positive else "")
    raise ValueError(f"{name}={value!r} is not allowed: must be {need} ({unit})")


def check_int(value: Any, name: str, minimum: int) -> int:
    """Return ``value`` as an int >= ``minimum`` (integral floats accepted)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, Integral) and not isinstance(value, bool) and value >= minimum:
        return int(value)
    raise ValueError(f"{name}={value!r} is not allowed: must be an integer >= {minimum}")


def check_choice(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise ``ValueError`` listing them."""
    if isinstance(value, str) and value in allowed:
        return value
    raise ValueError(f"{name}={value!r} is not allowed; allowed: {list(allowed)}")


def as_times(t: ArrayLike) -> np.ndarray:
    """``t`` (s) as a float64 array, refusing non-finite times."""
    arr = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError("reference times must be finite (s)")
    return arr


def sample_times(T: float, Ts: float) -> np.ndarray:
    """The instants t_k = k Ts, k = 0..round(T/Ts) (s)."""
    T = check_real(T, "T", "s")
    Ts = check_real(Ts, "Ts", "s", positive=True)
    if T < 0.0:
        raise ValueError(f"T={T!r} is not allowed: must be >= 0 (s)")
    return np.arange(round(T / Ts) + 1) * Ts


def to_samples(values: np.ndarray) -> np.ndarray:
    """``(2, orders, n+1)`` -> the core's ``(n+1, 2, 5)`` C-contiguous float64 layout."""
    return np.ascontiguousarray(np.moveaxis(values[:, :SAMPLE_ORDERS], -1, 0), dtype=np.float64)


# ---- shared implementation -------------------------------------------------------------
class SampledMixin:
    """``sample`` written once in terms of ``__call__``."""

    def sample(self, T: float, Ts: float) -> np.ndarray:
        """Orders 0..4 of [p11d, p12d] at t_k = k Ts.

        Parameters
        ----------
        T
            Horizon (s), >= 0.
        Ts
            Sampling period (s), > 0.

        Returns
        -------
        numpy.ndarray
            Shape ``(n + 1, 2, 5)`` with n = round(T / Ts), float64, C-contiguous;
            ``out[k, j, m]`` is d^m/dt^m of joint j (0 = p11d, 1 = p12d) at k Ts.
        """
        return to_samples(self(sample_times(T, Ts)))  # type: ignore[operator]


class ClosedFormReference(SampledMixin):
    """Template for closed-form references: subclasses implement ``_evaluate`` on 1-D t."""

    orders: ClassVar[int] = BUILTIN_ORDERS

    def __call__(self, t: ArrayLike) -> np.ndarray:
        """[p11d, p12d] and derivatives 0..5 at ``t`` (s).

        Returns
        -------
        numpy.ndarray
            Shape ``(2, 6, *np.shape(t))``; units rad, rad/s, ..., rad/s^5.
        """
        arr = as_times(t)
        out = self._evaluate(arr.reshape(-1))
        return out.reshape((2, self.orders) + arr.shape)

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        """Shape ``(2, orders, t.size)`` for 1-D ``t`` (s)."""
        raise NotImplementedError
