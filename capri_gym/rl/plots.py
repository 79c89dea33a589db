"""Learning-curve figure of a training run (PNG, headless)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["learning_curve"]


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
