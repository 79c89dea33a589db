"""The metrics of capri-artefacts.md section 5, computed by one function for everything.

``compute_metrics`` takes the traces of the core (tracking errors at every sample, current
commands at every control period) for any number of lanes and returns each metric per lane.
The rollout, the env's ``info`` at episode end, the reproduction and the tuner all call it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["compute_metrics", "PAPER_ERR_UNIT", "FAIL_ERR2", "METRIC_NAMES"]

PAPER_ERR_UNIT = 1e-4
"""Unit of err1/err2 in Tables 1-2 of the paper: 1e-4 rad^2 s."""
FAIL_ERR2 = 1e4
"""A run with err2 above this (paper units, RMS e12 > 0.32 rad) counts as failed."""

METRIC_NAMES = (
    "err1", "err2", "err2_meas", "err1_si", "err2_si", "rms_e12",
    "ic_rms1", "ic_rms2", "chattering1", "chattering2", "hf_rms1", "hf_rms2",
    "ic_peak1", "ic_peak2", "sat_frac1", "sat_frac2", "diverged", "failed", "t_end",
)


def compute_metrics(
    err: np.ndarray,
    cmd: np.ndarray,
    status: np.ndarray,
    t_end: np.ndarray,
    Ts: float = 1e-3,
    window: tuple[float, float] = (10.0, 20.0),
    i_max: float | tuple[float, float] = 2.4,
    hf_cutoff_hz: float = 50.0,
) -> dict[str, np.ndarray]:
    """Section-5 metrics per lane.

    Parameters
    ----------
    err
        (N, n+1, 3) or (n+1, 3): e11, e12 (true angles) and e12m (measured p12), rad, at
        t_k = k Ts.
    cmd
        (N, n, 2) or (n, 2): computed current commands Ic1, Ic2 before saturation (A) at
        the control periods k = 0 .. n-1.
    status, t_end
        (N,) divergence codes (0 = completed) and stop times (s).
    Ts
        Sample period (s).
    window
        Evaluation window (s) for err*, RMS, chattering and HF metrics (trapezoid rule).
    i_max
        Current limit (A) for the saturation fraction, one value or one per joint
        (:meth:`capri_gym.artefacts.ArtefactConfig.current_limits`).
    hf_cutoff_hz
        Lower edge of the "HF RMS" band (Hz).

    Returns
    -------
    dict
        Arrays of shape (N,) (scalars for unbatched input): ``err1``, ``err2``,
        ``err2_meas`` in 1e-4 rad^2 s; ``err1_si``, ``err2_si`` in rad^2 s; ``rms_e12``
        (rad); ``ic_rms*``, ``hf_rms*``, ``ic_peak*`` (A); ``chattering*`` (A per sample);
        ``sat_frac*`` (-); ``diverged``, ``failed`` (bool); ``t_end`` (s). Window metrics of
        a diverged lane are nan; peak and saturation fraction cover the samples it ran.
    """
    single = np.ndim(err) == 2
    err = np.ascontiguousarray(np.atleast_3d(err) if not single else err[None], dtype=np.float64)
    cmd = np.ascontiguousarray(cmd[None] if single else cmd, dtype=np.float64)
    status = np.atleast_1d(status)
    t_end = np.atleast_1d(t_end).astype(float)
    n = err.shape[1] - 1
    if err.shape[2] != 3 or cmd.shape[1:] != (n, 2) or status.shape != (err.shape[0],):
        raise ValueError(f"inconsistent trace shapes err {err.shape}, cmd {cmd.shape}, "
                         f"status {status.shape}")
    k0, k1 = int(round(window[0] / Ts)), int(round(window[1] / Ts))
    if not 0 <= k0 < k1 <= n:
        raise ValueError(f"window {window} s is outside the run of {n * Ts} s")
    # the peaks first: the window pass then finds the commands in cache (2-3 ms at 64 lanes)
    peak, over, ran = _peaks_and_counts(cmd, np.broadcast_to(np.asarray(i_max, float), (2,)).copy())
    m = min(k1 + 1, n) - k0  # periods of the window (the last sample k1 has no command when k1 = n)
    # numpy allocates the large outputs of the pass: it asks for huge pages, where numba's
    # allocations cost 3000 more page faults per call at 64 lanes (a third of its time)
    e12_sq, dev = np.empty((len(err), k1 + 1 - k0)), np.empty((len(err), 2, m))
    sq, ss, sd = _window_sums(err, cmd, k0, k1, Ts, e12_sq, dev)
    out: dict[str, np.ndarray] = {
        "err1_si": sq[:, 0], "err2_si": sq[:, 1],
        "err1": sq[:, 0] / PAPER_ERR_UNIT, "err2": sq[:, 1] / PAPER_ERR_UNIT,
        "err2_meas": sq[:, 2] / PAPER_ERR_UNIT,
        "rms_e12": np.sqrt(np.mean(e12_sq, axis=1)),  # numpy's pairwise sum (see _window_sums)
    }
    rms = np.sqrt(ss / m)
    with np.errstate(invalid="ignore"):  # a one-period window has no difference: nan like np.mean
        chat = sd / (m - 1)
    freqs = np.fft.rfftfreq(m, d=Ts)
    weight = np.where(freqs > hf_cutoff_hz, 2.0, 0.0)
    weight[0] = 0.0
    if m % 2 == 0:
        weight[-1] = np.where(freqs[-1] > hf_cutoff_hz, 1.0, 0.0)
    hf = np.sqrt(_weighted_power(weight, np.abs(np.fft.rfft(dev, axis=2))) / m**2)
    sat = over / np.maximum(ran, 1)[:, None]
    for j in (0, 1):
        out[f"ic_rms{j + 1}"] = rms[:, j]
        out[f"chattering{j + 1}"] = chat[:, j]
        out[f"hf_rms{j + 1}"] = hf[:, j]
        out[f"ic_peak{j + 1}"] = peak[:, j]
        out[f"sat_frac{j + 1}"] = sat[:, j]
    diverged = status != 0
    out["diverged"] = diverged
    with np.errstate(invalid="ignore"):
        out["failed"] = diverged | ~(out["err2"] <= FAIL_ERR2)
    out["t_end"] = t_end
    if single:
        return {k: v[0] for k, v in out.items()}
    return out


@njit(cache=True, nogil=True)
def _peaks_and_counts(cmd: np.ndarray, i_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per lane of (N, n, 2) current commands (A): the peak |Ic| per joint (0 before the
    first sample; the nan of the periods after a stop are skipped), the number of periods
    with |Ic| over ``i_max`` (2,) per joint (a nan is never over) and the number of periods
    that ran (finite Ic1).

    One pass over the commands in place of five numpy passes over (N, n, 2) temporaries, with
    the running maxima and counts in registers (stores to the output arrays in the loop chained
    every sample on the one before: 3x slower), on one thread (a ``parallel=True`` loop cost
    2-3 s of first compile to save about a millisecond per batch); a maximum and a count do not
    depend on the order, so the result is numpy's bit for bit (``np.fmax.reduce`` with
    ``initial=0``, ``np.sum(|Ic| > i_max)``; tests/test_capri_gym/test_metrics.py).
    """
    n_lanes, n, _ = cmd.shape
    peak = np.empty((n_lanes, 2))
    over = np.empty((n_lanes, 2), dtype=np.int64)
    ran = np.empty(n_lanes, dtype=np.int64)
    for i in range(n_lanes):
        u = cmd[i]
        p0 = p1 = 0.0
        o0 = o1 = r = 0
        for k in range(n):
            a0, a1 = abs(u[k, 0]), abs(u[k, 1])
            if a0 > p0:
                p0 = a0
            if a1 > p1:
                p1 = a1
            o0 += a0 > i_max[0]  # adds of a bool: no branch to mispredict
            o1 += a1 > i_max[1]
            r += np.isfinite(u[k, 0])
        peak[i, 0], peak[i, 1], over[i, 0], over[i, 1], ran[i] = p0, p1, o0, o1, r
    return peak, over, ran


@njit(cache=True, nogil=True)
def _window_sums(
    err: np.ndarray, cmd: np.ndarray, k0: int, k1: int, Ts: float, e12_sq: np.ndarray, dev: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sums of the window metrics over the samples k0..k1, per lane of C-ordered (N, n+1, 3)
    errors (rad) and (N, n, 2) commands (A), with the m = min(k1 + 1, n) - k0 periods of the
    window: the trapezoid integrals of e^2 (N, 3) (rad^2 s), the sums of Ic^2 (N, 2) (A^2) and
    of |Ic[k] - Ic[k-1]| (N, 2) (A); fills ``e12_sq`` (N, k1-k0+1) with e12^2 (rad^2) at each
    sample and ``dev`` (N, 2, m) with the commands less their window mean (A), laid out for
    ``np.fft.rfft`` along the contiguous last axis (4x faster than along axis 1 of the (N, m, 2)
    layout, and the same bits: pocketfft transforms each line in a buffer of its own).

    One pass in place of numpy's passes over (N, m, 3) and (N, m, 2) temporaries, and bit for bit
    numpy's (tests/test_capri_gym/test_metrics.py): numpy reduces the middle axis of a C-ordered
    (N, m, k) array with the last axis as the inner loop, so each output adds up its terms one
    row after the other from 0, as the loops here do. This holds for ``np.trapezoid(e**2, dx=Ts,
    axis=1)`` (numpy's sum of ``Ts * (y[1:] + y[:-1]) / 2.0``, the same expression here),
    ``np.mean(u**2, axis=1)``, ``np.mean(np.abs(np.diff(u, axis=1)), axis=1)`` and
    ``u.mean(axis=1)``; every operation is rounded as numpy rounds it (no fastmath: LLVM neither
    reorders the sums nor fuses a product into an add), and a nan propagates the same way. The
    caller divides the sums by their counts (numpy's error model: a one-period window has no
    difference and a nan chattering). A mean over a contiguous last axis (rms_e12) is summed
    pairwise by numpy: the pass writes the array numpy summed, ``err[:, k0:k1+1, 1] ** 2``, and
    leaves the sum to numpy (a compiled copy of the recursive pairwise sum cost 0.4 s of compile).
    """
    n_lanes, m = err.shape[0], dev.shape[2]
    sq = np.empty((n_lanes, 3))
    ss = np.empty((n_lanes, 2))
    sd = np.empty((n_lanes, 2))
    for i in range(n_lanes):
        e, u = err[i], cmd[i]
        # nine independent running sums in registers: the adds of one sample overlap
        sq0 = sq1 = sq2 = 0.0  # trapezoid sums of e11^2, e12^2, e12m^2
        s0 = s1 = ss0 = ss1 = sd0 = sd1 = 0.0  # sums of Ic, Ic^2, |Ic[k] - Ic[k-1]| per joint
        e12_sq[i, 0] = e[k0, 1] ** 2
        for k in range(k0, k0 + m):
            if k < k1:
                sq0 += Ts * (e[k + 1, 0] ** 2 + e[k, 0] ** 2) / 2.0
                sq1 += Ts * (e[k + 1, 1] ** 2 + e[k, 1] ** 2) / 2.0
                sq2 += Ts * (e[k + 1, 2] ** 2 + e[k, 2] ** 2) / 2.0
                e12_sq[i, k + 1 - k0] = e[k + 1, 1] ** 2
            s0 += u[k, 0]
            s1 += u[k, 1]
            ss0 += u[k, 0] ** 2
            ss1 += u[k, 1] ** 2
            if k > k0:
                sd0 += abs(u[k, 0] - u[k - 1, 0])
                sd1 += abs(u[k, 1] - u[k - 1, 1])
        sq[i, 0], sq[i, 1], sq[i, 2] = sq0, sq1, sq2
        ss[i, 0], ss[i, 1], sd[i, 0], sd[i, 1] = ss0, ss1, sd0, sd1
        mean0, mean1 = s0 / m, s1 / m
        for k in range(m):
            dev[i, 0, k] = u[k0 + k, 0] - mean0
            dev[i, 1, k] = u[k0 + k, 1] - mean1
    return sq, ss, sd


@njit(cache=True, nogil=True)
def _weighted_power(weight: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """sum_f weight[f] |X_f|^2 (N, 2) of spectrum magnitudes ``mag`` (N, 2, F) and weights (F,).

    Bit for bit numpy's ``np.einsum("f,nfj->nj", weight, np.abs(spec) ** 2)`` of the (N, F, 2)
    spectrum ``spec``: einsum keeps j as its inner loop there, so each output adds the rounded
    ``weight[f] * |X_f|^2`` for f = 0, 1, ... from 0, as here (the zero weights too: a nan or
    inf spectrum gives nan like einsum's).
    """
    n_lanes, n_cmd, n_freq = mag.shape
    out = np.empty((n_lanes, n_cmd))
    for i in range(n_lanes):
        for j in range(n_cmd):
            acc = 0.0
            for f in range(n_freq):
                acc += weight[f] * mag[i, j, f] ** 2
            out[i, j] = acc
    return out
