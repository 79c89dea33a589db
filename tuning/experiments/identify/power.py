"""The power test of the identification: could the method find a rig model at all?

For each synthetic truth (a point of the model: knob and register values), Tables 1-2 are
simulated at the truth on their own noise seeds, each printed cell is given a scatter of the
size the paper's tables imply, and the whole pipeline runs on these synthetic tables as on the
paper's: the joint fit (the main fit's budget, one restart), the threshold, the ensemble and
slices, the verdicts, and the leave-one-trajectory-out folds (three searches of the main fit's
budget: the six leave-one-controller-out folds of every truth would cost twice the whole
test; the paper's tables get both kinds). Reported per truth: whether each
knob's truth lies in its stated interval and each register's truth among its accepted values
(recovery), and how often the fitted model beats the trivial predictor on held-out cells.

Scatter levels (``power.scatter``):

``residual``  log10 of every simulated err1 and err2 moves by a normal draw of standard
              deviation sigma = sqrt(best loss of the joint fit on the paper's tables): the
              paper's own misfit to the best model, all of it read as scatter (an upper bound:
              model error counts as scatter here).
``rounding``  each cell moves by a uniform relative error within the printed precision of the
              paper's value of that cell (``9`` is 8.5-9.5, ``0.346`` is 0.3455-0.3465): the
              least scatter the printed tables carry (a lower bound).
``none``      the simulated cells as they are (seed noise only).

The threshold: in every synthetic run the truth's loss on the fit seeds lies above the best
trial's by a *gap* (the fit adapts to the scatter). The threshold of a run is widened to at
least the largest gap of the OTHER truths' runs at the same scatter level (held out: a run
never calibrates itself); the paper fit's threshold uses the largest gap at the ``residual``
level (or the first level run).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.reproduce.summary import COLUMNS
from tuning.experiments.identify.fit import analyse, folds, objective_for, point_of, search
from tuning.experiments.identify.search import Cells, ModelSpace, loss_at
from tuning.experiments.identify.study import Evaluator, IdentifySpec, View, paper_target

__all__ = ["power_test", "printed_halfwidth", "scatter_target", "truths"]


def printed_halfwidth(v: float) -> float:
    """Relative half-width of the printed precision of ``v`` (``9`` -> 0.5 / 9; trailing zeros
    of an integer are not significant: ``1300`` -> 50 / 1300)."""
    if not v > 0:
        return 0.0
    text = f"{v:.6g}"
    if "e" in text:
        mant, _, exp = text.partition("e")
        digits = mant.replace(".", "").replace("-", "").lstrip("0")
        e = int(exp) - (len(mant.partition(".")[2]) if "." in mant else 0)
        return 0.5 * 10.0**e / v if digits else 0.0
    if "." in text:
        decimals = len(text.partition(".")[2])
        return 0.5 * 10.0 ** (-decimals) / v
    stripped = text.rstrip("0")
    return 0.5 * 10.0 ** (len(text) - len(stripped)) / v


def scatter_target(view: View, paper: View, level: str, sigma: float, rng: np.random.Generator) -> View:
    """``view`` with the scatter of ``level`` on every running cell's err1 and err2 (cells in a
    fixed order, so a seed gives the same tables)."""
    out: View = {}
    for key in sorted(view):
        row = dict(view[key])
        if not row["failed"]:
            for m in ("err1", "err2"):
                if row.get(m) is None:
                    continue
                if level == "residual":
                    row[m] = row[m] * 10.0 ** rng.normal(0.0, sigma)
                elif level == "rounding":
                    p = (paper.get(key) or {}).get(m)
                    h = printed_halfwidth(p) if p else 0.0
                    row[m] = row[m] * (1.0 + rng.uniform(-h, h))
        out[key] = row
    return out


def truths(
    spec: IdentifySpec, space: ModelSpace, first: Mapping[str, Any]
) -> list[tuple[str, dict[str, float], dict[str, Any]]]:
    """The study file's truths (a ``draw`` is uniform over the knobs' box, registers at their
    defaults unless given), then the joint fit's best point on the paper's tables."""
    out = []
    for name, t in spec.power["truths"].items():
        knobs = dict(spec.defaults)
        if t["draw"] is not None:
            u = np.random.default_rng([7919, t["draw"]]).uniform(size=space.size)
            knobs.update(space.point(space.from_unit(u[None, :])[0])[0])
        knobs.update(t["knobs"])
        regs = dict(spec.default_registers)
        regs.update(t["registers"])
        out.append((name, knobs, regs))
    k, r = point_of(space, first["point"])
    out.append(("paper fit", k, dict(spec.default_registers, **r)))
    return out


def power_test(
    spec: IdentifySpec, ev: Evaluator, cells: Cells, first: Mapping[str, Any], storage: Path, progress: bool
) -> dict[str, Any]:
    """Every truth at every scatter level through the whole pipeline (see the module docstring)."""
    paper = paper_target()
    full = ModelSpace(spec.knobs, spec.registers)
    sigma_residual = math.sqrt(first["best"]["loss"])
    all_cells = tuple((c, col) for c in spec.controllers for col in COLUMNS if (c, col) in paper)
    runs: list[dict[str, Any]] = []
    for li, level in enumerate(spec.power["scatter"]):
        sigma = sigma_residual if level == "residual" else 0.0
        for ti, (name, knobs, regs) in enumerate(truths(spec, full, first)):
            clean = ev.batch_views([(knobs, regs)], all_cells, spec.power["seeds"])[0]
            target = scatter_target(clean, paper, level, sigma, np.random.default_rng([104729, li, ti]))
            obj = objective_for(spec, ev, target, cells)
            label = f"power-{level}-{ti}"
            found = search(spec, obj, storage, label, 1, spec.trials, progress)
            tvec = obj.space.vector_of(knobs, regs)
            truth_loss = loss_at(obj, [tvec])[0]
            runs.append(
                {
                    "level": level,
                    "truth": name,
                    "knobs": knobs,
                    "registers": dict(regs),
                    "label": label,
                    "target": target,
                    "obj": obj,
                    "found": found,
                    "truth_loss": truth_loss,
                    "best_loss": found[0][0]["loss"],
                    "gap": truth_loss - found[0][0]["loss"],
                }
            )
    rows = []
    for run in runs:
        others = [r["gap"] for r in runs if r["level"] == run["level"] and r is not run]
        floor = max([0.0, *others])
        res = analyse(spec, run["obj"], run["found"], delta_floor=floor)
        rec = _recovery(run["obj"].space, res, run["knobs"], run["registers"])
        fold_rows = folds(_loto_only(spec), ev, run["target"], cells, storage, run["label"], progress)
        wins = [f["heldout"]["fitted"] < f["heldout"]["trivial"] for f in fold_rows]
        rows.append(
            {
                "level": run["level"],
                "truth": run["truth"],
                "knobs": run["knobs"],
                "registers": run["registers"],
                "truth_loss": run["truth_loss"],
                "best_loss": run["best_loss"],
                "gap": run["gap"],
                "delta_floor": floor,
                "threshold": res["threshold"],
                "verdicts": res["verdicts"],
                "recovery": rec,
                "folds": [{k: f[k] for k in ("fold", "heldout", "point", "n_terms")} for f in fold_rows],
                "heldout_wins": int(sum(wins)),
                "heldout_folds": len(wins),
                "heldout_fitted": float(np.mean([f["heldout"]["fitted"] for f in fold_rows]))
                if fold_rows
                else None,
                "heldout_trivial": float(np.mean([f["heldout"]["trivial"] for f in fold_rows]))
                if fold_rows
                else None,
            }
        )
    levels = list(spec.power["scatter"])
    ref = "residual" if "residual" in levels else levels[0]
    delta = max([0.0, *(r["gap"] for r in rows if r["level"] == ref)])
    return {
        "sigma_residual": sigma_residual,
        "levels": levels,
        "delta_level": ref,
        "delta": delta,
        "seeds": list(spec.power["seeds"]),
        "rows": rows,
        "summary": _summary(rows, levels),
    }


def _loto_only(spec: IdentifySpec) -> IdentifySpec:
    import dataclasses

    return dataclasses.replace(spec, loto=True, loco=False)


def _recovery(
    space: ModelSpace, res: Mapping[str, Any], knobs: Mapping[str, float], regs: Mapping[str, Any]
) -> dict[str, Any]:
    """Which knobs' truths lie in their intervals and which registers' truths are accepted."""
    kn = {}
    for v in res["verdicts"]["knobs"]:
        lo, hi = v["interval"]
        x = float(knobs[v["knob"]])
        kn[v["knob"]] = bool(lo - 1e-12 <= x <= hi + 1e-12)
    rg = {}
    for v, r in zip(res["verdicts"]["registers"], space.registers):
        rg[r.name] = str(regs[r.name]) in v["accepted"]
    # a truth is recovered when every knob and register is
    return {
        "knobs": kn,
        "registers": rg,
        "all": all(kn.values()) and all(rg.values()),
        "knobs_rate": sum(kn.values()) / len(kn) if kn else None,
        "registers_rate": sum(rg.values()) / len(rg) if rg else None,
    }


def _summary(rows: Sequence[Mapping[str, Any]], levels: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for level in levels:
        rs = [r for r in rows if r["level"] == level]
        folds_n = sum(r["heldout_folds"] for r in rs)
        out.append(
            {
                "level": level,
                "truths": len(rs),
                "recovered_all": sum(r["recovery"]["all"] for r in rs),
                "knobs_recovered": float(np.mean([r["recovery"]["knobs_rate"] for r in rs])) if rs else None,
                "registers_recovered": float(np.mean([r["recovery"]["registers_rate"] for r in rs]))
                if rs
                else None,
                "heldout_wins": sum(r["heldout_wins"] for r in rs),
                "heldout_folds": folds_n,
                "truths_beating_trivial": sum(
                    1
                    for r in rs
                    if r["heldout_fitted"] is not None and r["heldout_fitted"] < r["heldout_trivial"]
                ),
                "max_gap": max((r["gap"] for r in rs), default=None),
            }
        )
    return out
