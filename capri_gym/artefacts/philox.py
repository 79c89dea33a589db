"""Counter-based noise: the pot and tach blocks from Philox4x32-10, a pure function of
(seed, stream, row), for lane loops where every lane has its own seed.

The default noise (``"pcg64"``, capri-artefacts.md section 4) draws each run's blocks in
sequence from its PCG64 streams: the draw is scalar code (numpy's ziggurat), about 60 ns per
lane-period in the lane-vector core, where the tuner's common random numbers don't let lanes
share it. With ``noise="philox"`` the same blocks come from a counter-based generator
instead: each number is computed, not drawn, so a loop over lanes is vector code and the
result of a lane depends on nothing but its seed and the period (whatever the batching).
It is a different random sequence from the default one, not an approximation of it: runs
agree with the default statistically over seeds (``capri_gym.bench.agreement``), never bit
for bit. The mismatch draw at reset keeps its PCG64 stream (one draw per run).

Definition (for seed ``s``, row ``r`` = 0 for the measurement at reset, ``k + 1`` for period
``k``; a row is one period's noise block, :data:`capri_gym.artefacts.stages.NXI` numbers):

- one Philox4x32-10 block (Salmon et al. 2011, the Random123 reference; its published
  known-answer vectors are tests) per pair of normals, key ``(s mod 2**32, s div 2**32)``,
  counter ``(r mod 2**32, r div 2**32, pair, stream)``, stream 0 pot, 1 tach;
- the block's words ``(a, b, c, d)`` make two 53-bit integers ``m1 = a 2**21 + b div 2**11``
  and ``m2`` likewise from ``(c, d)``, then ``u1 = (m1 + 1) 2**-53`` in (0, 1] and
  ``u2 = m2 2**-53`` in [0, 1);
- Box-Muller: ``rho = sqrt(-2 ln u1)``, ``(rho cos 2 pi u2, rho sin 2 pi u2)``;
- pot block: the first normal of pair 0 of stream 0; tach block: pairs 0, 1, 2 of stream 1,
  in the order of the PCG64 block ([p11', p22'] x [ripple, additive, burst], row-major). A
  stage that is off leaves its columns at 0, as with PCG64.

The logarithm and the cos/sin of Box-Muller are the vector polynomials of
:mod:`capri_gym.model.trig` (``log_poly``, ``cos_sin_poly``, each within 1 ulp of libm) in
every core, not libm's: they are straight-line arithmetic, so the numbers are the same bits in
the scalar core, the exact and the fast lane core (and on any C library), and the lane loop is
vector code in both trig modes. The trig mode of a core changes its plant, not its noise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from capri_gym._jit import INLINE
from capri_gym.artefacts.stages import NXI
from capri_gym.model.trig import cos_sin_poly, log_poly

__all__ = ["NOISES", "philox4x32", "philox_noise", "philox_rows", "check_noise"]

NOISES = ("pcg64", "philox")
"""The noise generators of the pot and tach streams: PCG64 (the default, capri-artefacts.md
section 4) and the counter-based Philox4x32-10 of this module."""

_M0 = np.uint64(0xD2511F53)
_M1 = np.uint64(0xCD9E8D57)
_W0 = np.uint64(0x9E3779B9)
_W1 = np.uint64(0xBB67AE85)
_MASK = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S21 = np.uint64(21)
_S11 = np.uint64(11)
_TWO_M53 = 2.0 ** -53
_TWO_PI = 2.0 * math.pi


@njit(**INLINE)
def _round(c0, c1, c2, c3, k0, k1):
    """One Philox4x32 round (words and key as uint64 values below 2**32)."""
    p0 = _M0 * c0
    p1 = _M1 * c2
    return ((p1 >> _S32) ^ c1 ^ k0, p1 & _MASK, (p0 >> _S32) ^ c3 ^ k1, p0 & _MASK)


@njit(**INLINE)
def philox4x32(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 of counter (c0, c1, c2, c3) and key (k0, k1): four 32-bit words.

    Every argument and result is a ``uint64`` holding a 32-bit word. Ten rounds, the key
    bumped by the Weyl constants before each later round (written out, no loop), so that a
    loop over lanes is vector code (32 x 32 -> 64-bit products, shifts, xors).
    """
    c = _round(c0, c1, c2, c3, k0, k1)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0) & _MASK, (k1 + _W1) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 2) & _MASK, (k1 + _W1 * 2) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 3) & _MASK, (k1 + _W1 * 3) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 4) & _MASK, (k1 + _W1 * 4) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 5) & _MASK, (k1 + _W1 * 5) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 6) & _MASK, (k1 + _W1 * 6) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 7) & _MASK, (k1 + _W1 * 7) & _MASK)
    c = _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 8) & _MASK, (k1 + _W1 * 8) & _MASK)
    return _round(c[0], c[1], c[2], c[3], (k0 + _W0 * 9) & _MASK, (k1 + _W1 * 9) & _MASK)


@njit(**INLINE)
def _pair(k0, k1, r0, r1, pair, stream):
    """The two standard normals of one block (Box-Muller; see the module docstring)."""
    a, b, c, d = philox4x32(r0, r1, pair, stream, k0, k1)
    u1 = (float((a << _S21) | (b >> _S11)) + 1.0) * _TWO_M53
    u2 = float((c << _S21) | (d >> _S11)) * _TWO_M53
    rho = math.sqrt(-2.0 * log_poly(u1))
    cs, sn = cos_sin_poly(_TWO_PI * u2)
    return rho * cs, rho * sn


@njit(**INLINE)
def philox_noise(seed, row, pot_on, tach_on):
    """One row of a run's noise block, [xi_pot, tach x 6]: a pure function of its arguments.

    Parameters
    ----------
    seed : uint64
        The run seed.
    row : uint64
        0 for the measurement at reset, k + 1 for control period k.
    pot_on, tach_on : bool
        Whether the potentiometer and tachometer stages are on (an off stage gives zeros).

    Returns
    -------
    tuple of 7 float
        Standard normals (dimensionless), in the columns of the PCG64 block.
    """
    k0, k1 = seed & _MASK, seed >> _S32
    r0, r1 = row & _MASK, row >> _S32
    zero, one = np.uint64(0), np.uint64(1)
    p0 = _pair(k0, k1, r0, r1, zero, zero)[0] if pot_on else 0.0
    if tach_on:
        t0, t1 = _pair(k0, k1, r0, r1, zero, one)
        t2, t3 = _pair(k0, k1, r0, r1, one, one)
        t4, t5 = _pair(k0, k1, r0, r1, np.uint64(2), one)
    else:
        t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    return p0, t0, t1, t2, t3, t4, t5


@njit(cache=True, nogil=True)
def _fill_rows(seed, row0, pot_on, tach_on, out):
    for r in range(out.shape[0]):
        xi = philox_noise(seed, row0 + np.uint64(r), pot_on, tach_on)
        for c in range(NXI):
            out[r, c] = xi[c]


def philox_rows(seed: int, row0: int, n: int,
                random_stages: tuple[bool, bool] = (True, True)) -> np.ndarray:
    """Rows ``row0 .. row0+n-1`` of run ``seed``'s Philox noise, as an (n, 7) array.

    Parameters
    ----------
    seed
        Non-negative run seed (below 2**64).
    row0, n
        First row (0 = the measurement at reset, k + 1 = period k) and number of rows.
    random_stages
        (pot on, tach on), :attr:`capri_gym.artefacts.ArtefactConfig.random_stages`.

    Returns
    -------
    numpy.ndarray
        (n, 7) standard normals, the noise blocks every core uses for these rows.
    """
    for name, v in (("seed", seed), ("row0", row0), ("n", n)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v < 2**64:
            raise ValueError(f"{name} must be an integer in [0, 2**64), got {v!r}")
    out = np.zeros((int(n), NXI))
    _fill_rows(np.uint64(seed), np.uint64(row0), bool(random_stages[0]), bool(random_stages[1]), out)
    return out


def check_noise(noise: str) -> str:
    """``noise`` if it names a generator of :data:`NOISES`, else a ValueError naming them."""
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {NOISES}, got {noise!r}")
    return noise
