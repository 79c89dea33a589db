"""Figures of the RL runs (PNG, headless): a training run's learning curve; a rung's performance
profiles and its seed sets' learning curves with interval bands (:mod:`capri_gym.rl.baselines`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.rl.stats import TAUS, iqm_interval, log_matrix, log_scores, profile

__all__ = ["learning_curve", "profile_figure", "curves_figure"]


def pyplot() -> Any:
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curve(episodes: Sequence[Mapping[str, Any]], evals: Sequence[Mapping[str, Any]],
                   path: str | Path, title: str = "", reference: Mapping[str, float] | None = None,
                   step_ms: float = 1.0) -> Path:
    """Training-episode returns (top) and 20 s evaluation err1, err2 (bottom, log) vs timesteps.

    Parameters
    ----------
    episodes, evals
        Rows of ``episodes.csv`` and ``evals.csv``.
    path
        Output PNG.
    title
        Figure title.
    reference
        Optional horizontal lines, e.g. ``{"C4 paper gains err2": 9.2}``.
    step_ms
        Duration of one agent step (ms): the control period times the action repeat.
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    returns = [e["return"] for e in episodes]
    ax1.plot([e["timesteps"] for e in episodes], returns, ".", ms=3)
    ax1.set_ylabel("training episode return")
    magnitudes = [abs(r) for r in returns if r]
    if magnitudes and max(magnitudes) > 100 * min(magnitudes):  # spans decades: plain agents
        ax1.set_yscale("symlog", linthresh=1.0)
    ax1.grid(alpha=0.3)
    steps = [e["timesteps"] for e in evals]
    for key in ("err1", "err2"):
        values = [e[key] if e[key] is not None else float("nan") for e in evals]
        ax2.plot(steps, values, "o-", ms=3, label=f"{key} (20 s eval)")
    for label, value in (reference or {}).items():
        ax2.axhline(value, ls="--", lw=0.8, color="gray")
        ax2.annotate(label, (0, value), fontsize=7, color="gray", va="bottom")
    ax2.set_yscale("log")
    ax2.set_ylabel("1e-4 rad^2 s")
    ax2.set_xlabel(f"agent steps ({step_ms:g} ms each)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def profile_figure(rung: str, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Performance profiles of a rung's rows: fraction of episodes with score <= tau."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in rows:
        matrix = log_scores(r["runs"])
        curve, band = profile(matrix)
        style = "-" if r["kind"] == "agent" else "--"
        label = f"{r['policy']} ({r['seeds']} seeds)" if r["kind"] == "agent" else r["policy"]
        (line,) = ax.plot(TAUS, curve, style, lw=1.5 if r["kind"] == "agent" else 1.0, label=label)
        if r["kind"] == "agent":
            ax.fill_between(TAUS, band[0], band[1], color=line.get_color(), alpha=0.2)
    ax.axvline(1e4, color="gray", lw=0.8, ls=":")
    ax.annotate("failure floor", (1e4, 0.02), fontsize=7, color="gray", rotation=90, ha="right")
    ax.set_xscale("log")
    ax.set_xlabel("tau: episode score (1e-4 rad^2 s)")
    ax.set_ylabel("fraction of episodes with score <= tau")
    ax.set_title(f"{rung}: performance profiles (95 % bands over training seeds)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def curves_figure(rung: str, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Learning curves of a rung's agent sets: IQM over seeds of the periodic evaluations'
    log10 scores (trajectory 1, the training env), with 95 % bootstrap bands; the controllers'
    trajectory-1 episodes of the rung (geometric mean) as dashed levels."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in rows:
        if r["kind"] == "controller":  # its trajectory-1 episodes of the rung, as a level
            t1 = [e["score"] for e in r["runs"][0] if str(e["traj"]) == "1"]
            if t1:
                level = float(np.exp(np.mean(np.log(t1))))
                ax.axhline(level, color="gray", lw=0.7, ls="--")
                ax.annotate(r["policy"], (0, level), fontsize=6, color="gray", va="bottom")
            continue
        by_step: dict[int, list[float]] = {}
        for seed_evals in r["evals"]:
            for e in seed_evals:
                by_step.setdefault(e["timesteps"], []).append(float(log_matrix(e["score"])))
        steps = [s for s, v in sorted(by_step.items()) if len(v) == r["seeds"]]  # every seed evaluated
        if not steps:
            continue
        stats = [iqm_interval(np.array(by_step[s])[:, None], reps=2000) for s in steps]
        (line,) = ax.plot(steps, [10 ** m for m, _, _ in stats], "o-", ms=3,
                          label=f"{r['policy']} ({r['seeds']} seeds)")
        ax.fill_between(steps, [10 ** lo for _, lo, _ in stats], [10 ** hi for _, _, hi in stats],
                        color=line.get_color(), alpha=0.2)
    ax.axhline(1e4, color="gray", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("agent steps (5 ms each)")
    ax.set_ylabel("evaluation score, trajectory 1 (1e-4 rad^2 s)")
    ax.set_title(f"{rung}: learning curves (IQM over seeds, 95 % bands)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
