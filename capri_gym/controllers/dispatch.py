"""The law dispatch: controller id -> compiled law, from the registry.

Compiled callers call :func:`law_of` (torques and V) or :func:`signals_of` (every ``SIG_*``
signal) with the controller id as a compile-time constant (a closure variable of the
kernel): the overload then types and inlines only that controller's law. With a runtime id the
compiler evaluated every law's arithmetic and selected the result (measured: PD's law cost
71 ns per period instead of 4), so a runtime id is refused. Python callers use
:func:`evaluate_law` and :func:`evaluate_signals`, which run one small compiled kernel per
controller (:func:`signals_kernel`).

The ids and laws come from :mod:`capri_gym.controllers.registry`; a registered controller is
dispatched like the paper's seven.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload

from capri_gym._jit import INLINE
from capri_gym.controllers.laws import NSIG
from capri_gym.controllers.registry import entry_of_id

__all__ = ["CID_EXTERNAL", "law_of", "signals_of", "signals_kernel", "evaluate_law", "evaluate_signals",
           "cacheable"]

CID_EXTERNAL = -1
"""The id of "no controller": the command is the env's action (:func:`capri_gym.sim.kernels.period`)."""


def cacheable(cid: int) -> bool:
    """Whether kernels that inline controller ``cid``'s law may use the disk cache."""
    return entry_of_id(int(cid)).cacheable


def signals_of(cid, g, o, Pb, y, r):
    """The ``NSIG`` signals of controller ``cid``'s law (see :mod:`capri_gym.controllers.laws`).

    Compiled: ``cid`` must be a compile-time constant. Plain Python (``NUMBA_DISABLE_JIT=1``):
    looked up in the registry.
    """
    return entry_of_id(cid).law(g, o, Pb, y, r)


def law_of(cid, g, o, Pb, y, r):
    """(tau1, tau2, V) of controller ``cid``: link-side torques (N m) and its Lyapunov function."""
    return signals_of(cid, g, o, Pb, y, r)[:3]


def _constant_law(cid) -> Callable:
    if not isinstance(cid, types.IntegerLiteral):
        raise TypingError(f"the controller id must be a compile-time constant (a closure variable of "
                          f"the kernel, one kernel per controller), got {cid}")
    return entry_of_id(cid.literal_value).law


@overload(signals_of, prefer_literal=True, jit_options=INLINE)
def _signals_of_overload(cid, g, o, Pb, y, r):
    law = _constant_law(cid)
    return lambda cid, g, o, Pb, y, r: law(g, o, Pb, y, r)


@overload(law_of, prefer_literal=True, jit_options=INLINE)
def _law_of_overload(cid, g, o, Pb, y, r):
    law = _constant_law(cid)
    return lambda cid, g, o, Pb, y, r: law(g, o, Pb, y, r)[:3]


def _make_signals_kernel(cid: int, cache: bool) -> Callable[..., None]:
    @njit(cache=cache, nogil=True)
    def run(g, o, Pb, y, r, out):
        sig = signals_of(cid, g, o, Pb, y, r)
        for i in range(NSIG):
            out[i] = sig[i]

    return run


_KERNELS: dict[int, Callable[..., None]] = {}


def signals_kernel(cid: int) -> Callable[..., None]:
    """The compiled ``kernel(g, o, Pb, y, r, out)`` writing controller ``cid``'s signals into
    ``out`` (NSIG,); compiled on first use, one per controller."""
    cid = int(cid)
    if cid not in _KERNELS:
        _KERNELS[cid] = _make_signals_kernel(cid, cacheable(cid))
    return _KERNELS[cid]


def evaluate_signals(cid: int, g: np.ndarray, o: np.ndarray, Pb: np.ndarray, y: np.ndarray,
                     r: np.ndarray) -> np.ndarray:
    """(NSIG,) signals of controller ``cid`` at one sample, from Python.

    Parameters
    ----------
    cid
        Controller id (:attr:`capri_gym.controllers.Controller.cid`).
    g, o, Pb
        (G,) gains in link-side SI, (NO,) options, (NP,) belief plant array.
    y, r
        (6,) measurement (rad, rad/s) and (2, 5) reference block.
    """
    out = np.empty(NSIG)
    signals_kernel(cid)(g, o, Pb, y, r, out)
    return out


def evaluate_law(cid: int, g: np.ndarray, o: np.ndarray, Pb: np.ndarray, y: np.ndarray,
                 r: np.ndarray) -> tuple[float, float, float]:
    """(tau1, tau2, V) of controller ``cid`` at one sample, from Python (arguments as
    :func:`evaluate_signals`)."""
    sig = evaluate_signals(cid, g, o, Pb, np.ascontiguousarray(y, dtype=float), r)
    return float(sig[0]), float(sig[1]), float(sig[2])
