"""What every study's answer uses: row look-ups, the failure rule, the gains in prose, and the
sections every study report has (fixed gains, failures, what ran)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.reproduce.usable import UsableRule
from capri_gym.scenario import Scenario
from tuning.experiments.studies.cells import RunStats
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt, select

__all__ = ["Section", "case_filter", "profile_label", "ok", "usable", "why_unusable", "mark", "err2", "one",
           "cases", "ctrls", "gain_sets", "gain_text", "fixed_gains", "failure_summary", "what_ran", "RULE",
           "ERR2_FLOOR", "input_text", "err2_lo", "err2_hi", "rig_models", "differing_stages",
           "dependence_lines", "DEFAULT_MODEL", "per_model"]

FLEX = ("spb", "c1", "c3", "c4")
"""The flexible-joint designs (the paper's comparison against SLI)."""

RULE = UsableRule.paper()
"""The usable-run rule of every study (:mod:`capri_gym.reproduce.usable`): tracking within the
worst err2 the paper printed for the trajectory, input within the worst saturation share and
chattering of the runs the paper accepted."""


DEFAULT_MODEL = "paper"
"""The default rig model: the package's ``paper`` profile (case (c) of capri-artefacts.md)."""


def rig_models(rows: Sequence[Row]) -> list[str]:
    """The artefact profiles of a table that model the rig (every one but ``ideal``/``none``),
    the default first."""
    arts = [a for a in dict.fromkeys(r["artefacts"] for r in rows) if a not in ("ideal", "none")]
    return sorted(arts, key=lambda a: a != DEFAULT_MODEL)


def differing_stages(model: str, base: str = DEFAULT_MODEL) -> list[str]:
    """The stages (and scalars: delay, saturation) in which profile ``model`` differs from
    ``base``: what a conclusion that changes between them depends on."""
    from capri_gym.artefacts import get_profile

    a, b = get_profile(base).to_dict(), get_profile(model).to_dict()
    return [k for k in a if k != "name" and a[k] != b.get(k)]


def dependence_lines(conclusions: Mapping[str, Mapping[str, str]], models: Sequence[str]) -> list[str]:
    """The model-dependence table: each conclusion under every rig model, labelled "holds under
    every model" or "depends on <stages> (<model>)" for each model where it differs from the
    default model's (the stages in which that model's profile differs from the default).

    Parameters
    ----------
    conclusions
        {conclusion: {rig model: the conclusion's value in words}}.
    models
        The rig models (:func:`rig_models`).
    """
    out = ["Model dependence: each conclusion under every rig model of this table (the default "
           f"`{DEFAULT_MODEL}` profile first)."]
    if len(models) < 2:
        only = ", ".join(models) or "none"
        return out + ["", f"This table has one rig model ({only}): how its conclusions depend on the model "
                      "is not measured here."]
    out += ["", "| conclusion | " + " | ".join(f"`{profile_label(m)}`" for m in models) + " | label |",
            "|" + " --- |" * (len(models) + 2)]
    for what, by_model in conclusions.items():
        ref = by_model.get(models[0])
        differ = [m for m in models[1:] if by_model.get(m) != ref]
        why = [f"{', '.join(differing_stages(m, models[0])) or 'the model'} (`{profile_label(m)}`)"
               for m in differ]
        label = "holds under every model" if not differ else "depends on " + "; ".join(why)
        out.append(f"| {what} | " + " | ".join(by_model.get(m, "-") for m in models) + f" | {label} |")
    return out


def per_model(cases: Mapping[str, Any], models: Sequence[str],
              read: Any) -> dict[str, dict[str, str]]:
    """Conclusions of every case (``traj<t>/<model>``) of the rig models, gathered per
    trajectory: ``read(case) -> {conclusion: value}`` -> {"traj<t>: conclusion": {model: value}}."""
    out: dict[str, dict[str, str]] = {}
    for key, case in cases.items():
        traj, model = key.split("/", 1)
        if model not in models:
            continue
        for what, value in read(case).items():
            out.setdefault(f"{traj}: {what}", {})[model] = value
    return out


def _err2_floor() -> float:
    p = Scenario().artefacts.potentiometer
    return 10.0 * p.sigma**2 / 1e-4


ERR2_FLOOR = _err2_floor()
"""The smallest err2 the rig's own p12 measurement resolves (1e-4 rad^2 s): the 10 s window
times the potentiometer's noise variance (1.5 mrad RMS: 0.225). A ratio of err2 values is only
formed where its denominator is above it; below it the rig could not tell the two apart."""


@dataclass
class Section:
    """Markdown lines, figure paths and the numbers of an answer."""

    lines: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)


def ok(r: Row | None) -> bool:
    """The gain set ran at this cell: fewer than half of its seeds failed, err2 finite."""
    return r is not None and not r["failed"] and math.isfinite(r["err2_mean"])


def usable(r: Row | None) -> bool:
    """The gain set ran at this cell and its tracking and input are within :data:`RULE`."""
    return ok(r) and RULE.usable(r, r["trajectory"], "_mean")  # type: ignore[index]


def why_unusable(r: Row | None) -> list[str]:
    """The limits of :data:`RULE` a cell that ran crosses (``[]``: usable, failed or absent)."""
    return RULE.reasons(r, r["trajectory"], "_mean") if ok(r) else []  # type: ignore[index]


def err2_lo(r: Row | None) -> float:
    """The low end of err2's 95 % interval (seeds x restarts; the value itself for rows
    without one), nan where the gain set failed."""
    return r.get("err2_lo", r["err2_mean"]) if ok(r) else math.nan  # type: ignore[union-attr]


def err2_hi(r: Row | None) -> float:
    """The high end of err2's 95 % interval, nan where the gain set failed."""
    return r.get("err2_hi", r["err2_mean"]) if ok(r) else math.nan  # type: ignore[union-attr]


def mark(r: Row | None, digits: int = 3) -> str:
    """err2 for a table: ``x`` failed, ``-`` absent, the value with its 95 % interval when it
    has width, and ``u`` when unusable."""
    if r is None:
        return "-"
    if not ok(r):
        return "x"
    lo, hi = err2_lo(r), err2_hi(r)
    band = f" [{fmt(lo, 2)}, {fmt(hi, 2) if math.isfinite(hi) else 'fails'}]" if hi > lo else ""
    return fmt(r["err2_mean"], digits) + band + ("" if usable(r) else " u")


def input_text(r: Row | None) -> str:
    """Joint 2's input at a cell for a table: saturation share (%) / chattering (A per sample)."""
    if r is None:
        return "-"
    if not ok(r):
        return "x"
    return f"{fmt(100 * r['sat_frac2_mean'], 2)} % / {fmt(r['chattering2_mean'], 2)}"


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


def profile_label(art: str) -> str:
    """A short name of an artefact profile for file names and titles: a profile file's stem
    (``fitted_profile`` for ``results/studies/identify/fitted_profile.yaml``), else its name."""
    p = Path(str(art))
    return p.stem if p.suffix.lower() in (".yaml", ".yml", ".json") else str(art)


def case_filter(key: str) -> dict[str, Any]:
    """A case key of the numbers (``traj1/paper``) -> its row filter (trajectory, artefacts)."""
    traj, art = key.split("/", 1)
    t = traj.removeprefix("traj")
    return {"trajectory": int(t) if t.isdigit() else t, "artefacts": art}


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
    """Question 5: frozen trajectory-1 gains against gains re-tuned at the same cell, per
    sensor case (artefact profile), never pooled."""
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
        "trajectory), per sensor case, where both are usable and the re-tuned err2 is above the "
        f"rig's measurement floor ({fmt(ERR2_FLOOR)}: below it the rig cannot tell two errors apart); "
        "and the cells where only one gain set is usable (u: it ran, beyond the usable-run rule; "
        "x: it failed). A ratio below 1 means the re-tuning did not find the frozen gains' err2 (the "
        "tuning objective also weighs inputs and chattering, and it tunes on other seeds than "
        "the evaluation).",
        "",
        "| controller | sensors | cells | compared | median ratio | max ratio | worst at | ratio > 2 | "
        "ratio < 1 | below floor | frozen not usable, re-tuned usable | re-tuned not usable, frozen usable | "
        "neither usable |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c, per in sec.numbers.items():
        for art, v in per.items():
            n = v["compared"]
            sec.lines.append(
                f"| {c.upper()} | {art} | {v['cells']} | {n} | {fmt(v['median_ratio'])} | "
                f"{fmt(v['max_ratio'])} | "
                f"{v['worst_at'] or '-'} | {v['ratio_above_2']}/{n} | {v['ratio_below_1']}/{n} | "
                f"{v['below_floor']} | {v['frozen_not_usable_retuned_usable']} | "
                f"{v['retuned_not_usable_frozen_usable']} | {v['neither_usable']} |"
            )
    return sec


def _fixed_gain_numbers(rows: Sequence[Row]) -> dict[str, Any]:
    """Per controller and sensor case: frozen/re-tuned err2 ratios over the cells where both
    are usable and the denominator is above :data:`ERR2_FLOOR`, and the counts of the rest."""
    per: dict[str, Any] = {}
    for ctrl in ctrls(rows):
        per[ctrl] = {}
        for art in dict.fromkeys(r["artefacts"] for r in rows):
            ratios, frozen_only, retuned_only, neither, cells, below = [], 0, 0, 0, 0, 0
            worst = None
            for f in select(rows, controller=ctrl, gains="frozen", artefacts=art):
                t = one(rows, controller=ctrl, gains="retuned", point=f["point"], trajectory=f["trajectory"],
                        artefacts=art)
                if t is None:
                    continue
                cells += 1
                uf, ut = usable(f), usable(t)
                if not uf and ut:
                    frozen_only += 1
                elif uf and not ut:
                    retuned_only += 1
                elif not uf and not ut:
                    neither += 1
                elif t["err2_mean"] <= ERR2_FLOOR:
                    below += 1
                else:
                    r = f["err2_mean"] / t["err2_mean"]
                    ratios.append(r)
                    if worst is None or r > worst[0]:
                        worst = (r, f"{f['point']} traj {f['trajectory']}")
            if not cells:
                continue
            a = np.array(ratios)
            per[ctrl][art] = {
                "cells": cells,
                "compared": int(a.size),
                "median_ratio": float(np.median(a)) if a.size else math.nan,
                "max_ratio": float(a.max()) if a.size else math.nan,
                "worst_at": worst[1] if worst else None,
                "below_floor": below,
                "frozen_not_usable_retuned_usable": frozen_only,
                "retuned_not_usable_frozen_usable": retuned_only,
                "neither_usable": neither,
                "ratio_below_1": int((a < 1).sum()),
                "ratio_above_2": int((a > 2).sum()),
            }
    return per


def failure_summary(rows: Sequence[Row]) -> list[str]:
    """Counts of failed and of unusable gain sets per controller (never presented as values),
    with the limits the unusable ones cross."""
    lim = RULE.describe()
    out = [
        "A gain set fails at a cell when half of its seeds or more diverge or end with err2 above the "
        "failure level (x in the figures and tables). It is unusable (u) when it runs but its seed "
        "means are beyond the worst the paper accepted (`capri_gym/reproduce/usable.py`): err2 above "
        f"{', '.join(f'{v:g} on trajectory {k}' for k, v in lim['err2'].items())} (1e-4 rad^2 s), "
        f"a joint saturated for more than {', '.join(f'{100 * v:g} %' for v in lim['sat_frac'].values())} "
        "of the periods (joints 1, 2), or chattering above "
        f"{', '.join(f'{v:g}' for v in lim['chattering'].values())} A per sample. No summary counts a "
        "failed or unusable gain set as a win.",
        "",
        "| controller | gains | failed / cells | failed seeds / seeds | unusable / cells | why (cells) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for c in ctrls(rows):
        for g in gain_sets(rows):
            rs = select(rows, controller=c, gains=g)
            if rs:
                why: dict[str, int] = {}
                for r in rs:
                    for reason in why_unusable(r):
                        key = reason.split()[0]
                        why[key] = why.get(key, 0) + 1
                bad = sum(1 for r in rs if ok(r) and not usable(r))
                out.append(
                    f"| {c.upper()} | {g} | {sum(r['failed'] for r in rs)}/{len(rs)} | "
                    f"{sum(r['n_failed'] for r in rs)}/{sum(r['seeds'] for r in rs)} | {bad}/{len(rs)} | "
                    + (", ".join(f"{k} {n}" for k, n in why.items()) or "-") + " |"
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
