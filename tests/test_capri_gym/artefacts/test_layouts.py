"""The stage layouts are declared once, by name: offsets, sizes, starting state and flags follow."""

from __future__ import annotations

import numpy as np

from capri_gym.artefacts import stages
from capri_gym.artefacts.stages import Layout


def _offsets(prefix: str) -> dict[str, int]:
    return {k: v for k, v in vars(stages).items() if k.startswith(prefix) and isinstance(v, int)}


def test_each_layout_is_dense_and_every_field_has_a_name():
    for prefix, size in (("A_", stages.NA), ("S_", stages.NS)):
        offsets = _offsets(prefix)
        assert sorted(offsets.values()) == list(range(size)), prefix


def test_the_starting_state_and_the_flags_come_from_the_declaration():
    start = np.zeros(stages.NS)
    start[[stages.S_SINCE, stages.S_SINCE1]] = -1.0  # no burst running on either tachometer
    assert stages.S_START == tuple(start)
    assert stages.A_FLAGS == (stages.A_DAC_ON, stages.A_ENC_ON, stages.A_POT_ON, stages.A_POT_ABS,
                              stages.A_VEL_ON, stages.A_TACH_ON, stages.A_TACH_CLIP)
    assert (stages.S_SAT1, stages.S_RUN1, stages.S_SINCE1) == tuple(
        o + 3 for o in (stages.S_SAT, stages.S_RUN, stages.S_SINCE))
    assert set(stages.S_MEASURE) | set(stages.S_DELAY) == set(range(stages.NS))
    assert not set(stages.S_MEASURE) & set(stages.S_DELAY)


def test_reset_writes_the_declared_start():
    S = np.full(stages.NS, 7.0)
    stages._reset_state(S)
    assert tuple(S) == stages.S_START


def test_a_layout_hands_out_offsets_in_order():
    L = Layout()
    a = L.field()
    b = L.field(start=2.0, flag=True)
    (c0, d0), (c1, d1) = L.channels(2, start=(0.0, -1.0))
    assert (a, b, c0, d0, c1, d1) == (0, 1, 2, 3, 4, 5)
    assert L.size == 6 and L.flags == (1,) and L.start == (0.0, 2.0, 0.0, -1.0, 0.0, -1.0)
