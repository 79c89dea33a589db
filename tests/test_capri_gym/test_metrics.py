"""The section-5 metrics: hand-computable cases and the compiled pass against numpy's."""

from __future__ import annotations

import numpy as np
import pytest

from capri_gym.metrics import PAPER_ERR_UNIT, _peaks_and_counts, compute_metrics


def _traces(n_lanes: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    err = rng.normal(0.0, 0.01, (n_lanes, n + 1, 3))
    cmd = rng.normal(0.0, 2.0, (n_lanes, n, 2))
    return err, cmd


@pytest.mark.parametrize("n_lanes", [1, 5])
def test_the_compiled_peak_and_counts_are_numpys_bit_for_bit(n_lanes):
    _, cmd = _traces(n_lanes, 2000, seed=n_lanes)
    cmd[0, 1500:] = np.nan  # a lane that stopped: nan after its last period
    i_max = np.array([2.4, 1.7])
    peak, over, ran = _peaks_and_counts(cmd, i_max)
    mag = np.abs(cmd)
    assert np.array_equal(peak, np.fmax.reduce(mag, axis=1, initial=0.0))
    assert np.array_equal(over, np.sum(mag > i_max, axis=1))
    assert np.array_equal(ran, np.sum(np.isfinite(cmd[:, :, 0]), axis=1))
    assert ran[0] == 1500


def test_constant_error_and_command_give_the_hand_computed_metrics():
    n, Ts = 20000, 1e-3
    err = np.zeros((n + 1, 3))
    err[:, 1] = 0.01  # e12 = 0.01 rad throughout: err2 = 0.01^2 * 10 s = 1e-3 rad^2 s
    cmd = np.zeros((n, 2))
    cmd[:, 0] = 3.0  # over a 2.4 A limit every period
    cmd[: n // 4, 1] = 1.0
    m = compute_metrics(err, cmd, np.array(0), np.array(20.0), Ts=Ts)
    assert m["err2_si"] == pytest.approx(1e-3, rel=1e-12)
    assert m["err2"] == pytest.approx(1e-3 / PAPER_ERR_UNIT, rel=1e-12)
    assert m["err1"] == 0.0 and m["rms_e12"] == pytest.approx(0.01)
    assert m["ic_rms1"] == pytest.approx(3.0) and m["ic_rms2"] == 0.0  # window 10-20 s
    assert m["sat_frac1"] == 1.0 and m["sat_frac2"] == 0.0
    assert m["ic_peak1"] == 3.0 and m["ic_peak2"] == 1.0  # the peak covers the whole run
    assert not m["failed"] and not m["diverged"]


def test_a_stopped_lane_counts_saturation_over_the_periods_it_ran():
    err, cmd = _traces(2, 20000, seed=3)
    cmd[:] = 0.0
    cmd[1, :5000, 1] = 5.0
    cmd[1, 10000:] = np.nan
    m = compute_metrics(err, cmd, np.array([0, 1]), np.array([20.0, 10.0]))
    assert m["sat_frac2"][1] == pytest.approx(0.5)  # 5000 of the 10000 periods that ran
    assert m["ic_peak2"][1] == 5.0 and m["diverged"][1] and m["failed"][1]
    assert np.isnan(m["ic_rms2"][1]) and m["sat_frac2"][0] == 0.0
