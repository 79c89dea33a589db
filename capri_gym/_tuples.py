"""Written-out tuple loads, stores and selects for the compiled kernels.

The lane kernels keep a lane's state as tuples and its memory as columns of structure-of-arrays
blocks. Numba's loop vectoriser needs that code straight-line: one load or store per field, no
loop over the fields, no array view. These helpers write it out for any length: the length is a
compile-time constant (an integer literal, or the length of the tuple's type), and the code of
each length is generated once. A layout's size is then a number declared in one place
(:mod:`capri_gym.artefacts.stages`), not a count of terms typed out in every kernel.

Each helper is a plain Python function (the reference semantics, usable outside numba) with a
numba overload, compiled once per length and position and inlined into its caller by LLVM
(:mod:`capri_gym._jit`).

Example
-------
>>> import numpy as np
>>> W = np.arange(12.0).reshape(6, 2)
>>> [float(v) for v in col_tuple(W, 1, 0, 3)]
[2.0, 4.0, 6.0]
>>> picker(2)(False, (1.0, 2.0), (3.0, 4.0))
(3.0, 4.0)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload

from capri_gym._jit import INLINE_GENERATED

__all__ = ["col_tuple", "put_col", "vector_tuple", "put_vector", "row_tuple", "plane_tuple", "put_plane",
           "picker", "with_item", "with_items", "named_from"]

_IMPLS: dict[tuple[Any, ...], Callable[..., Any]] = {}


def _generated(key: tuple[Any, ...], args: str, body: str, scope: dict[str, Any] | None = None
               ) -> Callable[..., Any]:
    """The function ``def impl(<args>): <body>`` compiled from text once per ``key``."""
    if key not in _IMPLS:
        namespace: dict[str, Any] = dict(scope or {})
        exec(f"def impl({args}):\n    {body}\n", namespace)  # noqa: S102 - from integers and names
        _IMPLS[key] = namespace["impl"]
    return _IMPLS[key]


def _literal(n: Any, what: str) -> int:
    if not isinstance(n, types.IntegerLiteral):
        raise TypingError(f"{what} needs a compile-time constant length, got {n}")
    return int(n.literal_value)


def _length(t: Any, what: str) -> int:
    if not isinstance(t, types.BaseTuple):
        raise TypingError(f"{what} needs a tuple, got {t}")
    return len(t)


def _tuple_text(items: list[str]) -> str:
    return "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"


# ---- columns of a 2-D block: rows r0 .. r0+n-1 of column j --------------------------------------
def col_tuple(arr: Any, r0: int, j: int, n: int) -> tuple:
    """(arr[r0, j], ..., arr[r0 + n - 1, j]): n rows of column j as a tuple."""
    return tuple(arr[r0 + c, j] for c in range(n))


@overload(col_tuple, prefer_literal=True, jit_options=INLINE_GENERATED)
def _col_tuple(arr, r0, j, n):
    width = _literal(n, "col_tuple")
    return _generated(("col", width), "arr, r0, j, n",
                      "return " + _tuple_text([f"arr[r0 + {c}, j]" for c in range(width)]))


def put_col(arr: Any, r0: int, j: int, t: tuple) -> None:
    """Write the tuple t into rows r0 .. r0 + len(t) - 1 of column j."""
    for c, v in enumerate(t):
        arr[r0 + c, j] = v


@overload(put_col, jit_options=INLINE_GENERATED)
def _put_col(arr, r0, j, t):
    width = _length(t, "put_col")
    targets = ", ".join(f"arr[r0 + {c}, j]" for c in range(width))
    return _generated(("put_col", width), "arr, r0, j, t", f"{targets}{',' if width == 1 else ''} = t")


# ---- a 1-D array: entries r0 .. r0+n-1; a 2-D array's row i -------------------------------------
def vector_tuple(arr: Any, r0: int, n: int) -> tuple:
    """(arr[r0], ..., arr[r0 + n - 1]) of a 1-D array as a tuple."""
    return tuple(arr[r0 + c] for c in range(n))


@overload(vector_tuple, prefer_literal=True, jit_options=INLINE_GENERATED)
def _vector_tuple(arr, r0, n):
    width = _literal(n, "vector_tuple")
    return _generated(("vector", width), "arr, r0, n",
                      "return " + _tuple_text([f"arr[r0 + {c}]" for c in range(width)]))


def row_tuple(arr: Any, i: int, n: int) -> tuple:
    """(arr[i, 0], ..., arr[i, n - 1]): row i of a 2-D array as a tuple."""
    return tuple(arr[i, c] for c in range(n))


@overload(row_tuple, prefer_literal=True, jit_options=INLINE_GENERATED)
def _row_tuple(arr, i, n):
    width = _literal(n, "row_tuple")
    return _generated(("row", width), "arr, i, n",
                      "return " + _tuple_text([f"arr[i, {c}]" for c in range(width)]))


def put_vector(arr: Any, r0: int, t: tuple) -> None:
    """Write the tuple t into entries r0 .. r0 + len(t) - 1."""
    for c, v in enumerate(t):
        arr[r0 + c] = v


@overload(put_vector, jit_options=INLINE_GENERATED)
def _put_vector(arr, r0, t):
    width = _length(t, "put_vector")
    targets = ", ".join(f"arr[r0 + {c}]" for c in range(width))
    return _generated(("put_vector", width), "arr, r0, t", f"{targets}{',' if width == 1 else ''} = t")


# ---- a 3-D block: arr[k, 0 .. n-1, j] -----------------------------------------------------------
def plane_tuple(arr: Any, k: int, j: int, n: int) -> tuple:
    """(arr[k, 0, j], ..., arr[k, n - 1, j]): the middle axis at (k, j) as a tuple."""
    return tuple(arr[k, c, j] for c in range(n))


@overload(plane_tuple, prefer_literal=True, jit_options=INLINE_GENERATED)
def _plane_tuple(arr, k, j, n):
    width = _literal(n, "plane_tuple")
    return _generated(("plane", width), "arr, k, j, n",
                      "return " + _tuple_text([f"arr[k, {c}, j]" for c in range(width)]))


def put_plane(arr: Any, k: int, j: int, t: tuple) -> None:
    """Write the tuple t into arr[k, 0 .. len(t) - 1, j]."""
    for c, v in enumerate(t):
        arr[k, c, j] = v


@overload(put_plane, jit_options=INLINE_GENERATED)
def _put_plane(arr, k, j, t):
    width = _length(t, "put_plane")
    targets = ", ".join(f"arr[k, {c}, j]" for c in range(width))
    return _generated(("put_plane", width), "arr, k, j, t", f"{targets}{',' if width == 1 else ''} = t")


# ---- tuples -------------------------------------------------------------------------------------
def picker(n: int) -> Callable[[bool, tuple, tuple], tuple]:
    """``pick(c, a, b)``: a if c else b, field by field for n-tuples (selects, no branch).

    A compiled function per length (made once per n, inlined by LLVM: :mod:`capri_gym._jit`),
    not an overload.

    Example
    -------
    >>> picker(2)(False, (1.0, 2.0), (3.0, 4.0))
    (3.0, 4.0)
    """
    key = ("picker", int(n))
    if key not in _IMPLS:
        body = "return " + _tuple_text([f"a[{i}] if c else b[{i}]" for i in range(int(n))])
        _IMPLS[key] = njit(**INLINE_GENERATED)(_generated(("pick", int(n)), "c, a, b", body))
    return _IMPLS[key]


def with_item(t: tuple, i: int, v: Any) -> tuple:
    """t with field i replaced by v (i a compile-time constant when compiled)."""
    return tuple(v if c == i else x for c, x in enumerate(t))


@overload(with_item, prefer_literal=True, jit_options=INLINE_GENERATED)
def _with_item(t, i, v):
    width = _length(t, "with_item")
    at = _literal(i, "with_item")
    if not 0 <= at < width:
        raise TypingError(f"with_item: field {at} is outside a tuple of {width}")
    return _generated(("with", width, at), "t, i, v",
                      "return " + _tuple_text(["v" if c == at else f"t[{c}]" for c in range(width)]))


def with_items(t: tuple, at: tuple[int, ...], values: tuple) -> tuple:
    """t with the fields ``at`` replaced by ``values`` (``at`` a tuple of integer literals when
    compiled: a layout's named offsets)."""
    out = list(t)
    for pos, v in zip(at, values):
        out[pos] = v
    return tuple(out)


def _positions(at: Any, values: Any, what: str) -> list[int]:
    if not isinstance(at, types.BaseTuple) or not all(isinstance(a, types.IntegerLiteral) for a in at):
        raise TypingError(f"{what} needs literal field positions, got {at}")
    positions = [int(a.literal_value) for a in at]
    if len(positions) != _length(values, what) or len(set(positions)) != len(positions):
        raise TypingError(f"{what}: positions {positions} for {len(values)} values")
    return positions


@overload(with_items, prefer_literal=True, jit_options=INLINE_GENERATED)
def _with_items(t, at, values):
    width = _length(t, "with_items")
    positions = _positions(at, values, "with_items")
    if not all(0 <= q < width for q in positions):
        raise TypingError(f"with_items: positions {positions} outside a tuple of {width}")
    source = {q: f"values[{k}]" for k, q in enumerate(positions)}
    return _generated(("with_items", width, tuple(positions)), "t, at, values",
                      "return " + _tuple_text([source.get(c, f"t[{c}]") for c in range(width)]))


def named_from(cls: Any, arr: Any, n: int, at: tuple[int, ...], values: tuple) -> Any:
    """cls(arr[0], ..., arr[n - 1]) with the fields ``at`` taken from ``values`` instead (the
    compile-time constants of a kernel: the stages' on/off flags). ``at`` is fixed per call
    site: compiled, it must be a tuple of integer literals (a module-level constant)."""
    fields = [arr[c] for c in range(n)]
    for pos, v in zip(at, values):
        fields[pos] = v
    return cls(*fields)


@overload(named_from, prefer_literal=True, jit_options=INLINE_GENERATED)
def _named_from(cls, arr, n, at, values):
    width = _literal(n, "named_from")
    positions = _positions(at, values, "named_from")
    source = {q: f"values[{k}]" for k, q in enumerate(positions)}
    items = [source.get(c, f"arr[{c}]") for c in range(width)]
    return _generated(("named", width, tuple(positions)), "cls, arr, n, at, values",
                      "return cls(" + ", ".join(items) + ")")
