"""Statistics over seeds, transient times, and the column views the scorecard reads.

A *view* maps ``(controller, column)`` (column ``"traj/gains"``, e.g. ``"2/1"``) to plain
numbers: ``failed`` (bool), ``err1``, ``err2``, ``chattering2``, ``ic_peak2``, ``ic_rms2``
(means over the seeds that did not fail; ``None`` where unknown). The same shape is built
from the paper's Tables 1-2 (:func:`paper_view`) and from a simulated case
(:func:`case_view`), so one set of decision rules judges both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.reproduce.config import FAILED, ReproConfig
from capri_gym.reproduce.runner import Outcome, Results

__all__ = ["Stats", "stats", "transient_times", "Transient", "transients", "paper_view", "case_view",
           "paper_value", "COLUMNS", "View"]

COLUMNS = ("1/1", "2/2", "2/1", "3/3", "3/1")
"""The columns of Tables 1-2: trajectory 1; trajectories 2 and 3 with re-tuned and trajectory-1 gains."""
VIEW_METRICS = ("err1", "err2", "chattering2", "ic_peak2", "ic_rms2")

View = dict[tuple[str, str], dict[str, Any]]


@dataclass(frozen=True)
class Stats:
    """A metric set over the seeds of one run.

    Attributes
    ----------
    n, n_failed
        Seeds, and seeds that failed (diverged or err2 > 1e4).
    failed
        ``n_failed / n >= fail_fraction``.
    mean, sd, lo, hi
        Per metric over the seeds that did not fail (sample sd; nan when none is left).
    t_div
        Divergence times (s) of the seeds that diverged.
    """

    n: int
    n_failed: int
    failed: bool
    mean: dict[str, float]
    sd: dict[str, float]
    lo: dict[str, float]
    hi: dict[str, float]
    t_div: tuple[float, ...]


def stats(outcome: Outcome, fail_fraction: float = 0.5) -> Stats:
    """Statistics of one outcome over its seeds."""
    m = outcome.metrics
    bad = np.asarray(m["failed"], dtype=bool)
    ok = ~bad
    mean, sd, lo, hi = {}, {}, {}, {}
    for name, values in m.items():
        if name in ("failed", "diverged"):
            continue
        v = np.asarray(values, dtype=float)[ok]
        mean[name] = float(v.mean()) if v.size else float("nan")
        sd[name] = float(v.std(ddof=1)) if v.size > 1 else float("nan")
        lo[name] = float(v.min()) if v.size else float("nan")
        hi[name] = float(v.max()) if v.size else float("nan")
    div = np.asarray(m["diverged"], dtype=bool)
    n = int(bad.size)
    return Stats(n, int(bad.sum()), bool(bad.sum() >= fail_fraction * n), mean, sd, lo, hi,
                 tuple(float(t) for t in np.asarray(m["t_end"])[div]))


def transient_times(e_zero: np.ndarray, e_offset: np.ndarray, Ts: float, tol: float) -> np.ndarray:
    """Time after which the offset run's e12 stays within ``tol`` of the zero-state run's.

    Parameters
    ----------
    e_zero, e_offset
        (K, n+1) e12 (rad) of the same seeds from rest and from p12(0) = p22(0) = 0.4 rad.
    Ts
        Sample period (s).
    tol
        Tolerance (rad).

    Returns
    -------
    numpy.ndarray
        (K,) times (s); nan where either run diverged.
    """
    d = np.abs(np.atleast_2d(e_offset) - np.atleast_2d(e_zero))
    finite = np.all(np.isfinite(d), axis=1)
    over = np.where(np.isfinite(d), d, np.inf) > tol
    last = d.shape[1] - 1 - np.argmax(over[:, ::-1], axis=1)
    t = np.where(over.any(axis=1), (last + 1) * Ts, 0.0)
    return np.where(finite, t, np.nan)


@dataclass(frozen=True)
class Transient:
    """The transient experiment of one controller in one case.

    Attributes
    ----------
    times
        (K,) transient time per seed (s), nan where a run diverged.
    err2_zero, err2_offset
        Mean err2 (1e-4 rad^2 s) from rest and from the offset state.
    failed
        The zero or the offset run failed (majority of seeds).
    """

    times: np.ndarray
    err2_zero: float
    err2_offset: float
    failed: bool

    @property
    def time(self) -> float:
        """Mean transient time over the seeds that did not diverge (nan if none)."""
        t = self.times[np.isfinite(self.times)]
        return float(t.mean()) if t.size else float("nan")


def transients(results: Results, case: str) -> dict[str, Transient]:
    """Transient times of every controller of the experiment in one case."""
    cfg, out = results.cfg, {}
    col = f"{cfg.transient.trajectory}/{cfg.transient.trajectory}"
    for name in cfg.transient.controllers:
        zero, off = results.get(case, name, col), results.get(case, name, col, x0="offset")
        if zero is None or off is None or zero.e12 is None or off.e12 is None:
            continue
        sz, so = stats(zero, cfg.fail_fraction), stats(off, cfg.fail_fraction)
        out[name] = Transient(transient_times(zero.e12, off.e12, results.Ts, cfg.transient.tolerance),
                              sz.mean["err2"], so.mean["err2"], sz.failed or so.failed)
    return out


def case_view(results: Results, case: str) -> View:
    """The simulated columns of one case as a view (aliases resolved)."""
    view: View = {}
    for name in results.cfg.controllers:
        for col in COLUMNS:
            o = results.get(case, name, col)
            if o is None:
                continue
            s = stats(o, results.cfg.fail_fraction)
            row: dict[str, Any] = {"failed": s.failed, "n": s.n, "n_failed": s.n_failed, "t_div": s.t_div}
            row.update({k: (None if s.failed else s.mean[k]) for k in VIEW_METRICS})
            view[(name, col)] = row
    return view


def paper_value(cfg: ReproConfig, controller: str, metric: str, column: str) -> Any:
    """A value of Tables 1-2: a number, ``"x"`` (not stabilised) or ``None`` (not printed)."""
    entry = (cfg.paper.get(controller) or {}).get(metric) or {}
    traj, gains = column.split("/")
    value = entry.get(traj)
    if isinstance(value, list):
        value = value[0] if gains == traj else value[1]
    elif gains != traj:
        value = None
    return value


def paper_view(cfg: ReproConfig) -> View:
    """Tables 1-2 as a view: ``failed`` where the paper prints x; errors only."""
    view: View = {}
    for name in cfg.paper:
        for col in COLUMNS:
            vals = {m: paper_value(cfg, name, m, col) for m in ("err1", "err2")}
            if all(v is None for v in vals.values()):
                continue
            failed = any(v == FAILED for v in vals.values())
            row = {m: (None if failed or v is None else float(v)) for m, v in vals.items()}
            view[(name, col)] = {"failed": failed, **row}
    return view


def reference(cfg: ReproConfig, case: str, controller: str, column: str) -> Mapping[str, Any] | None:
    """The specification's reference for a column: ``{"err1", "err2", "failed"}`` or ``None``."""
    ref = ((cfg.references.get(case) or {}).get("err") or {}).get(controller, {}).get(column)
    if ref is None:
        return None
    if ref == FAILED:
        return {"err1": None, "err2": None, "failed": "all"}
    return {"err1": ref[0], "err2": ref[1], "failed": ref[2] if len(ref) > 2 else 0}
