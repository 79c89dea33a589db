"""The fast mode's kernels: cos_sin_poly, exp_poly and log_poly are within 1 ulp of libm and vectorise."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from llvmlite import binding as llvm
from numba import njit

from capri_gym.model.trig import EXP_MIN, XMAX, cos_sin_poly, exp_poly, log_poly


@njit(error_model="numpy", boundscheck=False)
def _lanes(x, c, s):
    for j in range(x.shape[0]):
        c[j], s[j] = cos_sin_poly(x[j])


def _poly(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.ascontiguousarray(x, dtype=np.float64)
    c, s = np.empty_like(x), np.empty_like(x)
    _lanes(x, c, s)
    return c, s


def _libm(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([math.cos(v) for v in x.tolist()]), np.array([math.sin(v) for v in x.tolist()]))


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Floats between a and b: integer views mapped to one monotone scale (-0.0 = +0.0)."""
    def order(v):
        i = np.ascontiguousarray(v, dtype=np.float64).view(np.int64)
        return np.where(i < 0, np.iinfo(np.int64).min - i, i)
    return np.abs(order(a) - order(b))


def _edge_cases() -> np.ndarray:
    base = [0.0, -0.0, 1e-300, -1e-300, 1e-8, -1e-8, 5e-324, 2.0**-1022, 1e-20, 64.0, -64.0, 40.0, 20.0]
    base += [k * math.pi / 4 for k in range(-81, 82)]  # multiples of pi/4 (so of pi/2 too)
    base += [math.nextafter(math.pi / 4, 0.0), math.nextafter(math.pi / 4, 1.0)]  # kernel edges
    out = []
    for v in base:
        w = v
        for _ in range(4):  # neighbours: 4 floats up and down, covering the double nearest k*pi/4
            w = np.nextafter(w, np.inf)
            out.append(w)
        w = v
        for _ in range(4):
            w = np.nextafter(w, -np.inf)
            out.append(w)
        out.append(v)
    return np.array(out)


def _report(name: str, x: np.ndarray) -> tuple[int, float, int, float]:
    c, s = _poly(x)
    rc, rs = _libm(x)
    uc, us = _ulps(c, rc), _ulps(s, rs)
    exact_c, exact_s = float(np.mean(uc == 0)), float(np.mean(us == 0))
    print(f"{name}: {x.size} points; cos max {uc.max()} ulp, {exact_c:.2%} bit-exact; "
          f"sin max {us.max()} ulp, {exact_s:.2%} bit-exact")
    return int(uc.max()), exact_c, int(us.max()), exact_s


def test_within_one_ulp_of_libm_on_the_core_range():
    rng = np.random.default_rng(20260)
    x = np.concatenate([rng.uniform(-64.0, 64.0, 1_000_000),
                        np.linspace(-64.0, 64.0, 1_000_001),  # evenly spread, both ends included
                        rng.uniform(-1.0, 1.0, 100_000)])  # small |x|: n = 0 and +-1
    max_c, exact_c, max_s, exact_s = _report("|x| <= 64", x)
    assert max_c <= 1 and max_s <= 1
    # most results have libm's bits (measured about 97 %): a kernel off by a constant would not
    assert exact_c > 0.9 and exact_s > 0.9


def test_within_one_ulp_of_libm_on_the_edge_cases():
    x = _edge_cases()
    max_c, _, max_s, _ = _report("edge cases", x)
    assert max_c <= 1 and max_s <= 1


def test_signed_zero_and_tiny_arguments_are_exact():
    x = np.array([0.0, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, 1e-8, -1e-8, 2.0**-30])
    c, s = _poly(x)
    rc, rs = _libm(x)
    assert (c.tobytes(), s.tobytes()) == (rc.tobytes(), rs.tobytes())  # sign of zero included
    assert math.copysign(1.0, s[1]) == -1.0


def test_reduction_stays_within_one_ulp_up_to_xmax():
    rng = np.random.default_rng(7)
    x = rng.uniform(64.0, XMAX, 200_000) * rng.choice([-1.0, 1.0], 200_000)
    max_c, _, max_s, _ = _report("64 < |x| <= XMAX", x)
    assert max_c <= 1 and max_s <= 1


def test_non_finite_gives_nan():
    c, s = _poly(np.array([np.inf, -np.inf, np.nan, -np.nan]))
    assert np.isnan(c).all() and np.isnan(s).all()


def test_beyond_xmax_the_documented_accuracy_loss():
    """|x| in (XMAX, 2**50]: the result of an argument within |x| * 2**-52 of x; beyond: bounded."""
    rng = np.random.default_rng(11)
    x = 2.0 ** rng.uniform(math.log2(XMAX), 50.0, 100_000) * rng.choice([-1.0, 1.0], 100_000)
    c, s = _poly(x)
    rc, rs = _libm(x)
    bound = np.abs(x) * 2.0**-52  # measured: 0.5 of this
    assert (np.abs(c - rc) <= bound).all() and (np.abs(s - rs) <= bound).all()
    huge = np.array([2.0**50, 1e15, 1e300, -1e300, np.finfo(np.float64).max, -np.finfo(np.float64).max])
    c, s = _poly(huge)
    assert np.isfinite(c).all() and np.isfinite(s).all()
    assert (np.abs(c) <= 1.0).all() and (np.abs(s) <= 1.0).all()
    assert np.allclose(c * c + s * s, 1.0, rtol=0.0, atol=1e-12)


def test_vector_lanes_have_the_bits_of_scalar_calls():
    """The vector body and the scalar remainder loop round alike: lane position changes nothing."""
    x = np.random.default_rng(3).uniform(-40.0, 40.0, 259)
    c, s = _poly(x)
    scalar = [cos_sin_poly(v) for v in x.tolist()]
    assert c.tobytes() == np.array([p[0] for p in scalar]).tobytes()
    assert s.tobytes() == np.array([p[1] for p in scalar]).tobytes()


def _host_has(feature: str) -> bool:
    return llvm.get_host_cpu_features().get(feature, False)


@pytest.mark.skipif(not _host_has("avx2"), reason="the host CPU has no AVX2 (no ymm double vectors)")
def test_a_lane_loop_compiles_to_vector_code_without_libm_calls():
    x = np.linspace(-40.0, 40.0, 256)
    _poly(x)
    sig = _lanes.signatures[0]
    ir = _lanes.inspect_llvm(sig)
    asm = _lanes.inspect_asm(sig)
    vec = r"<(4|8|16) x double>"
    assert re.search(rf"= fmul {vec}", ir), "no packed double multiply in the IR"
    assert re.search(rf"= f(add|sub) {vec}", ir), "no packed double add in the IR"
    calls = re.findall(r"call [^@\n]*@([\w.$]+)", ir)
    trig = [f for f in calls if re.fullmatch(r"(llvm\.)?(sin|cos|sincos)(\.\w+)*|_ZGV\w+", f)]
    assert trig == [], f"trig calls left in the lane loop: {trig}"
    assert re.search(r"\bv(mul|add|sub)pd\s+[^\n]*%[yz]mm", asm), "no ymm/zmm arithmetic in the asm"
    assert not re.search(r"\bcall\w*\s+[^\n]*\b(sin|cos|sincos)\b", asm)


@njit(cache=False, error_model="numpy", boundscheck=False)
def _exp_lanes(x, out):
    for i in range(x.shape[0]):
        out[i] = exp_poly(x[i])


def test_exp_poly_is_within_one_ulp_of_libm_and_vector_code():
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(EXP_MIN, 0.0, 500_000), -np.logspace(-300, 2.8, 50_000),
                        [0.0, -0.0, EXP_MIN, -1e-10, -math.log(2.0), -0.5 * math.log(2.0)]])
    out = np.empty_like(x)
    _exp_lanes(x, out)
    ref = np.array([math.exp(v) for v in x])
    ulp = np.abs(out.view(np.int64) - ref.view(np.int64))
    assert ulp.max() <= 1 and np.mean(ulp == 0) > 0.85
    below = np.empty(2)
    _exp_lanes(np.array([-800.0, -1e6]), below)  # clamped: exp(EXP_MIN), tiny and finite
    assert np.all(below == math.exp(EXP_MIN))
    ir = "\n".join(_exp_lanes.inspect_llvm().values())
    assert re.search(r"fmul <(4|8|16) x double>", ir)
    assert not re.search(r"@(llvm\.)?exp(\.v\d+f64|\.f64)?\(", ir)


@njit(cache=False, error_model="numpy", boundscheck=False)
def _log_lanes(x, out):
    for i in range(x.shape[0]):
        out[i] = log_poly(x[i])


def _log(x) -> np.ndarray:
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    _log_lanes(x, out)
    return out


def _log_report(name: str, x: np.ndarray) -> tuple[int, float]:
    d = _ulps(_log(x), np.array([math.log(v) for v in x.tolist()]))
    exact = float(np.mean(d == 0))
    print(f"log {name}: {x.size} points; max {d.max()} ulp, {exact:.2%} bit-exact")
    return int(d.max()), exact


def test_log_poly_is_within_one_ulp_of_libm_on_the_unit_interval():
    """The Box-Muller draws u = (m + 1) 2**-53, uniform in u and log-uniform down to 2**-53."""
    rng = np.random.default_rng(53)
    m = rng.integers(0, 2**53, 1_000_000, dtype=np.uint64)
    u = (m + np.uint64(1)).astype(np.float64) * 2.0**-53  # exact: m + 1 <= 2**53
    max_u, exact_u = _log_report("u uniform", u)
    max_l, exact_l = _log_report("u log-uniform", 2.0 ** rng.uniform(-53.0, 0.0, 1_000_000))
    # the rest of the valid range, all normal positive floats (measured: 99.9 % bit-exact)
    max_w, exact_w = _log_report("normal floats", 2.0 ** rng.uniform(-1022.0, 1024.0, 200_000))
    assert max_u <= 1 and max_l <= 1 and max_w <= 1
    # measured about 93 %, 99 % and 99.9 %: a kernel off by a constant would not be
    assert exact_u > 0.9 and exact_l > 0.95 and exact_w > 0.95


def _log_edge_cases() -> np.ndarray:
    base = [1.0, 2.0**-53, 0.5, 2.0**-1022, np.finfo(np.float64).max, 1.0 - 2.0**-53]
    base += [2.0**-k for k in range(0, 61)] + [2.0**k for k in range(1, 1024, 37)]  # powers of two
    base += [math.sqrt(0.5) * 2.0**-k for k in range(-1, 61)]  # the reduction's threshold, each binade
    base += [1.0 - 2.0**-k for k in range(1, 54)] + [1.0 + 2.0**-k for k in range(1, 53)]  # near 1
    out = []
    for v in base:
        lo = hi = v
        for _ in range(4):  # 4 floating-point neighbours either side (positive normals only)
            lo, hi = math.nextafter(lo, 0.0), math.nextafter(hi, math.inf)
            out += [lo, hi]
        out.append(v)
    x = np.array(out)
    return x[np.isfinite(x) & (x >= 2.0**-1022)]


def test_log_poly_is_within_one_ulp_of_libm_on_the_edge_cases():
    max_e, _ = _log_report("edge cases", _log_edge_cases())
    assert max_e <= 1


def test_log_poly_of_one_is_zero_and_outside_the_range_as_documented():
    one = _log(np.array([1.0]))
    assert one.tobytes() == np.array([0.0]).tobytes()  # +0.0, the sign included
    assert log_poly(1.0) == 0.0 and math.copysign(1.0, log_poly(1.0)) == 1.0
    ln2 = math.log(2.0)
    # no special cases, finite results (the docstring's list): 0 and subnormals are read as
    # 2**-1023 (1 + mantissa), +inf as 2**1024, a negative x as |x| 2**2048
    rng = np.random.default_rng(1)
    sub = rng.integers(1, 2**52, 10_000, dtype=np.int64).view(np.float64)
    out = _log(np.concatenate([[0.0, 5e-324], sub]))
    assert np.isclose(out[0], -1023 * ln2, rtol=1e-15, atol=0.0)
    assert (out >= -1023 * ln2 - 1e-12).all() and (out < -1022 * ln2).all()
    assert np.isclose(_log(np.array([np.inf]))[0], 1024 * ln2, rtol=1e-15, atol=0.0)
    assert np.isfinite(_log(np.array([np.nan, -np.nan, -np.inf, -0.0]))).all()
    neg = -(2.0 ** rng.uniform(-1022.0, 1023.0, 10_000))
    assert np.allclose(_log(neg), np.log(-neg) + 2048 * ln2, rtol=1e-15, atol=1e-12)


def test_log_poly_lanes_have_the_bits_of_scalar_calls():
    x = 2.0 ** np.random.default_rng(4).uniform(-60.0, 0.0, 259)
    assert _log(x).tobytes() == np.array([log_poly(v) for v in x.tolist()]).tobytes()


@pytest.mark.skipif(not _host_has("avx2"), reason="the host CPU has no AVX2 (no ymm double vectors)")
def test_log_lane_loop_compiles_to_vector_code_without_log_calls():
    _log(np.linspace(2.0**-53, 1.0, 256))
    sig = _log_lanes.signatures[0]
    ir = _log_lanes.inspect_llvm(sig)
    asm = _log_lanes.inspect_asm(sig)
    vec = r"<(4|8|16) x double>"
    assert re.search(rf"= fdiv {vec}", ir), "no packed double division in the IR"
    assert re.search(rf"= fmul {vec}", ir) and re.search(rf"= f(add|sub) {vec}", ir)
    assert re.search(r"= (lshr|sub|and|add) <(4|8|16) x i64>", ir), "the bit split is not vectorised"
    calls = re.findall(r"call [^@\n]*@([\w.$]+)", ir)
    logs = [f for f in calls if re.fullmatch(r"(llvm\.)?(log|log2|log10|log1p|frexp)(\.\w+)*|_ZGV\w+", f)]
    assert logs == [], f"log calls left in the lane loop: {logs}"
    assert re.search(r"\bvdivpd\s+[^\n]*%[yz]mm", asm), "no ymm/zmm division in the asm"
    assert re.search(r"\bv(mul|add|sub)pd\s+[^\n]*%[yz]mm", asm), "no ymm/zmm arithmetic in the asm"
    assert not re.search(r"\bcall\w*\s+[^\n]*\b(log|log2|log10|log1p|frexp)\b", asm)
