"""A study's table: one row per cell and gain set, its data files, and number formatting.

One row per cell and gain set (``frozen``: the paper's gains; ``retuned``: tuned at the
point), with the seed statistics of the metrics of :func:`capri_gym.metrics.compute_metrics`.
A gain set *fails* at a cell when at least half of its seeds failed
(:func:`capri_gym.seed_stats.seed_statistics`) (diverged, or err2 above
:data:`capri_gym.metrics.FAIL_ERR2`), the rule of ``capri reproduce``; its err2 is then not
used in any answer. The figures are :mod:`tuning.experiments.studies.figures`.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.provenance import to_jsonable
from capri_gym.seed_stats import SEED_STATISTICS, seed_statistics
from tuning.experiments.studies.cells import Cell
from tuning.experiments.studies.spec import StudySpec
from tuning.intervals import selection_interval

__all__ = ["Row", "table", "write_data", "read_rows", "fmt", "select"]

Row = dict[str, Any]


def table(spec: StudySpec, cells: Sequence[tuple[Cell, Mapping[str, Any]]]) -> list[Row]:
    """One row per cell and gain set (see the module docstring)."""
    rows: list[Row] = []
    fields = [a.field for s in spec.sweeps for a in s.axes]
    fields = list(dict.fromkeys(fields))
    for cell, res in cells:
        for label in ("frozen", "retuned"):
            if label not in res:
                continue
            stats = seed_statistics(res[label]["metrics"])
            row: Row = {
                "sweep": cell.point.sweep,
                "point": cell.point.key,
                **{f: cell.point.values.get(f) for f in fields},
                "nominal": is_nominal(spec, cell),
                "controller": cell.controller,
                "trajectory": cell.trajectory,
                "artefacts": cell.artefacts,
                "gains": label,
                **{k: stats[k] for k in ("seeds", "n_failed", "failed")},
                **{f"{k}_mean": stats[f"{k}_mean"] for k in SEED_STATISTICS},
                "err2_median": stats["err2_median"],
            }
            row.update(_interval(res, label))
            row["gain_values"] = json.dumps(res[label]["gains"])
            t = res.get("tuning") or {}
            row["tuning_trials"] = t.get("trials") if label == "retuned" else None
            row["cell_wall_s"] = res.get("wall_s")
            rows.append(row)
    return rows


def _seed_err2(metrics: Mapping[str, Any]) -> list[float]:
    """err2 per seed, nan where the seed failed."""
    return [math.nan if f or v is None else float(v) for v, f in zip(metrics["err2"], metrics["failed"])]


def _interval(res: Mapping[str, Any], label: str) -> Row:
    """err2 per seed, per restart, and the 95 % interval of the cell's err2
    (:func:`tuning.intervals.selection_interval`)."""
    restarts = res.get("restarts") if label == "retuned" else None
    sets = restarts or [res[label]]
    values = np.array([_seed_err2(s["metrics"]) for s in sets])
    tuning = np.array([s.get("tuning_objective", 0.0) for s in sets])
    lo, hi = selection_interval(values, tuning)
    out: Row = {"err2_lo": lo, "err2_hi": hi,
                "interval": f"{len(sets)} restarts x {values.shape[1]} seeds" if restarts
                else f"{values.shape[1]} seeds",
                "err2_seeds": _seed_err2(res[label]["metrics"])}
    if restarts:
        out["restart_err2_means"] = [seed_statistics(s["metrics"])["err2_mean"] for s in sets]
        out["restart_tuning_objectives"] = [float(t) for t in tuning]
    return out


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


def read_rows(path: Path) -> list[Row]:
    """The rows of a ``results.json`` as :func:`table` made them (JSON's null back to nan in
    the statistics columns, to +inf at an interval's end)."""
    rows = json.loads(Path(path).read_text())["rows"]

    def back(k: str, v: Any) -> Any:
        if v is not None:
            return v
        if k.endswith(("_lo", "_hi")):
            return math.inf  # an interval end stored as null: its replicates failed
        return math.nan if k.endswith(("_mean", "_median")) else v

    return [{k: back(k, v) for k, v in r.items()} for r in rows]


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
