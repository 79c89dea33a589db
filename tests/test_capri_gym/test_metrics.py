"""The section-5 metrics: hand-computable cases and the compiled passes against numpy's."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from capri_gym.metrics import FAIL_ERR2, METRIC_NAMES, PAPER_ERR_UNIT, _peaks_and_counts, compute_metrics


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


def _numpy_metrics(err, cmd, status, t_end, Ts=1e-3, window=(10.0, 20.0), i_max=2.4, hf_cutoff_hz=50.0):
    """The numpy implementation that the compiled passes of ``compute_metrics`` replaced: the
    reference of its bits (the regression digests of the sim and scenario tests hash them)."""
    single = np.ndim(err) == 2
    err = np.atleast_3d(err) if not single else err[None]
    cmd = cmd[None] if single else cmd
    status = np.atleast_1d(status)
    t_end = np.atleast_1d(t_end).astype(float)
    n = err.shape[1] - 1
    k0, k1 = int(round(window[0] / Ts)), int(round(window[1] / Ts))
    e = err[:, k0:k1 + 1]
    sq = np.trapezoid(e**2, dx=Ts, axis=1)
    u = cmd[:, k0:min(k1 + 1, n)]
    out = {
        "err1_si": sq[:, 0], "err2_si": sq[:, 1],
        "err1": sq[:, 0] / PAPER_ERR_UNIT, "err2": sq[:, 1] / PAPER_ERR_UNIT,
        "err2_meas": sq[:, 2] / PAPER_ERR_UNIT,
        "rms_e12": np.sqrt(np.mean(e[:, :, 1] ** 2, axis=1)),
    }
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the mean of no difference (one period)
        rms = np.sqrt(np.mean(u**2, axis=1))
        chat = np.mean(np.abs(np.diff(u, axis=1)), axis=1)
    spec = np.fft.rfft(u - u.mean(axis=1, keepdims=True), axis=1)
    freqs = np.fft.rfftfreq(u.shape[1], d=Ts)
    weight = np.where(freqs > hf_cutoff_hz, 2.0, 0.0)
    weight[0] = 0.0
    if u.shape[1] % 2 == 0:
        weight[-1] = np.where(freqs[-1] > hf_cutoff_hz, 1.0, 0.0)
    hf = np.sqrt(np.einsum("f,nfj->nj", weight, np.abs(spec) ** 2) / u.shape[1] ** 2)
    mag = np.abs(cmd)
    i_max = np.broadcast_to(np.asarray(i_max, float), (2,))
    peak = np.fmax.reduce(mag, axis=1, initial=0.0)
    sat = np.sum(mag > i_max, axis=1) / np.maximum(np.sum(np.isfinite(cmd[:, :, 0]), axis=1), 1)[:, None]
    for j in (0, 1):
        out[f"ic_rms{j + 1}"] = rms[:, j]
        out[f"chattering{j + 1}"] = chat[:, j]
        out[f"hf_rms{j + 1}"] = hf[:, j]
        out[f"ic_peak{j + 1}"] = peak[:, j]
        out[f"sat_frac{j + 1}"] = sat[:, j]
    out["diverged"] = status != 0
    with np.errstate(invalid="ignore"):
        out["failed"] = out["diverged"] | ~(out["err2"] <= FAIL_ERR2)
    out["t_end"] = t_end
    if single:
        return {k: v[0] for k, v in out.items()}
    return out


def _runs(n_lanes: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Seeded traces of ``n_lanes`` lanes of n periods of 1 ms: errors of a different scale per
    lane and channel; lane 1 diverges in the window and lane 2 before it (nan after the stop in
    err and cmd, status 2), the other lanes complete."""
    err, cmd = _traces(n_lanes, n, seed)
    rng = np.random.default_rng(seed + 1000)
    err *= rng.uniform(0.1, 30.0, (n_lanes, 1, 3))
    status, t_end = np.zeros(n_lanes, dtype=np.int64), np.full(n_lanes, n * 1e-3)
    for lane, stop in ((1, int(rng.integers(12000, n - 100))), (2, 5000))[: max(n_lanes - 1, 0)]:
        err[lane, stop + 1:] = np.nan
        cmd[lane, stop:] = np.nan
        status[lane], t_end[lane] = 2, stop * 1e-3
    return err, cmd, status, t_end


def _assert_same_bits(got: dict, ref: dict) -> None:
    assert got.keys() == ref.keys() == set(METRIC_NAMES)
    for key, want in ref.items():
        have = got[key]
        assert np.shape(have) == np.shape(want) and np.asarray(have).dtype == np.asarray(want).dtype, key
        assert np.array_equal(have, want, equal_nan=True), key


@pytest.mark.parametrize(("n_lanes", "n", "window"), [
    (1, 20000, (10.0, 20.0)),  # 10000 periods
    (3, 20001, (10.0, 20.0)),  # 10001 periods: an odd window
    (64, 20000, (10.0, 20.0)),
    (4, 20000, (2.0, 4.0)),  # 2001 periods
    (4, 20001, (0.5, 3.0)),  # 2501
    (5, 20000, (0.5, 3.001)),  # 2502
    (2, 20000, (19.999, 20.0)),  # one period: no difference, nan chattering
])
def test_compute_metrics_is_the_numpy_code_bit_for_bit(n_lanes, n, window):
    err, cmd, status, t_end = _runs(n_lanes, n, seed=n_lanes + n)
    i_max = (2.4, 1.7)
    got = compute_metrics(err, cmd, status, t_end, 1e-3, window, i_max=i_max)
    _assert_same_bits(got, _numpy_metrics(err, cmd, status, t_end, 1e-3, window, i_max=i_max))
    if n_lanes > 2 and window[0] == 10.0:  # the data hold finite and nan window metrics
        assert np.isfinite(got["hf_rms2"][0]) and np.isnan(got["hf_rms2"][1:3]).all()


@pytest.mark.parametrize("window", [(10.0, 20.0), (0.5, 3.0)])
def test_compute_metrics_of_one_unbatched_lane_is_the_numpy_code_bit_for_bit(window):
    err, cmd, _, _ = _runs(1, 20000, seed=11)
    got = compute_metrics(err[0], cmd[0], 0, 20.0, 1e-3, window)
    _assert_same_bits(got, _numpy_metrics(err[0], cmd[0], 0, 20.0, 1e-3, window))
    assert np.ndim(got["err2"]) == 0
