"""User-defined reference trajectories: a sum-of-sines file format and wrapped callables.

Sum-of-sines definition (YAML or JSON file, or the same mapping as a dict)::

    type: sines            # required; the only type so far
    name: my_trajectory    # optional (default "sines")
    p11d:                  # terms of the desired link-1 angle (optional, default none)
      - {amplitude: 0.5, omega: 3.0, phase: 0.0}
      - {amplitude: 0.1, omega: 7.0}          # phase defaults to 0
    p12d:                  # terms of the desired absolute link-2 angle
      - {amplitude: 0.3, omega: 2.0, phase: 1.5707963}
    offset: [0.0, 0.0]     # constant [p11d, p12d] added (rad, optional)

Each joint is ``offset + sum_i amplitude_i sin(omega_i t + phase_i)`` with amplitude in
rad, omega in rad/s and phase in rad; its m-th derivative is
``sum_i amplitude_i omega_i^m sin(omega_i t + phase_i + m pi/2)`` (exact, any order; six
orders 0..5 are returned). Unknown keys are errors, and so is a definition without any
term (it would be a constant reference). Note that a controller started at
rest sees an initial error unless the definition starts at rest too.

Python objects: any callable ``ref(t)`` returning an array of shape
``(2, m, *np.shape(t))`` with m >= 5 ([p11d, p12d] x orders 0..m-1, rad, rad/s, ...)
is wrapped by :func:`wrap_callable`; the shape is checked at the first (probing) call and
at every call after it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from capri_gym.config import check_keys
from capri_gym.trajectories.base import (
    SAMPLE_ORDERS,
    ClosedFormReference,
    SampledMixin,
    as_times,
    check_real,
)

__all__ = ["SineTerm", "SinesReference", "CallableReference", "from_definition", "wrap_callable"]

USER_TYPES = ("sines",)
_SINES_KEYS = ("type", "name", "p11d", "p12d", "offset")
_TERM_KEYS = ("amplitude", "omega", "phase")


@dataclass(frozen=True)
class SineTerm:
    """One term amplitude sin(omega t + phase): amplitude (rad), omega (rad/s), phase (rad)."""

    amplitude: float
    omega: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        for field, unit in (("amplitude", "rad"), ("omega", "rad/s"), ("phase", "rad")):
            object.__setattr__(self, field, check_real(getattr(self, field), field, unit))

    def derivatives(self, t: np.ndarray, orders: int) -> np.ndarray:
        """Shape ``(orders, *t.shape)``: d^m/dt^m of the term (rad/s^m)."""
        m = np.arange(orders).reshape((orders,) + (1,) * t.ndim)
        arg = self.omega * t + self.phase + m * (0.5 * math.pi)
        return self.amplitude * self.omega**m * np.sin(arg)


@dataclass(frozen=True)
class SinesReference(ClosedFormReference):
    """[p11d, p12d] = offset + sums of sines, with exact derivatives 0..5.

    Parameters
    ----------
    p11d, p12d
        The terms of each joint (:class:`SineTerm`).
    offset
        Constant [p11d, p12d] (rad).
    name
        Identifier used in provenance records.
    """

    p11d: tuple[SineTerm, ...] = ()
    p12d: tuple[SineTerm, ...] = ()
    offset: tuple[float, float] = (0.0, 0.0)
    name: str = "sines"
    type: ClassVar[str] = "sines"

    def __post_init__(self) -> None:
        if len(self.offset) != 2:
            raise ValueError(f"offset={self.offset!r} is not allowed: must be [p11d, p12d] (rad)")
        offset = tuple(check_real(v, "offset", "rad") for v in self.offset)
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "p11d", tuple(self.p11d))
        object.__setattr__(self, "p12d", tuple(self.p12d))
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name={self.name!r} is not allowed: must be a non-empty string")

    def describe(self) -> dict[str, Any]:
        """The definition as a mapping; ``make_reference(ref.describe())`` rebuilds it."""
        out = dataclasses.asdict(self)
        out.update(offset=list(self.offset), p11d=list(out["p11d"]), p12d=list(out["p12d"]))
        return {"type": self.type, **out}

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros((2, self.orders) + t.shape)
        for joint, terms in enumerate((self.p11d, self.p12d)):
            out[joint, 0] = self.offset[joint]
            for term in terms:
                out[joint] += term.derivatives(t, self.orders)
        return out


def _terms(raw: Any, joint: str) -> tuple[SineTerm, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, Sequence) or isinstance(raw, str):
        raise ValueError(f"{joint}={raw!r} is not allowed: must be a list of sine terms")
    terms = []
    for item in raw:
        if not isinstance(item, Mapping):
            raise ValueError(f"{joint} term {item!r} must be a mapping with keys {_TERM_KEYS}")
        check_keys(item, _TERM_KEYS, f"keys in a {joint} sine term")
        if "amplitude" not in item or "omega" not in item:
            raise ValueError(f"{joint} term {dict(item)!r} needs 'amplitude' (rad) and 'omega' (rad/s)")
        terms.append(SineTerm(**item))
    return tuple(terms)


def from_definition(definition: Mapping[str, Any]) -> SinesReference:
    """Build a user reference from a mapping in the file format of this module's docstring.

    Raises
    ------
    ValueError
        On a missing or unknown ``type``, unknown keys or bad values.
    """
    kind = definition.get("type")
    if kind not in USER_TYPES:
        raise ValueError(f"user trajectory type={kind!r} is not allowed; allowed: {list(USER_TYPES)}")
    check_keys(definition, _SINES_KEYS, "keys in a 'sines' trajectory definition")
    offset = definition.get("offset", (0.0, 0.0))
    if not isinstance(offset, Sequence) or isinstance(offset, str):
        raise ValueError(f"offset={offset!r} is not allowed: must be [p11d, p12d] (rad)")
    ref = SinesReference(
        p11d=_terms(definition.get("p11d"), "p11d"),
        p12d=_terms(definition.get("p12d"), "p12d"),
        offset=tuple(offset),
        name=definition.get("name", "sines"),
    )
    if not ref.p11d and not ref.p12d:
        raise ValueError(f"sines trajectory {ref.name!r} has no terms in p11d or p12d (a constant "
                         "reference); allowed: at least one {amplitude, omega} term")
    return ref


@dataclass(frozen=True)
class CallableReference(SampledMixin):
    """A user callable ``func(t) -> (2, orders, *np.shape(t))`` as a :class:`Reference`.

    Build it with :func:`wrap_callable`, which probes ``func`` to find ``orders``.
    """

    func: Callable[[Any], Any]
    orders: int
    name: str = "callable"

    def __call__(self, t: ArrayLike) -> np.ndarray:
        """[p11d, p12d] x orders 0..orders-1 at ``t`` (s), shape-checked."""
        arr = as_times(t)
        out = np.asarray(self.func(arr if arr.ndim else float(arr)), dtype=np.float64)
        expected = (2, self.orders) + arr.shape
        if out.shape != expected:
            raise ValueError(
                f"user reference {self.name!r} returned shape {out.shape} for t of shape "
                f"{arr.shape}; expected {expected} ([p11d, p12d] x orders x t)"
            )
        return out

    def describe(self) -> dict[str, Any]:
        """``{"type": "callable", "name": ..., "orders": ...}`` (the code is not recorded)."""
        qualname = getattr(self.func, "__qualname__", type(self.func).__qualname__)
        return {"type": "callable", "name": self.name, "orders": self.orders, "callable": qualname}


def _probe_orders(func: Callable[[Any], Any], name: str) -> int:
    out = np.asarray(func(np.array([0.0, 1e-3])), dtype=np.float64)
    if out.ndim != 3 or out.shape[0] != 2 or out.shape[1] < SAMPLE_ORDERS or out.shape[2] != 2:
        raise ValueError(
            f"user reference {name!r} returned shape {out.shape} for t of shape (2,); expected "
            f"(2, m, 2) with m >= {SAMPLE_ORDERS}: [p11d, p12d] x orders 0..m-1 x t"
        )
    return int(out.shape[1])


def wrap_callable(func: Callable[[Any], Any], name: str | None = None) -> CallableReference:
    """Wrap a callable returning ``(2, >=5, *np.shape(t))`` as a :class:`Reference`.

    Parameters
    ----------
    func
        ``func(t)`` for a float or an array t (s), returning [p11d, p12d] x orders
        (rad, rad/s, ...).
    name
        Identifier; defaults to ``func.name`` or its ``__name__``.
    """
    name = name or getattr(func, "name", None) or getattr(func, "__name__", None) or "callable"
    ref = CallableReference(func=func, orders=_probe_orders(func, str(name)), name=str(name))
    ref(0.0)  # scalar time must work too
    return ref
