"""Files of a run directory: ``trials.csv``, PNGs (matplotlib Agg) and the summary tables.

Plots: the optimisation history (every trial's objective and the best so far), the transfer
matrix as a heatmap (log10 of the objective), and the time series of e12 and Ic2 with the
best gains beside the paper's on each trajectory.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from capri_gym.trajectories import paper_trajectory
from tuning.evaluator import Setting
from tuning.transfer import traj_label

__all__ = ["write_trials_csv", "plot_history", "plot_transfer", "plot_time_series", "transfer_table",
           "transfer_legend", "failed_text", "row_meaning", "markdown_table", "atomic_write_text",
           "TRANSFER_HEAD", "applied_current", "time_series_sets"]

_CSV_CRITERIA = ("err1", "err2", "ic_rms1", "ic_rms2", "chattering1", "chattering2", "hf_rms2",
                 "ic_peak2", "sat_frac1", "sat_frac2", "cost_err", "cost_input", "cost_chattering",
                 "cost_saturation", "n_diverged", "n_failed", "t_end_min")


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (no torn files when
    several workers finish at once)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_trials_csv(studies: optuna.Study | Sequence[optuna.Study], names: Sequence[str],
                     path: Path, objectives: Sequence[str] = ()) -> Path:
    """One row per trial of every restart: restart, number, state, value, origin, worker, gains,
    criteria; a multi-objective study (``objectives`` named) also gets one column per
    objective."""
    studies = [studies] if isinstance(studies, optuna.Study) else list(studies)
    header = ["restart", "number", "state", "value", *objectives, "origin", "worker", *names, *_CSV_CRITERIA]
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r, study in enumerate(studies):
            for t in study.get_trials(deepcopy=False):
                crit = t.user_attrs.get("criteria") or {}
                value = "" if t.values is None else " ".join(repr(v) for v in t.values)  # several: objectives
                each = ([repr(v) for v in t.values] if t.values is not None and objectives
                        else [""] * len(objectives))
                w.writerow([r, t.number, t.state.name, value, *each,
                            t.user_attrs.get("origin", ""), t.user_attrs.get("worker", ""),
                            *[repr(t.params[n]) if n in t.params else "" for n in names],
                            *["" if crit.get(k) is None else crit[k] for k in _CSV_CRITERIA]])
    os.replace(tmp, path)
    return path


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(study: optuna.Study, paper_objective: float | None, path: Path, title: str) -> Path:
    """Objective of every completed trial (log scale) and the best so far."""
    plt = pyplot()
    trials = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    n = np.array([t.number for t in trials])
    v = np.array([t.value for t in trials])
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(v):
        ax.scatter(n, v, s=8, alpha=0.5, label="trial")
        ax.step(n, np.minimum.accumulate(v), where="post", color="C1", label="best so far")
    return finish_objective_plot(fig, ax, path, title, "trial", "objective", paper_objective, "C3")


def finish_objective_plot(fig: Any, ax: Any, path: Path, title: str, xlabel: str, ylabel: str,
                          paper_objective: float | None, paper_color: str = "C3", **legend: Any) -> Path:
    """An objective-against-trials figure's common end: the paper gains' line, log scale,
    labels, legend, saved to ``path`` (PNG) and closed."""
    if paper_objective is not None:
        ax.axhline(paper_objective, color=paper_color, ls="--", lw=1, label="paper gains")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(**legend)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def plot_transfer(matrix: Mapping[str, Mapping[str, Mapping[str, Any]]], path: Path, title: str) -> Path:
    """Heatmap of log10(objective): gain sets x trajectories."""
    plt = pyplot()
    trajs = list(matrix)
    rows = list(dict.fromkeys(k for cells in matrix.values() for k in cells))
    z = np.full((len(rows), len(trajs)), np.nan)
    for j, tr in enumerate(trajs):
        for i, r in enumerate(rows):
            if r in matrix[tr]:
                z[i, j] = math.log10(max(matrix[tr][r]["objective"], 1e-12))
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(trajs), 1.2 + 0.6 * len(rows)))
    im = ax.imshow(z, cmap="viridis_r", aspect="auto")
    for i in range(len(rows)):
        for j in range(len(trajs)):
            if np.isfinite(z[i, j]):
                ax.text(j, i, f"{10 ** z[i, j]:.4g}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(trajs)), trajs)
    ax.set_yticks(range(len(rows)), rows)
    fig.colorbar(im, ax=ax, label="log10 objective")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def applied_current(cmd: np.ndarray, limits: Sequence[float]) -> np.ndarray:
    """The current the drives deliver: the computed command ``cmd`` (..., 2) clipped to the
    current limits (A) per joint."""
    lim = np.broadcast_to(np.asarray(limits, dtype=float), (2,))
    return np.clip(cmd, -lim, lim)


def time_series_sets(controller: Any, trajectories: Sequence[Any], tuned: np.ndarray, paper_label: str,
                     paper: np.ndarray) -> dict[Any, dict[str, np.ndarray]]:
    """Gain sets of the time-series figure, labelled by what they are: ``tuned``, the frozen
    ``paper:1`` the run compares with and, on trajectories 2 and 3, their own column
    (``paper:2``, ``paper:3``)."""
    out: dict[Any, dict[str, np.ndarray]] = {}
    for t in trajectories:
        sets = {"tuned": tuned, paper_label: paper}
        column = paper_trajectory(t)
        if column is not None and f"paper:{column}" != paper_label:
            sets[f"paper:{column}"] = controller.spec.paper_values(column)
        out[t] = sets
    return out


def plot_time_series(setting: Setting, sets: Mapping[Any, Mapping[str, np.ndarray]], seed: int,
                     path: Path, title: str) -> Path:
    """e12 and the applied Ic2 against time, one row per trajectory, the gain sets overlaid
    (one batched call per trajectory); the current limit is drawn dashed."""
    plt = pyplot()
    limits = setting.scenario.resolved().current_limits
    lim2 = float(np.broadcast_to(np.asarray(limits, dtype=float), (2,))[1])
    fig, axes = plt.subplots(len(sets), 2, figsize=(11, 2.6 * len(sets)), squeeze=False)
    for row, (traj, gains) in enumerate(sets.items()):
        labels = list(gains)
        b = setting.with_traj(traj).rollout(np.array([gains[k] for k in labels]), np.full(len(labels), seed))
        t = np.arange(b.result.err.shape[1]) * setting.scenario.sim.Ts
        ic = applied_current(b.result.cmd, limits)
        for i, label in enumerate(labels):
            axes[row, 0].plot(t, b.result.err[i, :, 1], lw=0.7, label=label, zorder=3 - i)
            axes[row, 1].plot(t[:-1], ic[i, :, 1], lw=0.5, label=label, zorder=3 - i)
        for sign in (-1.0, 1.0) if math.isfinite(lim2) else ():
            axes[row, 1].axhline(sign * lim2, color="0.4", ls="--", lw=0.7)
        axes[row, 0].set_ylabel(f"{traj_label(traj)}\ne12 (rad)")
        axes[row, 1].set_ylabel(f"Ic2 applied (A)\nlimit \u00b1{lim2:g}")
        axes[row, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v: Any) -> str:
    if v is None:
        return "x"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


TRANSFER_HEAD = ["trajectory", "gains", "objective", "err1 (1e-4 rad^2 s)", "err2 (1e-4 rad^2 s)",
                 "chattering2 (A/sample)", "failed seeds"]
"""Columns of :func:`transfer_table` (the objective is unitless: a weighted sum, lower is better)."""

ROW_MEANINGS = {
    "tuned": "the best gains of this run, frozen",
    "paper": "the paper's gains for that trajectory (its own column, tuned by hand on it)",
    "retuned": "gains re-tuned on that trajectory (--retune)",
}


def row_meaning(label: str) -> str:
    """What a row label of the transfer matrix means (``paper:N``, ``tuned``, a file name)."""
    if label in ROW_MEANINGS:
        return ROW_MEANINGS[label]
    if label.startswith("paper:"):
        return f"the paper's trajectory-{label.split(':', 1)[1]} gains, frozen on every trajectory"
    return f"the gains of {label}, frozen"


def failed_text(cell: Mapping[str, Any]) -> str:
    """'0/4', '3/4 failed (err2 > 1e4)', '4/4 failed (2 diverged)'."""
    n_failed, n_div = int(cell.get("n_failed", 0)), int(cell.get("n_diverged", 0))
    n = cell.get("n_seeds")
    of = f"{n_failed}/{n}" if n is not None else str(n_failed)
    if not n_failed:
        return of
    why = f"{n_div} diverged" if n_div == n_failed else (
        "err2 > 1e4" if not n_div else f"{n_div} diverged, {n_failed - n_div} err2 > 1e4")
    return f"{of} failed ({why})"


def transfer_table(matrix: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[list[str]]:
    """Rows of :data:`TRANSFER_HEAD`, one per (trajectory, gain set) cell of the matrix.

    The objective is always shown: it is finite and comparable (a failed seed costs its
    penalty). The error columns of a cell where a seed failed say ``failed`` instead of a
    mean that would read as a result; the last column counts the failed seeds and says why.
    """
    rows = [list(TRANSFER_HEAD)]
    for tr, cells in matrix.items():
        for label, c in cells.items():
            bad = int(c.get("n_failed", 0)) > 0
            errs = ["failed" if bad else _fmt(c[k]) for k in ("err1", "err2", "chattering2")]
            rows.append([tr, label, _fmt(c["objective"]), *errs, failed_text(c)])
    return rows


def transfer_legend(matrix: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[str]:
    """One line per row label of the matrix, saying which gains it is."""
    labels = dict.fromkeys(k for cells in matrix.values() for k in cells)
    return [f"{label}: {row_meaning(label)}" for label in labels] + [
        "objective: the weighted sum of err1, err2, input RMS, chattering and saturation (lower is "
        "better), mean over the seeds; a failed seed (diverged, or err2 above 1e4) is counted in "
        "'failed seeds'"]


def markdown_table(rows: Sequence[Sequence[str]]) -> str:
    """A GitHub markdown table; the first row is the header."""
    head, *body = rows
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines) + "\n"


def text_table(rows: Sequence[Sequence[str]]) -> str:
    """A fixed-width table for the terminal."""
    widths = [max(len(r[j]) for r in rows) for j in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
