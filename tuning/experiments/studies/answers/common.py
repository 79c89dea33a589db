"""What every study's answer uses: row look-ups, the failure rule, the gains in prose, and the
sections every study report has (fixed gains, failures, what ran)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.scenario import Scenario
from tuning.experiments.studies.cells import RunStats
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt, select

__all__ = ["Section", "ok", "err2", "one", "cases", "ctrls", "gain_sets", "gain_text", "fixed_gains",
           "failure_summary", "what_ran"]

FLEX = ("spb", "c1", "c3", "c4")
"""The flexible-joint designs (the paper's comparison against SLI)."""


@dataclass
class Section:
    """Markdown lines, figure paths and the numbers of an answer."""

    lines: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)


def ok(r: Row | None) -> bool:
    """The gain set ran at this cell: fewer than half of its seeds failed, err2 finite."""
    return r is not None and not r["failed"] and math.isfinite(r["err2_mean"])


def err2(r: Row | None) -> float:
    """Mean err2 over the seeds (1e-4 rad^2 s), nan where the gain set failed."""
    return r["err2_mean"] if ok(r) else math.nan


def one(rows: Sequence[Row], **where: Any) -> Row | None:
    """The first row matching ``where`` (column = value), or None."""
    rs = select(rows, **where)
    return rs[0] if rs else None


def cases(rows: Sequence[Row]) -> list[tuple[Any, str]]:
    """(trajectory, artefact profile) pairs in table order."""
    return list(dict.fromkeys((r["trajectory"], r["artefacts"]) for r in rows))


def ctrls(rows: Sequence[Row]) -> list[str]:
    """Controller ids in table order."""
    return list(dict.fromkeys(r["controller"] for r in rows))


def gain_sets(rows: Sequence[Row]) -> list[str]:
    """Gain sets (``frozen``, ``retuned``) in table order."""
    return list(dict.fromkeys(r["gains"] for r in rows))


def nominal_value(spec: StudySpec, axis: str) -> Any:
    """The rig's value of a swept field (the study file's ``nominal``)."""
    return spec.nominal.get(axis)


def gain_text(spec: StudySpec) -> str:
    """The gain sets of a study in prose (frozen, and how the re-tuned ones were tuned)."""
    r = spec.retune
    s = f"frozen `{spec.frozen}` (solid lines)"
    if r is not None:
        s += (
            f" and re-tuned at every point (dashed; {r.sampler}, {r.trials} trials in batches of "
            f"{r.batch_size} on {r.seeds} tuning seed(s), started from the paper's gains and the gains "
            "tuned at the nearest point)"
        )
    return s


def fixed_gains(spec: StudySpec, rows: Sequence[Row]) -> Section:
    """Question 5: frozen trajectory-1 gains against gains re-tuned at the same cell."""
    sec = Section()
    if spec.retune is None:
        sec.lines = [
            "This study does not re-tune: every number above is for the frozen gains "
            f"`{spec.frozen}`, so the degradation above is the answer for its points."
        ]
        return sec
    sec.numbers = _fixed_gain_numbers(rows)
    sec.lines = [
        "err2 of the frozen gains divided by err2 of the gains re-tuned at the same cell (point, "
        "trajectory, sensors), where both run; and the cells where only the frozen gains fail. A "
        "ratio below 1 means the small re-tuning budget did not find the frozen gains' err2 (the "
        "tuning objective also weighs inputs and chattering, and it tunes on fewer seeds than "
        "the evaluation).",
        "",
        "| controller | cells | median ratio | max ratio | worst at | ratio > 2 | ratio < 1 | frozen fail, "
        "re-tuned ok | re-tuned fail, frozen ok | both fail |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c, v in sec.numbers.items():
        sec.lines.append(
            f"| {c.upper()} | {v['cells']} | {fmt(v['median_ratio'])} | {fmt(v['max_ratio'])} | "
            f"{v['worst_at'] or '-'} | {v['ratio_above_2']}/{v['compared']} | "
            f"{v['ratio_below_1']}/{v['compared']} | "
            f"{v['frozen_fail_retuned_ok']} | {v['retuned_fail_frozen_ok']} | {v['both_fail']} |"
        )
    return sec


def _fixed_gain_numbers(rows: Sequence[Row]) -> dict[str, Any]:
    """Per controller: frozen/re-tuned err2 ratios over the cells where both run, and the
    counts of cells where one or both fail."""
    per: dict[str, Any] = {}
    for ctrl in ctrls(rows):
        ratios, frozen_only_fail, both_fail, cells, retuned_only_fail = [], 0, 0, 0, 0
        worst = None
        for f in select(rows, controller=ctrl, gains="frozen"):
            t = one(rows, controller=ctrl, gains="retuned", point=f["point"], trajectory=f["trajectory"],
                    artefacts=f["artefacts"])
            if t is None:
                continue
            cells += 1
            if not ok(f) and ok(t):
                frozen_only_fail += 1
            elif not ok(f) and not ok(t):
                both_fail += 1
            elif ok(f) and not ok(t):
                retuned_only_fail += 1
            elif ok(f) and ok(t) and t["err2_mean"] > 0:
                r = f["err2_mean"] / t["err2_mean"]
                ratios.append(r)
                if worst is None or r > worst[0]:
                    worst = (r, f"{f['point']} traj {f['trajectory']} {f['artefacts']}")
        a = np.array(ratios)
        per[ctrl] = {
            "cells": cells,
            "median_ratio": float(np.median(a)) if a.size else math.nan,
            "max_ratio": float(a.max()) if a.size else math.nan,
            "worst_at": worst[1] if worst else None,
            "frozen_fail_retuned_ok": frozen_only_fail,
            "retuned_fail_frozen_ok": retuned_only_fail,
            "both_fail": both_fail,
            "ratio_below_1": int((a < 1).sum()),
            "ratio_above_2": int((a > 2).sum()),
            "compared": int(a.size),
        }
    return per


def failure_summary(rows: Sequence[Row]) -> list[str]:
    """Counts of failed gain sets per controller (never presented as values)."""
    out = [
        "A gain set fails at a cell when half of its seeds or more diverge or end with err2 above the "
        "failure level; failed cells are marked x in the figures and tables.",
        "",
        "| controller | gains | failed / cells | failed seeds / seeds |",
        "| --- | --- | --- | --- |",
    ]
    for c in ctrls(rows):
        for g in gain_sets(rows):
            rs = select(rows, controller=c, gains=g)
            if rs:
                out.append(
                    f"| {c.upper()} | {g} | {sum(r['failed'] for r in rs)}/{len(rs)} | "
                    f"{sum(r['n_failed'] for r in rs)}/{sum(r['seeds'] for r in rs)} |"
                )
    return out


def what_ran(spec: StudySpec, stats: RunStats) -> list[str]:
    """Settings of the run in prose."""
    sweeps = []
    for s in spec.sweeps:
        ax = "; ".join(
            f"`{a.field}` "
            + (
                f"in [{fmt(a.bounds[0])}, {fmt(a.bounds[1])}]"
                if a.bounds
                else f"= {', '.join(fmt(v) for v in a.values)}"
            )
            + (" (relative)" if a.relative else "")
            for a in s.axes
        )
        sweeps.append(
            f"- sweep `{s.name}` ({s.design}{f', {s.draws} draws, seed {s.seed}' if s.draws else ''}): {ax}"
        )
    T, window = _scenario_T(spec)
    return [
        *sweeps,
        f"- controllers {', '.join(spec.controllers)}; "
        f"trajectories {', '.join(map(str, spec.trajectories))}; "
        f"artefact profiles {', '.join(spec.artefacts)}; base scenario overrides {spec.scenario or 'none'}",
        f"- evaluation seeds {list(spec.seeds)} for profiles with noise (seed 0 alone for deterministic "
        "ones)",
        f"- episodes of {T:g} s, metrics over {window[0]:g}-{window[1]:g} s (section 10 of capri-model.md)",
        f"- gains: {gain_text(spec)}",
        f"- nominal point (the rig): {spec.nominal}",
    ]


def _scenario_T(spec: StudySpec) -> tuple[float, tuple[float, float]]:
    sim = {k: v for k, v in spec.scenario.items() if k.startswith("sim.") or k == "window"}
    s = Scenario().replace(**sim)
    return s.sim.T, s.metric_window
