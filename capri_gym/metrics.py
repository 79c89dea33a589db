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
    err = np.atleast_3d(err) if not single else err[None]
    cmd = cmd[None] if single else cmd
    status = np.atleast_1d(status)
    t_end = np.atleast_1d(t_end).astype(float)
    n = err.shape[1] - 1
    if err.shape[2] != 3 or cmd.shape[1:] != (n, 2) or status.shape != (err.shape[0],):
        raise ValueError(f"inconsistent trace shapes err {err.shape}, cmd {cmd.shape}, "
                         f"status {status.shape}")
    k0, k1 = int(round(window[0] / Ts)), int(round(window[1] / Ts))
    if not 0 <= k0 < k1 <= n:
        raise ValueError(f"window {window} s is outside the run of {n * Ts} s")
    e = err[:, k0:k1 + 1]
    sq = np.trapezoid(e**2, dx=Ts, axis=1)  # (N, 3) rad^2 s
    u = cmd[:, k0:min(k1 + 1, n)]
    out: dict[str, np.ndarray] = {
        "err1_si": sq[:, 0], "err2_si": sq[:, 1],
        "err1": sq[:, 0] / PAPER_ERR_UNIT, "err2": sq[:, 1] / PAPER_ERR_UNIT,
        "err2_meas": sq[:, 2] / PAPER_ERR_UNIT,
        "rms_e12": np.sqrt(np.mean(e[:, :, 1] ** 2, axis=1)),
    }
    rms = np.sqrt(np.mean(u**2, axis=1))
    chat = np.mean(np.abs(np.diff(u, axis=1)), axis=1)
    spec = np.fft.rfft(u - u.mean(axis=1, keepdims=True), axis=1)
    freqs = np.fft.rfftfreq(u.shape[1], d=Ts)
    weight = np.where(freqs > hf_cutoff_hz, 2.0, 0.0)
    weight[0] = 0.0
    if u.shape[1] % 2 == 0:
        weight[-1] = np.where(freqs[-1] > hf_cutoff_hz, 1.0, 0.0)
    hf = np.sqrt(np.einsum("f,nfj->nj", weight, np.abs(spec) ** 2) / u.shape[1] ** 2)
    peak, over, ran = _peaks_and_counts(cmd, np.broadcast_to(np.asarray(i_max, float), (2,)).copy())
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

    One pass over the commands in place of five numpy passes over (N, n, 2) temporaries, on one
    thread (a ``parallel=True`` loop cost 2-3 s of first compile to save about a millisecond
    per batch); a maximum and a count do not depend on the order, so the result is numpy's bit
    for bit (``np.fmax.reduce`` with ``initial=0``, ``np.sum(|Ic| > i_max)``;
    tests/test_capri_gym/test_metrics.py).
    """
    n_lanes, n, n_joints = cmd.shape
    peak = np.zeros((n_lanes, n_joints))
    over = np.zeros((n_lanes, n_joints), dtype=np.int64)
    ran = np.zeros(n_lanes, dtype=np.int64)
    for i in range(n_lanes):
        for k in range(n):
            if np.isfinite(cmd[i, k, 0]):
                ran[i] += 1
            for j in range(n_joints):
                a = abs(cmd[i, k, j])
                if a > peak[i, j]:
                    peak[i, j] = a
                if a > i_max[j]:
                    over[i, j] += 1
    return peak, over, ran
