"""A study cell as a ``capri simulate`` command line: every report says how to rerun a cell by hand.

A cell is a Scenario built from dotted overrides (:func:`tuning.experiments.studies.cells.plan_cells`);
``capri simulate --set DOTTED=VALUE ... --seeds K --json`` builds the same Scenario (the controller
believing the plant as set) and prints the same seed statistics as the cell's row in
``results.json``, to the last bit for the frozen gains.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence

from capri_gym.commands.checks import set_flags
from tuning.experiments.studies.cells import Cell, plan_cells
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt

__all__ = ["cell_command", "example_rows", "by_hand_lines"]

_OWN_FLAGS = {"sim.Ts": "--Ts", "sim.substeps": "--substeps", "sim.T": "--T"}
"""Scenario fields ``capri simulate`` sets with its own option rather than ``--set``."""


def _cell(spec: StudySpec, row: Row, cells: Sequence[Cell] | None = None) -> Cell:
    key = (row["point"], row["controller"], str(row["trajectory"]), row["artefacts"])
    hit = next((c for c in (plan_cells(spec) if cells is None else cells) if c.key == key), None)
    if hit is None:
        raise ValueError(f"study {spec.name!r} has no cell {key}")
    return hit


def cell_command(spec: StudySpec, row: Row, cells: Sequence[Cell] | None = None) -> list[str]:
    """The ``capri simulate`` argument list that reruns ``row``'s cell with the frozen gains
    (``cells``: the study's :func:`plan_cells`, when the caller has them).

    Raises
    ------
    ValueError
        A row of re-tuned gains (their gains are in ``gain_values``: save them to a file and
        pass ``--gains FILE``), or a row whose cell the study file does not plan.
    """
    if row["gains"] != "frozen":
        raise ValueError("a re-tuned row's gains are in its gain_values; rerun it with --gains FILE")
    cell = _cell(spec, row, cells)
    over = {k: v for k, v in cell.overrides.items() if k not in ("artefacts", "trajectory")}
    own = [a for k, flag in _OWN_FLAGS.items() if k in over for a in (flag, repr(over.pop(k)))]
    argv = ["capri", "simulate", "--controller", row["controller"], "--traj", str(row["trajectory"]),
            "--artefacts", row["artefacts"], "--gains", spec.frozen, *own, *set_flags(over),
            "--seeds", str(int(row["seeds"])), "--json"]
    return argv


def example_rows(rows: Sequence[Row]) -> list[Row]:
    """The rows a report reruns by hand: per artefact profile, the first frozen row of SLI (or
    of the first controller) away from the nominal point, and the nominal one."""
    out: list[Row] = []
    for art in dict.fromkeys(r["artefacts"] for r in rows):
        frozen = [r for r in rows if r["gains"] == "frozen" and r["artefacts"] == art]
        ctrl = "sli" if any(r["controller"] == "sli" for r in frozen) else frozen[0]["controller"]
        mine = [r for r in frozen if r["controller"] == ctrl]
        off = next((r for r in mine if not r["nominal"]), None)
        if off is not None:
            out.append(off)
    return out


def by_hand_lines(spec: StudySpec, rows: Sequence[Row]) -> list[str]:
    """The report's section: one command per example row and the numbers it prints."""
    out = ["Each cell is a Scenario of dotted overrides; `capri simulate --set ...` builds the same one "
           "(the controller believing the plant as set) and prints the cell's seed statistics. These "
           "commands give the rows below of `results.json` (frozen gains; a re-tuned row's gains are in "
           "its `gain_values`, for `--gains FILE`):", ""]
    cells = plan_cells(spec)  # once: planning validates every scenario (1 s for uncertainty)
    for r in example_rows(rows):
        numbers = ", ".join(f"{k} {fmt(r[k], 6)}" for k in ("err2_mean", "chattering2_mean", "sat_frac2_mean")
                            if isinstance(r.get(k), float) and math.isfinite(r[k]))
        failed = f"{r['n_failed']}/{r['seeds']} seeds failed"
        out += [f"- {r['controller'].upper()}, point {r['point']}, trajectory {r['trajectory']}, "
                f"{r['artefacts']} sensors: {numbers or 'failed'} ({failed})",
                "", "  ```bash", f"  {shlex.join(cell_command(spec, r, cells))}", "  ```", ""]
    return out
