"""Counter-based noise (capri_gym.artefacts.philox): Philox4x32-10 as published, standard
normals, a pure function of (seed, row), the same bits in the scalar and exact lane cores,
and vector code in both lane cores."""

import math
import re

import numba
import numpy as np
import pytest
from _lanes import compiled_code, has_avx2, lane_inputs, same_lanes
from scipy import stats

from capri_gym import rollout_batch
from capri_gym.artefacts.philox import philox4x32, philox_rows
from capri_gym.sim import run_batch
from capri_gym.sim.tiles import run_tiles

M = 0xFFFFFFFF
KATS = [  # Random123's kat_vectors for philox4x32 with 10 rounds: counter, key, result
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((M, M, M, M), (M, M), (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@numba.njit
def _block(c, k):
    return philox4x32(c[0], c[1], c[2], c[3], k[0], k[1])


@pytest.mark.parametrize("counter, key, expected", KATS)
def test_philox4x32_10_gives_the_published_known_answers(counter, key, expected):
    out = _block(np.array(counter, dtype=np.uint64), np.array(key, dtype=np.uint64))
    assert tuple(int(w) for w in out) == expected


def test_rows_are_standard_normals_independent_across_columns_and_periods():
    n = 200_000
    x = philox_rows(11, 0, n)
    assert x.shape == (n, 7)
    tol = 5.0 / np.sqrt(n)
    assert np.all(np.abs(x.mean(axis=0)) < tol)
    assert np.all(np.abs(x.var(axis=0) - 1.0) < 5.0 * np.sqrt(2.0 / n))
    for c in range(7):
        assert stats.kstest(x[:, c], "norm").pvalue > 1e-4, c
    corr = np.corrcoef(np.concatenate([x[1:], x[:-1]], axis=1).T)  # the columns, and lag 1
    off = corr - np.eye(14)
    assert np.max(np.abs(off[:7, :7])) < tol and np.max(np.abs(off[:7, 7:])) < tol
    across = np.array([philox_rows(s, 0, 1)[0] for s in range(3000)])  # row 0 of many seeds
    assert stats.kstest(across.ravel(), "norm").pvalue > 1e-4


def test_a_row_is_a_pure_function_of_its_seed_and_row():
    whole = philox_rows(7, 0, 15)
    np.testing.assert_array_equal(philox_rows(7, 5, 10), whole[5:])
    for other in (philox_rows(8, 0, 15), philox_rows(7 + 2**32, 0, 15)):  # key: both halves
        assert not np.any(other == whole)
    assert not np.any(philox_rows(7, 2**32, 1) == whole[0])  # counter: both halves of the row


def test_an_off_stage_gives_zeros_and_leaves_the_other_stream_alone():
    both = philox_rows(3, 0, 50)
    tach_only = philox_rows(3, 0, 50, (False, True))
    pot_only = philox_rows(3, 0, 50, (True, False))
    assert np.all(tach_only[:, 0] == 0.0) and np.all(pot_only[:, 1:] == 0.0)
    np.testing.assert_array_equal(tach_only[:, 1:], both[:, 1:])
    np.testing.assert_array_equal(pot_only[:, 0], both[:, 0])


_LO, _HI = np.uint64(0xFFFFFFFF), np.uint64(32)


@numba.njit
def _words(seed, row, pair, stream):
    return philox4x32(row & _LO, row >> _HI, pair, stream, seed & _LO, seed >> _HI)


def test_box_muller_by_the_polynomials_gives_libms_normals_to_a_few_ulp():
    seed, n = 5, 20_000
    rows = philox_rows(seed, 0, n)
    ref = np.empty((n, 8))
    for r in range(n):  # the definition of the module docstring, with libm's log, cos, sin
        for p, stream in enumerate(((0, 0), (0, 1), (1, 1), (2, 1))):
            a, b, c, d = (int(w) for w in _words(np.uint64(seed), np.uint64(r), np.uint64(stream[0]),
                                                 np.uint64(stream[1])))
            u1 = ((a << 21 | b >> 11) + 1) * 2.0**-53
            u2 = (c << 21 | d >> 11) * 2.0**-53
            rho = math.sqrt(-2.0 * math.log(u1))
            th = 2 * math.pi * u2
            ref[r, 2 * p], ref[r, 2 * p + 1] = rho * math.cos(th), rho * math.sin(th)
    want = np.concatenate([ref[:, :1], ref[:, 2:]], axis=1)  # pot: pair 0's first; tach: pairs 1-3
    assert np.max(np.abs(rows - want) / np.maximum(1.0, np.abs(want))) < 8 * np.finfo(float).eps
    assert np.mean(rows == want) > 0.5  # mostly libm's very bits: the same numbers, not others


def test_bad_arguments_are_refused_naming_what_is_allowed(plant):
    with pytest.raises(ValueError, match=r"noise must be one of \('pcg64', 'philox'\), got 'mt'"):
        run_batch(**lane_inputs(plant, "paper", T=0.1, n=1), noise="mt")
    with pytest.raises(ValueError, match="noise must be one of"):
        run_tiles(**lane_inputs(plant, "paper", T=0.1, n=1), noise="mt")
    with pytest.raises(ValueError, match="noise must be one of"):
        rollout_batch("pd", T=0.1, noise="MT19937")
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*64\), got -1"):
        philox_rows(-1, 0, 1)


@pytest.mark.slow  # Philox lane kernels: a compile each
@pytest.mark.parametrize("profile", ["paper", "tach"])
def test_exact_lanes_equal_the_scalar_core_with_philox_noise_bit_for_bit(plant, profile):
    kw = dict(lane_inputs(plant, profile, T=1.0, n=21), seeds=np.arange(21) * 977)
    for full in (False, True):
        a = run_batch(**kw, record_full=full, noise="philox")
        same_lanes(a, run_tiles(**kw, record_full=full, noise="philox"), full)
    assert not np.array_equal(a.err, run_batch(**kw).err)  # another sequence than PCG64's


@pytest.mark.slow  # Philox lane kernels: a compile each
def test_philox_changes_the_noise_only(plant):
    kw = lane_inputs(plant, "ideal", T=1.0, n=5)  # no random stage: nothing to draw
    same_lanes(run_batch(**kw), run_batch(**kw, noise="philox"))
    same_lanes(run_tiles(**kw, trig="fast"), run_tiles(**kw, trig="fast", noise="philox"))


@pytest.mark.slow  # Philox lane kernels: a compile each
@pytest.mark.parametrize("threads", [1, 2])
def test_a_philox_lane_equals_lane_k_of_any_batch(plant, threads):
    kw = dict(lane_inputs(plant, "paper", T=0.5, n=40), seeds=np.arange(40) + 2**40)
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        whole = run_tiles(**kw, trig="fast", noise="philox")
        for n in (1, 5, 17, 40):
            part = run_tiles(**dict(kw, gains=kw["gains"][-n:], seeds=kw["seeds"][-n:]), trig="fast",
                             noise="philox")
            np.testing.assert_array_equal(part.err, whole.err[-n:])
            np.testing.assert_array_equal(part.cmd, whole.cmd[-n:])
    finally:
        numba.set_num_threads(previous)


@pytest.mark.slow  # Philox lane kernels: a compile each
@pytest.mark.skipif(not has_avx2(), reason="the vector-code check is for AVX2 hosts")
@pytest.mark.parametrize("trig", ["exact", "fast"])
def test_the_lane_kernels_compute_philox_noise_in_vector_code(plant, monkeypatch, trig):
    ir, asm = compiled_code(plant, monkeypatch, trig, noise="philox")
    # Philox's 32 x 32 -> 64-bit products as packed vpmuludq (4 lanes on ymm, 8 on zmm); the
    # Box-Muller log as a polynomial in both modes; no PCG64 draw is left
    assert len(re.findall(r"\bvpmuludq\s+[^\n]*[yz]mm", asm)) >= 40
    assert re.search(r"mul (nuw )?(nsw )?<(4|8) x i64>", ir)
    assert not re.search(r"@(llvm\.)?log(\.v\d+f64|\.f64)?\(", ir)
    assert "standard_normal" not in ir
    if trig == "fast":  # and the fast mode has no trig call at all
        assert not re.search(r"@(llvm\.)?(sin|cos|sincos)(\.v\d+f64|\.f64)?\(", ir)


@pytest.mark.slow  # Philox lane kernels: a compile each
def test_rollouts_record_a_noise_other_than_the_default():
    r = rollout_batch("sli", T=0.2, seeds=[0, 1], core="fast", noise="philox")
    assert r.provenance["noise"] == "philox" and r.provenance["core"] == "fast"
    assert "noise" not in rollout_batch("sli", T=0.2, seeds=[0]).provenance


@pytest.mark.slow  # Philox lane kernels: a compile each
def test_philox_runs_have_the_statistics_of_pcg64_runs(plant):
    """The same 64 lanes on both noises: the measured link error (pot noise) and the commands
    (tach noise through the law) agree in mean square within 3 standard errors."""
    kw = dict(lane_inputs(plant, "paper", T=1.0, n=64), seeds=np.arange(64))
    runs = [run_tiles(**kw, trig="fast", noise=noise) for noise in ("pcg64", "philox")]
    for pick in (lambda r: r.err[:, 100:, 2] - r.err[:, 100:, 1], lambda r: r.cmd[:, 100:, 1]):
        a, b = (np.mean(pick(r) ** 2, axis=1) for r in runs)  # per lane
        se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
        assert abs(a.mean() - b.mean()) < 3.0 * se, (a.mean(), b.mean(), se)
        assert not np.array_equal(a, b)


def test_agreement_candidates_and_the_failure_rule():
    from capri_gym.bench.agreement import _failures_agree, parse_candidate

    assert parse_candidate("fast") == ("fast", "pcg64")
    assert parse_candidate("exact:philox") == ("exact", "philox")
    with pytest.raises(ValueError, match="is the reference exact:pcg64"):
        parse_candidate("exact")
    with pytest.raises(ValueError, match=r"core must be one of \('exact', 'fast'\), got 'gpu'"):
        parse_candidate("gpu:philox")
    with pytest.raises(ValueError, match="noise must be one of"):
        parse_candidate("fast:mt")
    assert _failures_agree(3, 3, True) and not _failures_agree(25, 27, True)
    assert _failures_agree(25, 27, False) and not _failures_agree(0, 5, False)  # 2 sqrt(5) < 5
