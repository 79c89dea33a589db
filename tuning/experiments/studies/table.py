"""A study's table: one row per cell and gain set, its data files, and number formatting.

One row per cell and gain set (``frozen``: the paper's gains; ``retuned``: tuned at the
point), with the seed statistics of the metrics of :func:`capri_gym.metrics.compute_metrics`.
A gain set *fails* at a cell when at least half of its seeds failed (diverged, or err2 above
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
from tuning.experiments.studies.cells import Cell
from tuning.experiments.studies.spec import StudySpec

__all__ = ["Row", "table", "write_data", "fmt", "select"]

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
