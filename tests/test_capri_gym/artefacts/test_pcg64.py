"""The compiled noise streams equal NumPy's: SeedSequence seeding, PCG64 outputs, the ziggurat
normal, and the noise rows of the core's draw routine (issue 26: the env's reset seeds and
draws them in compiled code)."""

import numpy as np
import pytest

from capri_gym.artefacts.config import noise_blocks, streams
from capri_gym.artefacts.pcg64 import (
    draw_noise_native,
    next_double,
    next_uint64,
    seed_stream,
    standard_normal,
)

SEEDS = [0, 1, 5, 2**32 - 1, 2**32, 2**63 - 2, *np.random.default_rng(0).integers(0, 2**63 - 1, 12).tolist()]


def _numpy_stream(seed: int, spawn: int) -> np.random.PCG64:
    return np.random.PCG64(np.random.SeedSequence(entropy=seed, spawn_key=(spawn,)))


@pytest.mark.parametrize("seed", SEEDS)
def test_seeding_raw_outputs_and_normals_equal_numpy(seed):
    st = np.zeros(4, dtype=np.uint64)
    for spawn in range(3):
        seed_stream(seed, spawn, st)
        ref = _numpy_stream(seed, spawn)
        state = ref.state["state"]
        mine = (int(st[0]) << 64 | int(st[1]), int(st[2]) << 64 | int(st[3]))
        assert mine == (state["state"], state["inc"])
        assert [next_uint64(st) for _ in range(64)] == ref.random_raw(64).tolist()
        gen = np.random.Generator(ref)
        assert np.array_equal([standard_normal(st) for _ in range(4000)], gen.standard_normal(4000))
        assert next_double(st) == gen.random()


def test_noise_rows_equal_the_core_routine_on_the_same_streams():
    st = np.zeros((2, 4), dtype=np.uint64)
    for seed, stages in ((7, (True, True)), (2**40 + 3, (False, True)), (11, (True, False))):
        seed_stream(seed, 0, st[0])
        seed_stream(seed, 1, st[1])
        rows = np.zeros((300, 7))
        draw_noise_native(stages[0], stages[1], st[0], st[1], rows, 0, 100)  # in two draws: one sequence
        draw_noise_native(stages[0], stages[1], st[0], st[1], rows, 100, 300)
        pot, tach, _ = streams(seed)
        assert np.array_equal(rows, noise_blocks(stages, pot, tach, 300))
