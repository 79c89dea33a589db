"""The benchmark's pieces run and agree (speed itself is measured by ``capri bench``, not here)."""

import numpy as np
import pytest

from capri_gym.bench import suite as bench


def test_naive_baseline_follows_the_compiled_loop():
    """The naive loop (solve_ivp per hold) tracks the same closed loop as the compiled core."""
    from capri_gym import rollout

    naive = bench.naive_episode("sli", 0.05)
    fast = rollout("sli", traj=1, gains="paper:1", T=0.05, seed=0, artefacts="paper")
    assert naive["seconds"] > 0
    assert naive["max_abs_e12"] == pytest.approx(np.max(np.abs(fast.e[1:, 1])), rel=1e-3)


def test_env_single_and_batched_lane_are_identical():
    out = bench._identity("c4", 0.5)
    assert out["identical"], out["values"]


def test_report_marks_missed_targets():
    assert bench._verdict(500.0, 1000.0, True) == "missed by 2.0x"
    assert bench._verdict(0.5, 1.0, False) == "met"
