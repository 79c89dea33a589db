"""The written-out tuple helpers: compiled, they do what their Python reference does."""

from __future__ import annotations

from collections import namedtuple

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from capri_gym._tuples import (
    col_tuple,
    named_from,
    picker,
    plane_tuple,
    put_col,
    put_plane,
    put_vector,
    row_tuple,
    vector_tuple,
    with_item,
    with_items,
)

Trio = namedtuple("Trio", ["a", "b", "c"])
pick2 = picker(2)
AT = (0, 2)
VALUES = (-1.0, -2.0)


def _all(W, V, X, M, flag):
    t = col_tuple(W, 1, 2, 3)
    put_col(W, 0, 0, t)
    v = vector_tuple(V, 1, 2)
    put_vector(V, 2, pick2(flag, v, (9.0, 9.0)))
    p = plane_tuple(X, 1, 0, 2)
    put_plane(X, 0, 1, p)
    r = row_tuple(M, 1, 3)
    return t, v, p, r, with_item(r, 1, 5.0), with_items(r, AT, VALUES), named_from(Trio, V, 3, AT, VALUES)


@pytest.mark.parametrize("flag", [True, False])
def test_compiled_equals_python(flag):
    def inputs():
        return (np.arange(15.0).reshape(5, 3), np.arange(5.0), np.arange(12.0).reshape(2, 3, 2),
                np.arange(6.0).reshape(2, 3))

    a_in, b_in = inputs(), inputs()
    a = _all(*a_in, flag)
    b = njit(_all)(*b_in, flag)
    assert [tuple(map(float, x)) for x in a] == [tuple(map(float, x)) for x in b]
    assert type(b[-1]) is Trio
    for x, y in zip(a_in, b_in):
        np.testing.assert_array_equal(x, y)


def test_a_length_that_is_not_a_constant_is_refused_naming_it():
    @njit
    def f(W, n):
        return col_tuple(W, 0, 0, n)

    with pytest.raises(TypingError, match="col_tuple needs a compile-time constant length"):
        f(np.zeros((3, 3)), 2)


def test_with_item_outside_the_tuple_is_refused():
    @njit
    def f(t):
        return with_item(t, 3, 0.0)

    with pytest.raises(TypingError, match="field 3 is outside a tuple of 2"):
        f((1.0, 2.0))
