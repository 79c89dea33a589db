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

from tuning.evaluator import Setting
from tuning.transfer import traj_label

__all__ = ["write_trials_csv", "plot_history", "plot_transfer", "plot_time_series", "transfer_table",
           "markdown_table", "atomic_write_text"]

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


def write_trials_csv(study: optuna.Study, names: Sequence[str], path: Path) -> Path:
    """One row per trial: number, state, value, origin, worker, gains, criteria."""
    header = ["number", "state", "value", "origin", "worker", *names, *_CSV_CRITERIA]
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for t in study.get_trials(deepcopy=False):
            crit = t.user_attrs.get("criteria") or {}
            value = "" if t.values is None else " ".join(repr(v) for v in t.values)  # several: objectives
            w.writerow([t.number, t.state.name, value,
                        t.user_attrs.get("origin", ""), t.user_attrs.get("worker", ""),
                        *[repr(t.params[n]) if n in t.params else "" for n in names],
                        *["" if crit.get(k) is None else crit[k] for k in _CSV_CRITERIA]])
    os.replace(tmp, path)
    return path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(study: optuna.Study, paper_objective: float | None, path: Path, title: str) -> Path:
    """Objective of every completed trial (log scale) and the best so far."""
    plt = _pyplot()
    trials = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    n = np.array([t.number for t in trials])
    v = np.array([t.value for t in trials])
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(v):
        ax.scatter(n, v, s=8, alpha=0.5, label="trial")
        ax.step(n, np.minimum.accumulate(v), where="post", color="C1", label="best so far")
    if paper_objective is not None:
        ax.axhline(paper_objective, color="C3", ls="--", lw=1, label="paper gains")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_transfer(matrix: Mapping[str, Mapping[str, Mapping[str, Any]]], path: Path, title: str) -> Path:
    """Heatmap of log10(objective): gain sets x trajectories."""
    plt = _pyplot()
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


def plot_time_series(setting: Setting, sets: Mapping[Any, Mapping[str, np.ndarray]], seed: int,
                     path: Path, title: str) -> Path:
    """e12 and Ic2 against time, one row per trajectory, the gain sets overlaid (one batched
    call per trajectory)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(sets), 2, figsize=(11, 2.6 * len(sets)), squeeze=False)
    for row, (traj, gains) in enumerate(sets.items()):
        labels = list(gains)
        b = setting.with_traj(traj).rollout(np.array([gains[k] for k in labels]), np.full(len(labels), seed))
        t = np.arange(b.result.err.shape[1]) * setting.scenario.sim.Ts
        for i, label in enumerate(labels):
            axes[row, 0].plot(t, b.result.err[i, :, 1], lw=0.7, label=label, zorder=3 - i)
            axes[row, 1].plot(t[:-1], b.result.cmd[i, :, 1], lw=0.5, label=label, zorder=3 - i)
        axes[row, 0].set_ylabel(f"{traj_label(traj)}\ne12 (rad)")
        axes[row, 1].set_ylabel("Ic2 (A)")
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


def transfer_table(matrix: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[list[str]]:
    """Rows [trajectory, gains, objective, err1, err2, chattering2, diverged] of the matrix."""
    rows = [["trajectory", "gains", "objective", "err1", "err2", "chattering2", "diverged"]]
    for tr, cells in matrix.items():
        for label, c in cells.items():
            rows.append([tr, label, _fmt(c["objective"]), _fmt(c["err1"]), _fmt(c["err2"]),
                         _fmt(c["chattering2"]), str(c["n_diverged"])])
    return rows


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
