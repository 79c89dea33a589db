"""NumPy's section-4 noise streams inside compiled code: SeedSequence, PCG64, standard normal.

A run's potentiometer and tachometer streams are
``np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=seed, spawn_key=(i,))))``
(:func:`capri_gym.artefacts.config.streams`). Creating those three Python objects costs about
8 us a stream, more than a whole env step; the env's reset therefore seeds and draws the same
streams here, in compiled code, from the seed alone:

* :func:`seed_stream`: NumPy's ``SeedSequence`` pool mixing and ``generate_state(4, uint64)``
  (hashmix constants of ``numpy/random/bit_generator.pyx``), then ``PCG64``'s seeding
  (``pcg64_set_seed``: state 0, increment 2 seq + 1, step, add the initial state, step);
* :func:`next_uint64`: PCG64's 128-bit LCG step and XSL-RR output (NumPy's ``PCG64``, not
  ``PCG64DXSM``), with the 128-bit products from 64-bit halves;
* :func:`standard_normal`: NumPy's ziggurat (``random_standard_normal`` of
  ``distributions.c``, 256 layers), with the layer tables NumPy and Numba share.

A stream's state is four uint64 words [state high, state low, increment high, increment low].
The numbers equal NumPy's bit for bit (``tests/test_capri_gym/artefacts/test_pcg64.py``
compares seeds, raw outputs and normals over many seeds).

Examples
--------
>>> import numpy as np
>>> st = np.zeros(4, dtype=np.uint64)
>>> seed_stream(123, 1, st)
>>> ref = np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=123, spawn_key=(1,))))
>>> standard_normal(st) == ref.standard_normal()
True
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from capri_gym._jit import INLINE

__all__ = ["seed_stream", "next_uint64", "next_double", "standard_normal", "draw_noise_native"]

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_INIT_A, _MULT_A = _U(0x43B0D7E5), _U(0x931E8875)
_INIT_B, _MULT_B = _U(0x8B51F9DD), _U(0x58F38DED)
_MIX_L, _MIX_R = _U(0xCA01F9DD), _U(0x4973F715)
_SHIFT16 = _U(16)
_MUL_HI, _MUL_LO = _U(2549297995355413924), _U(4865540595714422341)  # PCG_DEFAULT_MULTIPLIER_128
_KI, _WI, _FI = ki_double.astype(np.uint64), wi_double.astype(np.float64), fi_double.astype(np.float64)


@njit(**INLINE)
def _hashmix(value, hash_const):
    """(mixed value, next hash constant): SeedSequence's hashmix, uint32 in uint64 words."""
    value = (value ^ hash_const) & _M32
    hash_const = (hash_const * _MULT_A) & _M32
    value = (value * hash_const) & _M32
    return value ^ (value >> _SHIFT16), hash_const


@njit(**INLINE)
def _mix(x, y):
    r = (_MIX_L * x - _MIX_R * y) & _M32
    return r ^ (r >> _SHIFT16)


@njit(**INLINE)
def _mulhi(a, b):
    """The high 64 bits of the 128-bit product a b."""
    a_lo, a_hi, b_lo, b_hi = a & _M32, a >> _U(32), b & _M32, b >> _U(32)
    p0, p1, p2, p3 = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    carry = ((p0 >> _U(32)) + (p1 & _M32) + (p2 & _M32)) >> _U(32)
    return p3 + (p1 >> _U(32)) + (p2 >> _U(32)) + carry


@njit(**INLINE)
def _step(st):
    """state = state x multiplier + increment (mod 2^128)."""
    hi, lo = st[0], st[1]
    new_lo = lo * _MUL_LO
    new_hi = _mulhi(lo, _MUL_LO) + lo * _MUL_HI + hi * _MUL_LO
    lo2 = new_lo + st[3]
    st[0] = new_hi + st[2] + (_U(1) if lo2 < new_lo else _U(0))
    st[1] = lo2


@njit(cache=True, nogil=True)
def seed_stream(seed, spawn, st):
    """Seed ``st`` (4 uint64) as ``PCG64(SeedSequence(entropy=seed, spawn_key=(spawn,)))``.

    ``seed`` in [0, 2^64), ``spawn`` in [0, 2^32).
    """
    s = _U(seed)
    words = np.zeros(6, dtype=np.uint64)  # run entropy padded to the pool size, then the spawn key
    words[0] = s & _M32
    n_run = 1
    if s >> _U(32) != _U(0):
        words[1] = s >> _U(32)
        n_run = 2
    n = max(n_run, 4)
    words[n] = _U(spawn) & _M32
    n += 1
    pool = np.zeros(4, dtype=np.uint64)
    hc = _INIT_A
    for i in range(4):
        pool[i], hc = _hashmix(words[i], hc)
    for i_src in range(4):
        for i_dst in range(4):
            if i_src != i_dst:
                h, hc = _hashmix(pool[i_src], hc)
                pool[i_dst] = _mix(pool[i_dst], h)
    for i_src in range(4, n):
        for i_dst in range(4):
            h, hc = _hashmix(words[i_src], hc)
            pool[i_dst] = _mix(pool[i_dst], h)
    hb = _INIT_B
    state32 = np.zeros(8, dtype=np.uint64)
    for i in range(8):
        v = (pool[i % 4] ^ hb) & _M32
        hb = (hb * _MULT_B) & _M32
        v = (v * hb) & _M32
        state32[i] = v ^ (v >> _SHIFT16)
    w0 = state32[0] | (state32[1] << _U(32))
    w1 = state32[2] | (state32[3] << _U(32))
    w2 = state32[4] | (state32[5] << _U(32))
    w3 = state32[6] | (state32[7] << _U(32))
    st[0], st[1] = _U(0), _U(0)
    st[2] = (w2 << _U(1)) | (w3 >> _U(63))  # increment = 2 seq + 1
    st[3] = (w3 << _U(1)) | _U(1)
    _step(st)
    lo = st[1] + w1
    st[0] = st[0] + w0 + (_U(1) if lo < st[1] else _U(0))
    st[1] = lo
    _step(st)


@njit(**INLINE)
def next_uint64(st):
    """PCG64's next output: step, then XSL-RR of the new state."""
    _step(st)
    v = st[0] ^ st[1]
    rot = st[0] >> _U(58)
    return (v >> rot) | (v << ((_U(64) - rot) & _U(63)))


@njit(**INLINE)
def next_double(st):
    """Uniform [0, 1) double from the top 53 bits of the next output."""
    return float(next_uint64(st) >> _U(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def standard_normal(st):
    """NumPy ``Generator.standard_normal()`` of the stream ``st`` (ziggurat)."""
    while True:
        r = next_uint64(st)
        idx = int(r & _U(0xFF))
        r = r >> _U(8)
        sign = r & _U(1)
        rabs = (r >> _U(1)) & _U(0x000FFFFFFFFFFFFF)
        x = float(rabs) * _WI[idx]
        if sign != _U(0):
            x = -x
        if rabs < _KI[idx]:
            return x
        if idx == 0:
            while True:
                xx = -ziggurat_nor_inv_r * np.log1p(-next_double(st))
                yy = -np.log1p(-next_double(st))
                if yy + yy > xx * xx:
                    if (rabs >> _U(8)) & _U(1):
                        return -(ziggurat_nor_r + xx)
                    return ziggurat_nor_r + xx
        elif (_FI[idx - 1] - _FI[idx]) * next_double(st) + _FI[idx] < np.exp(-0.5 * x * x):
            return x


@njit(cache=True, nogil=True)
def draw_noise_native(pot_on, tach_on, sp, stt, XI, lo, hi):
    """Rows lo .. hi-1 of ``XI`` from the pot stream ``sp`` and the tach stream ``stt``: the
    numbers of :func:`capri_gym.artefacts.stages.draw_noise` on the same streams."""
    nxi = XI.shape[1]
    for k in range(lo, hi):
        XI[k, 0] = standard_normal(sp) if pot_on else 0.0
        for j in range(1, nxi):
            XI[k, j] = standard_normal(stt) if tach_on else 0.0
