"""The lane-vector core (capri_gym.sim.tiles): bit-identical to the scalar core in the exact
trig mode, independent of batching, vector code, and the fast mode within its tolerance."""

import re

import numba
import numpy as np
import pytest
from _lanes import PD_GAINS, compiled_code, has_avx2, lane_inputs, same_lanes

from capri_gym.sim import run_batch
from capri_gym.sim.core import OK
from capri_gym.sim.tiles import TILE, run_tiles


@pytest.mark.parametrize("profile", ["ideal", "paper"])
def test_exact_tiles_equal_the_scalar_core_bit_for_bit(plant, profile):
    kw = lane_inputs(plant, profile, T=1.0, n=21)  # 21 lanes: one full tile and one padded
    for full in (False, True):
        same_lanes(run_batch(**kw, record_full=full), run_tiles(**kw, record_full=full), full)


def test_diverging_lanes_are_parked_and_blanked_as_in_the_scalar_core(plant):
    gains = np.array([PD_GAINS, -50 * PD_GAINS, PD_GAINS, np.full(4, np.nan)] * 5)
    kw = lane_inputs(plant, "ideal", T=3.0, n=20, gains=gains)
    with pytest.raises(ValueError, match="finite"):
        run_tiles(**kw)
    kw["gains"] = gains[np.isfinite(gains).all(axis=1)]
    kw["seeds"] = np.arange(kw["gains"].shape[0])
    a, b = run_batch(**kw, record_full=True), run_tiles(**kw, record_full=True)
    assert (b.status != OK).sum() == 5 and (b.status == OK).sum() == 10
    same_lanes(a, b, full=True)
    # a tile whose lanes have all stopped ends early, its traces blanked to the end
    bad = dict(kw, gains=np.tile(-50 * PD_GAINS, (TILE, 1)), seeds=np.arange(TILE))
    a, b = run_batch(**bad), run_tiles(**bad)
    assert np.all(b.status != OK) and np.all(np.isnan(b.err[:, -1]))
    same_lanes(a, b)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_lane_equals_lane_k_of_any_batch(plant, threads):
    kw = lane_inputs(plant, "paper", T=0.5, n=40)
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        whole = run_tiles(**kw)
        for n in (1, 5, 17, 40):
            part = run_tiles(**dict(kw, gains=kw["gains"][-n:], seeds=kw["seeds"][-n:]))
            np.testing.assert_array_equal(part.err, whole.err[-n:])
            np.testing.assert_array_equal(part.cmd, whole.cmd[-n:])
        one = run_batch(**dict(kw, gains=kw["gains"][7], seeds=kw["seeds"][7:8]))
        np.testing.assert_array_equal(one.err[0], whole.err[7])
    finally:
        numba.set_num_threads(previous)


@pytest.mark.slow  # compiles fresh kernels for their code
@pytest.mark.skipif(not has_avx2(), reason="the vector-code check is for AVX2 hosts")
@pytest.mark.parametrize("trig", ["exact", "fast"])
def test_the_compiled_lane_kernels_are_vector_code(plant, monkeypatch, trig):
    ir, asm = compiled_code(plant, monkeypatch, trig)
    # the period's arithmetic is vector code (4 lanes per AVX2 instruction, 8 where the host
    # has AVX-512 and LLVM picks zmm): hundreds of packed multiplies
    assert len(re.findall(r"fmul <(4|8) x double>", ir)) > 100
    assert len(re.findall(r"\bvmulpd\s+[^\n]*[yz]mm", asm)) > 100
    if trig == "exact":  # libm's sincos per lane (bit-identical): widened, then split again
        assert re.search(r"llvm\.sincos\.v(4|8)f64", ir)
    else:  # the polynomials: no trig call at all, and no libm call left in the vector loop
        assert not re.search(r"@(llvm\.)?(sin|cos|sincos)(\.v\d+f64|\.f64)?\(", ir)
        assert not re.search(r"llvm\.exp\.v\d+f64", ir)  # (the noise generator's own exp stays scalar)
        assert not re.search(r"llvm\.sincos\.v\d+f64", ir)


def test_fast_trig_is_within_1e_9_rad_of_exact_with_ideal_sensors(plant):
    kw = lane_inputs(plant, "ideal", T=2.0, n=16)
    exact, fast = run_tiles(**kw), run_tiles(**kw, trig="fast")
    assert np.all(exact.status == OK) and np.all(fast.status == OK)
    assert 0.0 < np.max(np.abs(fast.err - exact.err)) < 1e-9


def test_bad_trig_mode_is_refused_naming_the_choices(plant):
    with pytest.raises(ValueError, match="exact.*fast.*'quick'"):
        run_tiles(**lane_inputs(plant, "ideal", T=0.1, n=1), trig="quick")
