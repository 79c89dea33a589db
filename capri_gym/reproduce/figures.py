"""Figures in the paper's layout: tracking errors p11~, p12~ and inputs Ic1, Ic2 versus time.

:func:`paper_layout` draws one or more :class:`Trace` on the four panels of Figs 3-32 (top:
p11~, p12~ in rad; bottom: the calculated inputs Ic1, Ic2 in A, before saturation). It is the
one plotting function of the project (``capri simulate --plot`` calls it too). Long traces
are drawn through their per-bin minimum and maximum (:func:`envelope`), which renders the
same picture as every sample at the figure's resolution, chattering included, in a fraction
of the time. The figures use matplotlib's object API (no pyplot state), so they can be drawn
in a worker thread.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Trace", "PaperFigure", "paper_layout", "envelope", "PANELS"]

PANELS = ("p11~ (rad)", "p12~ (rad)", "Ic1 (A)", "Ic2 (A)")
"""Panel labels, in the order of the paper's figures (errors on top, inputs below)."""


@dataclass(frozen=True, eq=False)
class Trace:
    """One run on the four panels.

    Attributes
    ----------
    t
        (n+1,) sample times (s).
    e
        (n+1, 2) tracking errors e11 = p11 - p11d, e12 = p12 - p12d (rad).
    ic
        (n, 2) computed current commands Ic1, Ic2 (A), held on [t_k, t_k+1).
    label
        Legend entry (``None``: no legend).
    color, lw
        Line colour and width.
    """

    t: np.ndarray
    e: np.ndarray
    ic: np.ndarray
    label: str | None = None
    color: str = "C0"
    lw: float = 0.8


def envelope(t: np.ndarray, y: np.ndarray, bins: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Decimate a trace to the minimum and maximum of each of ``bins`` equal bins.

    Parameters
    ----------
    t, y
        (n,) times and values; nan values (after a divergence) are skipped.
    bins
        Number of bins; traces with at most ``2 bins`` samples are returned unchanged.

    Returns
    -------
    tuple of numpy.ndarray
        (2 bins,) times (each bin's centre, twice) and values (min, max alternately).
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    n = y.shape[0]
    if n <= 2 * bins:
        return t, y
    start = np.linspace(0, n, bins + 1).astype(np.int64)
    lo, hi = np.fmin.reduceat(y, start[:-1]), np.fmax.reduceat(y, start[:-1])  # fmin/fmax skip nan
    out_y = np.empty(2 * bins)
    out_y[0::2], out_y[1::2] = lo, hi
    centre = 0.5 * (t[start[:-1]] + t[start[1:] - 1])
    return np.repeat(centre, 2), out_y


class PaperFigure:
    """A reusable figure in the paper's layout (one per thread): :meth:`draw` replaces the data.

    Re-using the axes, ticks and lines roughly halves the cost of a figure against building a
    new one each time.

    Parameters
    ----------
    dpi
        Resolution of the saved PNGs.
    """

    def __init__(self, dpi: int = 110) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.dpi = dpi
        self.fig = Figure(figsize=(10, 6))
        FigureCanvasAgg(self.fig)
        self.axes = self.fig.subplots(2, 2, sharex=True)
        for ax, label in zip(self.axes.flat, PANELS):
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        for ax in self.axes[1]:
            ax.set_xlabel("t (s)")
        self.fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.91, wspace=0.22, hspace=0.12)
        self._slots: list[list[Any]] = []

    def draw(self, path: str | Path, traces: Sequence[Trace], title: str, t_max: float | None = None) -> Path:
        """Draw ``traces`` (the last on top) and save a PNG.

        Parameters
        ----------
        path
            Output file (``.png``); parent folders are created.
        traces
            Runs to overlay.
        title
            Figure title.
        t_max
            Right end of the time axis (s); default: the longest trace.

        Returns
        -------
        pathlib.Path
            The file written.
        """
        while len(self._slots) < len(traces):
            self._slots.append([ax.plot([], [])[0] for ax in self.axes.flat])
        t_end = t_max if t_max is not None else max(float(tr.t[-1]) for tr in traces)
        for slot, lines in enumerate(self._slots):
            tr = traces[slot] if slot < len(traces) else None
            for j, line in enumerate(lines):
                line.set_visible(tr is not None)
                if tr is None:
                    continue
                k = int(np.searchsorted(tr.t, t_end, side="right"))
                values = (tr.e[:k, 0], tr.e[:k, 1], tr.ic[:k, 0], tr.ic[:k, 1])[j]
                line.set_data(*envelope(tr.t[: values.shape[0]], values))
                line.set(color=tr.color, lw=tr.lw, zorder=2 + slot,
                         label=tr.label if j == 0 and tr.label else "_nolegend_")
        for ax in self.axes.flat:
            ax.relim(visible_only=True)
            ax.autoscale_view()
            ax.set_xlim(0.0, t_end)
        first = self.axes[0, 0]
        if first.get_legend() is not None:
            first.get_legend().remove()
        if any(tr.label for tr in traces):
            first.legend(loc="upper right", fontsize=8)
        self.fig.suptitle(title, fontsize=10)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fig.savefig(path, dpi=self.dpi)
        return path


def paper_layout(path: str | Path, traces: Sequence[Trace], title: str, t_max: float | None = None,
                 dpi: int = 110) -> Path:
    """Draw ``traces`` on the paper's four panels and save a PNG (a one-off :class:`PaperFigure`).

    Parameters
    ----------
    path
        Output file (``.png``); parent folders are created.
    traces
        Runs to overlay, drawn in order (the last on top).
    title
        Figure title.
    t_max
        Right end of the time axis (s); default: the longest trace.
    dpi
        Resolution.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    return PaperFigure(dpi).draw(path, traces, title, t_max)
