"""Lane-core helpers the tile and Philox tests share: PD inputs, bit-equality, compiled code."""

from __future__ import annotations

import llvmlite.binding as llvm
import numpy as np
from numba.core.caching import NullCache

from capri_gym.artefacts import get_profile
from capri_gym.artefacts.stages import A_DELAY
from capri_gym.controllers import get_controller
from capri_gym.controllers.laws import NO
from capri_gym.model import plant_array
from capri_gym.sim import SimConfig, tiles
from capri_gym.sim.tiles import _FLAG_FIELDS, TileSpec, _make_tile_kernel, run_tiles
from capri_gym.trajectories import make_reference

PD = get_controller("pd")
PD_GAINS = 0.25 * np.array([1500.0, 250.0, 30.0, 5.0])  # Table 3, trajectory 1, link-side SI


def lane_inputs(plant, profile, T, n, gains=None, traj=1):
    sim = SimConfig(T=T).resolved(get_profile(profile))
    P = plant_array(plant)
    A = get_profile(profile).to_array(plant, sim.Ts, sim.substeps)
    ref = make_reference(traj).sample(sim.T, sim.Ts)
    rng = np.random.default_rng(5)
    gains = PD_GAINS * rng.uniform(0.6, 1.4, (n, 4)) if gains is None else gains
    return dict(cid=PD.cid, gains=gains, options=np.zeros(NO), plants=P, beliefs=P,
                artefacts=A, ref=ref, x0=np.zeros(6), seeds=np.arange(n) % 5, sim=sim)


def same_lanes(a, b, full=False):
    np.testing.assert_array_equal(a.err, b.err)
    np.testing.assert_array_equal(a.cmd, b.cmd)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.t_end, b.t_end)
    if full:
        np.testing.assert_array_equal(a.full, b.full)


def has_avx2() -> bool:
    return bool(llvm.get_host_cpu_features().get("avx2", False))  # AVX-512 hosts have it too


def compiled_code(plant, monkeypatch, trig: str, noise: str = "pcg64") -> tuple[str, str]:
    """(LLVM IR, assembly) of the PD tile kernel on the paper artefacts, compiled here (not
    from the disk cache: the code is only kept then) and run once on 16 lanes."""
    kw = lane_inputs(plant, "paper", T=0.1, n=16)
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
