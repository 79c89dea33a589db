"""The lane-vector core (capri_gym.sim.tiles): bit-identical to the scalar core in the exact
trig mode, independent of batching, vector code, and the fast mode within its tolerance."""

import re

import llvmlite.binding as llvm
import numba
import numpy as np
import pytest
from numba.core.caching import NullCache

from capri_gym.artefacts import get_profile
from capri_gym.artefacts.stages import A_DELAY
from capri_gym.controllers import get_controller
from capri_gym.controllers.laws import NO
from capri_gym.model import plant_array
from capri_gym.sim import SimConfig, run_batch, tiles
from capri_gym.sim.core import OK
from capri_gym.sim.tiles import _FLAG_FIELDS, TILE, TileSpec, _make_tile_kernel, run_tiles
from capri_gym.trajectories import make_reference

PD = get_controller("pd")
PD_GAINS = 0.25 * np.array([1500.0, 250.0, 30.0, 5.0])  # Table 3, trajectory 1, link-side SI


def _inputs(plant, profile, T, n, gains=None, traj=1):
    sim = SimConfig(T=T).resolved(get_profile(profile))
    P = plant_array(plant)
    A = get_profile(profile).to_array(plant, sim.Ts, sim.substeps)
    ref = make_reference(traj).sample(sim.T, sim.Ts)
    rng = np.random.default_rng(5)
    gains = PD_GAINS * rng.uniform(0.6, 1.4, (n, 4)) if gains is None else gains
    return dict(cid=PD.cid, gains=gains, options=np.zeros(NO), plants=P, beliefs=P,
                artefacts=A, ref=ref, x0=np.zeros(6), seeds=np.arange(n) % 5, sim=sim)


def _same(a, b, full=False):
    np.testing.assert_array_equal(a.err, b.err)
    np.testing.assert_array_equal(a.cmd, b.cmd)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.t_end, b.t_end)
    if full:
        np.testing.assert_array_equal(a.full, b.full)


@pytest.mark.parametrize("profile", ["ideal", "paper"])
def test_exact_tiles_equal_the_scalar_core_bit_for_bit(plant, profile):
    kw = _inputs(plant, profile, T=1.0, n=21)  # 21 lanes: one full tile and one padded
    for full in (False, True):
        _same(run_batch(**kw, record_full=full), run_tiles(**kw, record_full=full), full)


def test_diverging_lanes_are_parked_and_blanked_as_in_the_scalar_core(plant):
    gains = np.array([PD_GAINS, -50 * PD_GAINS, PD_GAINS, np.full(4, np.nan)] * 5)
    kw = _inputs(plant, "ideal", T=3.0, n=20, gains=gains)
    with pytest.raises(ValueError, match="finite"):
        run_tiles(**kw)
    kw["gains"] = gains[np.isfinite(gains).all(axis=1)]
    kw["seeds"] = np.arange(kw["gains"].shape[0])
    a, b = run_batch(**kw, record_full=True), run_tiles(**kw, record_full=True)
    assert (b.status != OK).sum() == 5 and (b.status == OK).sum() == 10
    _same(a, b, full=True)
    # a tile whose lanes have all stopped ends early, its traces blanked to the end
    bad = dict(kw, gains=np.tile(-50 * PD_GAINS, (TILE, 1)), seeds=np.arange(TILE))
    a, b = run_batch(**bad), run_tiles(**bad)
    assert np.all(b.status != OK) and np.all(np.isnan(b.err[:, -1]))
    _same(a, b)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_lane_equals_lane_k_of_any_batch(plant, threads):
    kw = _inputs(plant, "paper", T=0.5, n=40)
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


def _has_avx2() -> bool:
    return bool(llvm.get_host_cpu_features().get("avx2", False))  # AVX-512 hosts have it too


def compiled_code(plant, monkeypatch, trig: str, noise: str = "pcg64") -> tuple[str, str]:
    """(LLVM IR, assembly) of the PD tile kernel on the paper artefacts, compiled here (not
    from the disk cache: the code is only kept then) and run once on 16 lanes."""
    kw = _inputs(plant, "paper", T=0.1, n=16)
    A = kw["artefacts"]
    spec = TileSpec(cid=PD.cid, n_gains=4, substeps=kw["sim"].substeps, n_delay=int(A[A_DELAY]),
                    flags=tuple(float(A[f] != 0.0) for f in _FLAG_FIELDS), friction=False,
                    trig=trig, noise=noise)
    kernel = _make_tile_kernel(spec)
    kernel._cache = NullCache()
    monkeypatch.setitem(tiles._KERNELS, spec, kernel)
    run_tiles(**kw, trig=trig, noise=noise)
    assert kernel.signatures
    return "\n".join(kernel.inspect_llvm().values()), "\n".join(kernel.inspect_asm().values())


@pytest.mark.slow  # compiles fresh kernels for their code
@pytest.mark.skipif(not _has_avx2(), reason="the vector-code check is for AVX2 hosts")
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
    kw = _inputs(plant, "ideal", T=2.0, n=16)
    exact, fast = run_tiles(**kw), run_tiles(**kw, trig="fast")
    assert np.all(exact.status == OK) and np.all(fast.status == OK)
    assert 0.0 < np.max(np.abs(fast.err - exact.err)) < 1e-9


def test_bad_trig_mode_is_refused_naming_the_choices(plant):
    with pytest.raises(ValueError, match="exact.*fast.*'quick'"):
        run_tiles(**_inputs(plant, "ideal", T=0.1, n=1), trig="quick")
