"""A study's report: the table of cells, data files, figures and ``README.md``.

One row per cell and gain set (``frozen``: the paper's gains; ``retuned``: tuned at the
point), with the seed statistics of the metrics of :func:`capri_gym.metrics.compute_metrics`.
A gain set *fails* at a cell when at least half of its seeds failed (diverged, or err2 above
:data:`capri_gym.metrics.FAIL_ERR2`), the rule of ``capri reproduce``; its err2 is then not
used in any answer. Figures use matplotlib's Agg backend.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.provenance import to_jsonable
from tuning.studies.engine import Cell
from tuning.studies.spec import StudySpec

__all__ = ["Row", "table", "write_data", "plot_err2", "plot_metric", "fmt", "select"]

Row = dict[str, Any]
FAIL_FRACTION = 0.5
_STATS = ("err1", "err2", "chattering1", "chattering2", "ic_rms1", "ic_rms2", "sat_frac2")


def _mean(values: Sequence[Any], ok: np.ndarray) -> float:
    a = np.array([np.nan if v is None else v for v in values], dtype=float)[ok]
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def table(spec: StudySpec, cells: Sequence[tuple[Cell, Mapping[str, Any]]]) -> list[Row]:
    """One row per cell and gain set (see the module docstring)."""
    rows: list[Row] = []
    fields = [a.field for s in spec.sweeps for a in s.axes]
    fields = list(dict.fromkeys(fields))
    for cell, res in cells:
        for label in ("frozen", "retuned"):
            if label not in res:
                continue
            m = res[label]["metrics"]
            failed = np.array(m["failed"], dtype=bool)
            n = failed.size
            row: Row = {
                "sweep": cell.point.sweep,
                "point": cell.point.key,
                **{f: cell.point.values.get(f) for f in fields},
                "nominal": is_nominal(spec, cell),
                "controller": cell.controller,
                "trajectory": cell.trajectory,
                "artefacts": cell.artefacts,
                "gains": label,
                "seeds": n,
                "n_failed": int(failed.sum()),
                "failed": bool(failed.sum() >= FAIL_FRACTION * n),
            }
            for k in _STATS:
                row[f"{k}_mean"] = _mean(m[k], ~failed)
            e2 = np.array([np.nan if v is None else v for v in m["err2"]], dtype=float)[~failed]
            row["err2_median"] = float(np.median(e2)) if e2.size else math.nan
            row["gain_values"] = json.dumps(res[label]["gains"])
            t = res.get("tuning") or {}
            row["tuning_trials"] = t.get("trials") if label == "retuned" else None
            row["cell_wall_s"] = res.get("wall_s")
            rows.append(row)
    return rows


def is_nominal(spec: StudySpec, cell: Cell) -> bool:
    """Whether the cell's point has the nominal value on every axis it sets."""
    vals = cell.point.values
    if not vals or not spec.nominal:
        return False
    return all(f in spec.nominal and _close(v, spec.nominal[f]) for f, v in vals.items())


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    return a == b


def select(rows: Sequence[Row], **where: Any) -> list[Row]:
    """Rows whose columns equal ``where``."""
    return [r for r in rows if all(r.get(k) == v for k, v in where.items())]


def write_data(out: Path, rows: Sequence[Row], extra: Mapping[str, Any]) -> None:
    """``data.csv`` (one row per cell and gain set) and ``results.json`` (rows + ``extra``)."""
    out.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "data.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: _csv(r.get(k)) for k in keys})
    (out / "results.json").write_text(json.dumps(to_jsonable({**extra, "rows": list(rows)})) + "\n")


def _csv(v: Any) -> Any:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return "" if v is None else v


def fmt(v: Any, digits: int = 3) -> str:
    """A number for a Markdown table (``x`` for nan)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "x"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}g}"
    return str(v)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_metric(
    rows: Sequence[Row],
    axis: str,
    path: Path,
    title: str,
    metric: str = "err2_mean",
    ylabel: str = "err2 (1e-4 rad^2 s)",
    log_x: bool = True,
    nominal: float | None = None,
    secondary: tuple[Callable, Callable, str] | None = None,
    x_of: Callable | None = None,
    ticks: Sequence[tuple[float, str]] | None = None,
    xlabel: str | None = None,
) -> Path:
    """``metric`` (log) against ``axis``, one colour per controller, frozen gains solid and
    re-tuned dashed, failed points as x at their last value (or the axis top), the nominal
    value as a vertical line.

    Parameters
    ----------
    rows
        Rows of one trajectory and profile (:func:`table`).
    axis
        Column of the x values; ``x_of(row)`` replaces it when given.
    secondary
        (forward, inverse, label) of a second x axis on top (e.g. the flexible-mode frequency).
    ticks
        Optional (x, label) tick marks (categorical axes).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    ymax = max([r[metric] for r in rows if not r["failed"] and np.isfinite(r[metric])] or [1.0])
    x_of = x_of or (lambda r: r[axis])
    for j, c in enumerate(ctrls):
        for label, ls in (("frozen", "-"), ("retuned", "--")):
            rs = sorted(select(rows, controller=c, gains=label), key=x_of)
            if not rs:
                continue
            x = np.array([x_of(r) for r in rs], dtype=float)
            y = np.array([np.nan if r["failed"] else r[metric] for r in rs], dtype=float)
            ax.plot(
                x,
                y,
                ls,
                color=f"C{j}",
                marker="o" if label == "frozen" else None,
                ms=3,
                label=f"{c.upper()} {'paper gains' if label == 'frozen' else 're-tuned'}",
            )
            bad = np.array([r["failed"] for r in rs])
            if bad.any():
                lift = ymax * 3.0 * 1.35 ** (2 * j + (label == "retuned"))  # one row per controller
                ax.plot(
                    x[bad],
                    np.full(bad.sum(), lift),
                    "x",
                    color=f"C{j}",
                    ms=7 if label == "frozen" else 5,
                    mew=2 if label == "frozen" else 1,
                )
    ax.set_yscale("log")
    if log_x:
        from matplotlib.ticker import FuncFormatter

        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    if nominal is not None:
        ax.axvline(nominal, color="k", lw=0.8, ls=":", label="rig (nominal)")
    if ticks:
        ax.set_xticks([t for t, _ in ticks], [s for _, s in ticks], rotation=30, ha="right")
    ax.set_xlabel(xlabel or axis)
    ax.set_ylabel(f"{ylabel}; x on top = failed (thick: paper gains)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    if secondary is not None:
        fwd, inv, lab = secondary
        sec = ax.secondary_xaxis("top", functions=(fwd, inv))
        sec.set_xlabel(lab)
        if log_x:
            from matplotlib.ticker import FuncFormatter

            sec.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
            sec.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_err2(rows: Sequence[Row], axis: str, path: Path, title: str, **kw: Any) -> Path:
    """:func:`plot_metric` of err2."""
    return plot_metric(rows, axis, path, title, **kw)
