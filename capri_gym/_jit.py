"""How the compiled kernels are composed: every building block is typed once, inlined by LLVM.

A kernel (the lane-vector tiles, the scalar episode loop, the env's lanes) is one function
with the whole control period in its loop body: the laws, the stages, the RK4 substeps and
the tuple helpers all end up inlined, so that LLVM sees straight-line code (and vectorises
the tiles' lane loop). There are two ways to get there in numba. ``inline="always"`` copies a
callee's numba IR into every call site and types each copy again: a period calls the
right-hand side 4 x substeps times, so the compile time was most of all numba's own Python
work (measured: 61 s for one lane kernel, 57 s for the scalar episode loop). ``forceinline``
types and lowers a callee once per signature and marks it ``alwaysinline`` for LLVM, which
then inlines the same code (7-15 s). Compile-time constants still reach the callee: a
dispatcher called with an integer literal (a kernel's controller id, its substeps) compiles
a version for that literal, and an overload with ``prefer_literal`` sees it.

``error_model="numpy"`` is part of the rule because a building block compiled once serves
callers with different error models: a float division by zero gives inf (and the period's
finiteness checks then stop the lane with a reason), never a ``ZeroDivisionError`` from
inside a kernel, and the lane loop has no exception branch in it.

Example
-------
A building block (in a source file: ``@njit(**INLINE)``) and a kernel that inlines it:

>>> from numba import njit
>>> from capri_gym._jit import INLINE_GENERATED
>>> half = njit(**INLINE_GENERATED)(lambda x: 0.5 * x)
>>> njit(lambda x: half(x) + 1.0)(3.0)
2.5
"""

from __future__ import annotations

__all__ = ["INLINE", "INLINE_GENERATED"]

INLINE_GENERATED = {"nogil": True, "forceinline": True, "error_model": "numpy"}
"""The options of a building block made from generated source (a numba overload's impl,
:mod:`capri_gym._tuples`): numba cannot cache it on disk by itself, its code is in the cached
kernels that call it."""
INLINE = {**INLINE_GENERATED, "cache": True}
"""The options of every building block of a kernel that lives in a source file
(``@njit(**INLINE)``), cached on disk."""
