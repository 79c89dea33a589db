"""Fast (cos x, sin x) for compiled lane loops: polynomial kernels the loop vectoriser widens.

The project's *exact* trig mode calls libm (``math.cos``/``math.sin``, or ``sincos`` through
:func:`capri_gym.model.dynamics.cos_sin`): bit-identical to libm, but in a loop over lanes
the vectoriser's ``llvm.sin.v4f64`` is split back into one libm call per lane. The *fast*
mode is :func:`cos_sin_poly`: straight-line floating-point arithmetic and selects (no
calls, no tables, no integer indexing), which LLVM if-converts and vectorises into AVX2
(ymm) or AVX-512 (zmm) code. It is within 1 ulp of libm on the range the core uses, but not
bit-identical to it: a simulation in fast mode is reproducible with itself, not with the
exact mode.

Method (written from the mathematics; the constants are the published fdlibm ones, checked
against pi to 400 bits):

1. Cody-Waite reduction by pi/2: ``n = floor(x * 2/pi + 0.5)`` and
   ``r = x - n * (P1 + P2 + P3 + P4)``, where P1, P2, P3 are pi/2 cut into three 33-bit
   pieces (each ``n * Pk`` is exact for ``|n| < 2**20``) and P4 is the 53-bit rest (pi/2 to
   about 152 bits in all). ``x - n*P1`` is exact; the next two subtractions are error-free
   transformations (TwoSum), so ``r`` comes out as an unevaluated sum ``hi + lo`` good to far
   more than 53 bits even where ``x`` is close to a multiple of pi/2 (where ``r`` is small
   and a plain ``x - n * pi/2`` would lose its leading bits).
2. fdlibm-style minimax kernels for sin and cos on [-pi/4, pi/4], each with the tail
   correction for ``lo`` (sin: degree 13 odd; cos: degree 14 even, with the compensated
   ``1 - z/2`` step).
3. Quadrant selection on ``q = n mod 4`` (computed in floating point, exact): swap cos and
   sin for odd ``q``, negate by the sign pattern of the quadrant; plain selects.

Accuracy (tests/test_capri_gym/model/test_trig.py, against ``math.cos``/``math.sin`` of glibc):
at most 1 ulp on
|x| <= 64 rad over 2.1 million points (uniform and evenly spread) and 1602 edge cases
(multiples of pi/4, so of pi/2, with their 4 floating-point neighbours either side, 0,
-0.0, 1e-300, 1e-8, subnormals); 96.9 % of the results have the bits of libm, the rest are
1 ulp away; 0, -0.0 and tiny |x| are exact, sign of zero included. Against the true values
(mpmath, 20 000 points): at most 0.76 ulp (libm: 0.51).

Range and units: x in radians. Valid (the 1-ulp claim): ``|x| <= 64``, the core's range
(angles are bounded at 20 rad, differences of two at 40). The reduction stays exact, and
the 1-ulp bound was measured to hold, up to ``XMAX`` = 1.6e6 rad. Beyond ``XMAX`` (finite):
documented accuracy loss, no fallback: ``n * P1`` is rounded and the tail is dropped, so up
to ``|x|`` = 2**50 the result is the cos/sin of an argument within ``|x| * 2**-53`` (half an
ulp of ``x``) of ``x`` (the absolute error, measured, is below ``|x| * 2**-53``); beyond
2**50 the reduced argument is clamped to [-1, 1] and the result is merely a point of the
unit circle. Non-finite ``x`` (inf, -inf, nan): (nan, nan). A fallback to libm for large
``|x|`` is not offered on purpose: in a vectorised loop a select evaluates both sides, so
the libm calls would run on every lane, and a branch stops the loop from vectorising.

Not libmvec: glibc's vector ``_ZGVdN4v_sin``/``_ZGVdN4v_cos`` can be reached from numba (a
scalar ``sin`` call carrying the call-site attribute ``"vector-function-abi-variant"``, the
vector declaration kept in ``llvm.compiler.used``, the library loaded into the JIT) and are
faster (3.0 against 4.3 ns per lane for cos and sin, glibc 2.36, AVX2), but they are up to
3 ulp from libm (36 % bit-exact on |x| <= 64), outside the 1-ulp bar of this mode.

The natural logarithm, :func:`log_poly` (for the Box-Muller step of a counter-based normal
generator, arguments ``u`` in ``[2**-53, 1]``), follows the same rules: fdlibm's
``__ieee754_log`` written branch-free, ``x = 2**k (1 + f)`` taken from the bits with integer
operations (a bitcast intrinsic, not ``frexp``), ``s = f / (2 + f)``, fdlibm's minimax
polynomial in ``s**2`` and ``k ln 2`` in two parts. Within 1 ulp of glibc's ``log`` on all
normal positive floats (92.8 % bit-identical for u uniform on (0, 1], 98.7 % for u
log-uniform down to 2**-53); against the true values (``decimal``, 20 000 points of (0, 1]):
at most 0.76 ulp (libm: 0.51). No special cases: 0, negatives, inf, nan and subnormals give
finite wrong values (listed in its docstring). In a lane loop it is 1.1 ns per lane against
5.0 ns for libm's ``log`` (AVX-512, one thread).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, types
from numba.extending import intrinsic, overload

from capri_gym._jit import INLINE

__all__ = ["cos_sin_poly", "exp_poly", "log_poly", "select", "XMAX", "EXP_MIN"]

def select(c: bool, a: float, b: float) -> float:
    """``a if c else b`` as one LLVM ``select`` instruction (compiled): no branch, no phi."""
    return a if c else b


@intrinsic(prefer_literal=False)
def _select(typingctx, c, a, b):
    sig = types.float64(types.boolean, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.select(args[0], args[1], args[2])

    return sig, codegen


@overload(select, jit_options=INLINE)
def _select_overload(c, a, b):
    return lambda c, a, b: _select(c, a, b)


# 2/pi, and pi/2 = P1 + P2 + P3 + P4: P1..P3 have 33 significant bits (n*Pk exact for
# |n| < 2**20), P4 is the remainder rounded to 53 bits (fdlibm's pio2_1, pio2_2, pio2_3,
# pio2_3t; recomputed from pi to 400 bits, the residual is 7.4e-49).
_TWO_OVER_PI = 6.36619772367581382433e-01  # 0x3FE45F306DC9C883
_P1 = 1.57079632673412561417e+00  # 0x3FF921FB54400000
_P2 = 6.07710050630396597660e-11  # 0x3DD0B4611A600000
_P3 = 2.02226624871116645580e-21  # 0x3BA3198A2E000000
_P4 = 8.47842766036889956997e-32  # 0x397B839A252049C1

XMAX = 1.6e6
"""Largest |x| (rad) for which the reduction by pi/2 is exact (|n| < 2**20)."""

# sin(r) ~ r + r^3 (S1 + r^2 S2 + ... + r^10 S6) on [-pi/4, pi/4] (fdlibm __kernel_sin)
_S1 = -1.66666666666666324348e-01  # 0xBFC5555555555549
_S2 = 8.33333333332248946124e-03  # 0x3F8111111110F8A6
_S3 = -1.98412698298579493134e-04  # 0xBF2A01A019C161D5
_S4 = 2.75573137070700676789e-06  # 0x3EC71DE357B1FE7D
_S5 = -2.50507602534068634195e-08  # 0xBE5AE5E68A2B9CEB
_S6 = 1.58969099521155010221e-10  # 0x3DE5D93A5ACFD57C

# cos(r) ~ 1 - r^2/2 + r^4 (C1 + r^2 C2 + ... + r^10 C6) on [-pi/4, pi/4] (fdlibm __kernel_cos)
_C1 = 4.16666666666666019037e-02  # 0x3FA555555555554C
_C2 = -1.38888888888741095749e-03  # 0xBF56C16C16C15177
_C3 = 2.48015872894767294178e-05  # 0x3EFA01A019CB1590
_C4 = -2.75573143513906633035e-07  # 0xBE927E4F809C52AD
_C5 = 2.08757232129817482790e-09  # 0x3E21EE9EBDB4B1C4
_C6 = -1.13596475577881948265e-11  # 0xBDA8FAE9BE8838D4


@njit(**INLINE)
def cos_sin_poly(x: float) -> tuple[float, float]:
    """(cos x, sin x) by Cody-Waite reduction and minimax polynomials, branch-free.

    Parameters
    ----------
    x : float
        Angle (rad). Valid range ``|x| <= 64``; see the module docstring for larger values.

    Returns
    -------
    (float, float)
        ``(cos x, sin x)``, each within 1 ulp of libm's ``cos``/``sin`` for ``|x| <= 64``
        (measured on 2.1 million points and the edge cases; 96.9 % bit-identical).
        ``(nan, nan)`` for non-finite ``x``; accuracy loss beyond ``XMAX`` (module docstring).

    Notes
    -----
    Compiled, inlined, no calls, no tables: in a lane loop compiled without ``fastmath``
    the vectoriser turns it into packed (AVX2/AVX-512) arithmetic. Do not compile callers
    with ``fastmath``: reassociation would undo the error-free reduction steps.
    """
    ax = abs(x)
    fn = np.floor(x * _TWO_OVER_PI + 0.5)
    # r = x - fn*(P1 + P2 + P3 + P4) as hi + lo
    a = x - fn * _P1  # exact for |fn| < 2**20
    b = fn * _P2  # exact
    s = a - b  # TwoSum: a - b = s + e1 exactly
    bv = s - a
    e1 = (a - (s - bv)) - (b + bv)
    c = fn * _P3  # exact
    hi = s - c  # TwoSum: s - c = hi + e2 exactly
    cv = hi - s
    e2 = (s - (hi - cv)) - (c + cv)
    lo = (e1 + e2) - fn * _P4
    # beyond XMAX the products fn*Pk are rounded and lo (or hi, past 2**50) loses its
    # meaning: keep hi, clamped to [-1, 1], drop lo (the comparisons are false for nan,
    # which stays nan: inf - inf in `a` gives nan for x = +-inf)
    # (selects, not conditional expressions: branch-free in the lane loop; when numba still
    # copied this function's IR into the kernels, its SSA pass mis-scoped the phis of
    # conditional expressions and the lane loop was not vectorised)
    big = ax > XMAX
    h1 = select(hi > 1.0, 1.0, hi)
    h2 = select(h1 < -1.0, -1.0, h1)
    r = select(big, h2, hi)
    rlo = select(big, 0.0, lo)

    z = r * r
    # sin kernel with the tail rlo
    v = z * r
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    sn = r - ((z * (0.5 * rlo - v * rs) - rlo) - v * _S1)
    # cos kernel with the tail rlo
    z2 = z * z
    rc = z * (_C1 + z * (_C2 + z * _C3)) + z2 * z2 * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    cs = w + (((1.0 - w) - hz) + (z * rc - r * rlo))

    # quadrant q = fn mod 4 (exact in floating point): 0: (c, s), 1: (-s, c), 2: (-c, -s), 3: (s, -c)
    q = fn - 4.0 * np.floor(fn * 0.25)
    odd = (q == 1.0) | (q == 3.0)
    sin_src = select(odd, cs, sn)
    cos_src = select(odd, sn, cs)
    sin_out = select(q >= 2.0, -sin_src, sin_src)
    cos_out = select((q == 1.0) | (q == 2.0), -cos_src, cos_src)
    return cos_out, sin_out



# ---- exp -------------------------------------------------------------------------------------
_LOG2E = 1.4426950408889634  # 1/ln 2
_LN2_HI = 6.93147180369123816490e-01  # ln 2 cut into a 32-bit head (k * _LN2_HI exact) ...
_LN2_LO = 1.90821492927058770002e-10  # ... and its rest (fdlibm's ln2HI[0], ln2LO[0])
EXP_MIN = -700.0
"""Arguments below this are clamped (exp(-700) = 9.9e-305: the result is then that, not 0)."""


@intrinsic
def _pow2(typingctx, k):
    """2.0**k for an integral float k in [-1022, 1023], from its exponent bits."""
    sig = types.float64(types.float64)

    def codegen(context, builder, signature, args):
        i64 = llvm_ir.IntType(64)
        bits = builder.shl(builder.add(builder.fptosi(args[0], i64), i64(1023)), i64(52))
        return builder.bitcast(bits, llvm_ir.DoubleType())

    return sig, codegen


@njit(**INLINE)
def exp_poly(x: float) -> float:
    """exp(x) without a libm call, branch-free, for the fast mode's lane loops.

    Parameters
    ----------
    x : float
        Argument, valid for ``x <= 0`` (the tachometer burst's decay, its only caller);
        below ``EXP_MIN`` it is clamped to ``EXP_MIN``.

    Returns
    -------
    float
        exp(x), within 2 ulp of libm's ``exp`` on ``[EXP_MIN, 0]``
        (``tests/test_capri_gym/model/test_trig.py``).

    Notes
    -----
    ``k = floor(x / ln 2 + 0.5)``, ``r = x - k ln 2`` in two parts (Cody-Waite, ``|r| <=
    ln 2 / 2``), ``exp(r)`` by its Taylor series to degree 13 (truncation below 1e-17) in
    Horner form, times ``2**k`` built from the exponent bits. Arithmetic and selects only, so
    LLVM vectorises it.
    """
    xc = select(x < EXP_MIN, EXP_MIN, x)
    k = np.floor(xc * _LOG2E + 0.5)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (1.0 + r * (1.0 / 2.0 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (
        1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0 + r * (1.0 / 40320.0 + r * (
            1.0 / 362880.0 + r * (1.0 / 3628800.0 + r * (1.0 / 39916800.0 + r * (
                1.0 / 479001600.0 + r * (1.0 / 6227020800.0)))))))))))))
    return p * _pow2(k)


# ---- log -------------------------------------------------------------------------------------
# log(1+f) = 2 atanh(s) = log(1+s) - log(1-s) = 2s + s*R(s**2), s = f/(2+f); R(z) ~ z*(Lg1 + z*(Lg2
# + ... + z*Lg7)) on [0, 0.1716**2] (|s| <= (sqrt2-1)/(sqrt2+1) = 0.1716), |error| <= 2**-58.45:
# fdlibm e_log.c's minimax constants (their hex checked; the error bound recomputed with decimal)
_LG1 = 6.666666666666735130e-01  # 0x3FE5555555555593
_LG2 = 3.999999999940941908e-01  # 0x3FD999999997FA04
_LG3 = 2.857142874366239149e-01  # 0x3FD2492494229359
_LG4 = 2.222219843214978396e-01  # 0x3FCC71C51D8E78AF
_LG5 = 1.818357216161805012e-01  # 0x3FC7466496CB03DE
_LG6 = 1.531383769920937332e-01  # 0x3FC39A09D078C69F
_LG7 = 1.479819860511658591e-01  # 0x3FC2F112DF3E5244
_SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # bits of the double nearest sqrt(2)/2 (just above it)


@intrinsic
def _log_split(typingctx, x):
    """(k, z) with x = 2**k * z, z in [sqrt(2)/2, sqrt(2)), k as a float; for normal x > 0.

    From the bits: ``t = bits(x) - bits(sqrt(2)/2)`` (wrapping int64 arithmetic); its top 12
    bits, signed, are ``k`` and ``z`` has the bits ``(t & (2**52 - 1)) + bits(sqrt(2)/2)``. ``k`` is taken
    with a logical shift of ``t + 1023 * 2**52`` and turned into a float by the exponent trick
    (``bits(2**52) | (k + 1023)`` is the double ``2**52 + k + 1023``): plain AVX2 integer
    instructions, where a 64-bit arithmetic shift and an int64-to-double conversion are
    AVX-512 ones (``vpsraq``, ``vcvtqq2pd``) that LLVM emulates on AVX2. Compiled for
    haswell (AVX2 only) the lane loop is 4-wide ymm code, on this AVX-512 host 8-wide zmm.
    """
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        i64 = llvm_ir.IntType(64)
        f64 = llvm_ir.DoubleType()
        t = builder.sub(builder.bitcast(args[0], i64), i64(_SQRT_HALF_BITS))
        z = builder.bitcast(builder.add(builder.and_(t, i64((1 << 52) - 1)), i64(_SQRT_HALF_BITS)), f64)
        kb = builder.lshr(builder.add(t, i64(1023 << 52)), i64(52))  # k + 1023
        big = builder.bitcast(builder.or_(kb, i64(0x4330000000000000)), f64)  # 2**52 + k + 1023
        k = builder.fsub(big, f64(2.0**52 + 1023.0))
        return context.make_tuple(builder, signature.return_type, [k, z])

    return sig, codegen


@njit(**INLINE)
def log_poly(x: float) -> float:
    """Natural logarithm without a libm call, branch-free, for the fast mode's lane loops.

    Parameters
    ----------
    x : float
        Argument, valid for normal positive finite ``x`` (``2**-1022 <= x <= DBL_MAX``); its
        intended caller passes ``u = (m + 1) * 2**-53`` in ``[2**-53, 1]`` (Box-Muller).

    Returns
    -------
    float
        log(x), within 1 ulp of glibc's ``log`` for normal positive ``x`` (measured in
        ``tests/test_capri_gym/model/test_trig.py`` on 2.2 million points and 2350 edge cases: at most 1 ulp;
        bit-identical to libm for 92.8 % of u uniform on (0, 1], 98.7 % of u log-uniform on
        [2**-53, 1], 99.9 % of all normal floats). ``log_poly(1.0)`` is exactly ``+0.0``.
        Outside the valid range there is no special case and no error, and the result is
        finite: 0 and subnormals give a value in ``[-1023 ln 2, -1022 ln 2)`` =
        [-709.09, -708.40) (0 gives ``-1023 ln 2``, not -inf), +inf gives ``1024 ln 2`` =
        709.78, a negative normal ``x`` gives ``log|x| + 2048 ln 2`` (not nan), and nan, -inf
        and -0.0 give finite values (710.19 for the default quiet nan).

    Notes
    -----
    fdlibm's ``__ieee754_log`` scheme, without its branches: ``x = 2**k (1 + f)`` with
    ``1 + f`` in ``[sqrt(2)/2, sqrt(2))`` from the bits (``_log_split``; ``f = z - 1`` is exact),
    ``s = f / (2 + f)``, ``log(1 + f) = f - (f**2/2 - s (f**2/2 + R(s**2)))`` with fdlibm's
    minimax ``R`` (Lg1..Lg7), and ``k ln 2`` in two parts (``k * ln2_hi`` exact). fdlibm's
    branches are dropped, not turned into selects: its ``k == 0`` and ``f == 0`` cases give
    the same value as the general formula (``k = 0`` adds exact zeros; ``x = 1`` gives
    ``+0.0``), and its cheaper ``f - s (f - R)`` form for the middle of the interval, tried
    as a select (for -0.2 <= f <= 0.38), measured no better (same 1-ulp maximum,
    bit-identical fraction within 0.1 %) and about 20 % slower. Arithmetic, one division and
    integer bit operations only, so LLVM vectorises it; do not compile callers with
    ``fastmath`` (it would reassociate the compensated sum).
    """
    dk, z = _log_split(x)
    f = z - 1.0
    s = f / (2.0 + f)
    z2 = s * s
    w = z2 * z2
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z2 * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
