"""The identification: a joint fit of the rig model to Tables 1-2 through the tuning engine,
the threshold, the near-optimal ensemble, slices through every restart's best, verdicts per
knob and register, and the cross-validation folds.

Call order (:func:`tuning.experiments.identify.pipeline.identify`): the cells (every column of
Tables 1-2 the study fits, a column whose paper gains equal another's dropped:
:func:`table_cells`) -> the search (R restarts of the engine over the knobs and the registers
as categorical knobs, :func:`search`) -> the power test (:mod:`~tuning.experiments.identify.power`,
which calibrates the threshold) -> the analysis of the fit (:func:`analyse`: loss noise over seed
sets, threshold, ensemble, slices, verdicts, per restart and pooled) -> the validation rows on the
report seeds -> the folds (leave one controller out, leave one trajectory out: :func:`folds`),
each fitted with the main fit's per-restart budget.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.controllers import get_controller
from capri_gym.reproduce.config import load_repro_config
from capri_gym.reproduce.findings import scorecard
from capri_gym.reproduce.summary import COLUMNS
from capri_gym.sources import code_digest
from tuning.experiments.identify.search import Cells, LossObjective, ModelSpace, loss_at
from tuning.experiments.identify.study import (
    Evaluator,
    IdentifySpec,
    Knob,
    View,
    _digest,
    loss_of,
)

__all__ = [
    "search",
    "pooled_best",
    "analyse",
    "folds",
    "table_cells",
    "trivial_loco",
    "trivial_loto",
    "verdict",
    "space_for",
    "noise_seed_sets",
]

NOISE_SEED_BASE = 20
"""The loss-noise seed sets start here (set i: ``NOISE_SEED_BASE + i * len(seeds) ...``): apart
from the fit seeds, the report seeds and the synthetic targets' seeds of the study files."""


# ---- the cells ------------------------------------------------------------------------------------
def table_cells(
    spec: IdentifySpec, target: View, trajectories: Sequence[int] | None = None
) -> tuple[Cells, list[dict[str, str]]]:
    """The cells the fit compares, and the duplicates it drops.

    Every (controller, column) of Tables 1-2 on ``trajectories`` (default the fit's) that the
    target prints; a column ``t/1`` whose paper gains equal the controller's own gains of
    trajectory t (``t/t``) is the same experiment, so it is dropped (it would count one cell
    twice; the paper prints equal numbers for both).
    """
    trajs = spec.fit_trajectories if trajectories is None else tuple(trajectories)
    cells, dropped = [], []
    for c in spec.controllers:
        ctrl = get_controller(c)
        for col in COLUMNS:
            t, g = (int(x) for x in col.split("/"))
            if t not in trajs or (c, col) not in target:
                continue
            if (
                g != t
                and np.array_equal(ctrl.gains("paper", t, False), ctrl.gains(f"paper:{g}", t, False))
                and (c, f"{t}/{t}") in target
            ):
                dropped.append({"controller": c, "column": col, "same_as": f"{t}/{t}"})
                continue
            cells.append((c, col))
    return tuple(cells), dropped


def _geomean(values: Sequence[float]) -> float | None:
    v = [x for x in values if x is not None and x > 0]
    return float(np.exp(np.mean(np.log(v)))) if v else None


def trivial_loco(target: View, held: Cells, fit: Cells) -> View:
    """Leave one controller out: a held-out cell's err1 and err2 are the geometric means of the
    other controllers' paper values in the same column (those that run); a column where none
    runs is predicted to fail."""
    out: View = {}
    for c, col in held:
        others = [
            target[(cc, col)]
            for cc, cc_col in fit
            if cc_col == col and (cc, col) in target and not target[(cc, col)]["failed"]
        ]
        if not others:
            out[(c, col)] = {"failed": True, "err1": None, "err2": None}
            continue
        out[(c, col)] = {
            "failed": False,
            **{m: _geomean([o.get(m) for o in others]) for m in ("err1", "err2")},
        }
    return out


def trivial_loto(target: View, held: Cells, fit_trajectories: Sequence[int]) -> View:
    """Leave one trajectory out: a held-out cell of controller c is the geometric mean of c's
    own paper values (its own gains) on the fit trajectories; c failing on all of them predicts
    a failure."""
    out: View = {}
    for c, col in held:
        own = [
            target[(c, f"{u}/{u}")]
            for u in fit_trajectories
            if (c, f"{u}/{u}") in target and not target[(c, f"{u}/{u}")]["failed"]
        ]
        if not own:
            out[(c, col)] = {"failed": True, "err1": None, "err2": None}
            continue
        out[(c, col)] = {"failed": False, **{m: _geomean([o.get(m) for o in own]) for m in ("err1", "err2")}}
    return out


# ---- the search -----------------------------------------------------------------------------------
def space_for(spec: IdentifySpec, ev: Evaluator, cells: Cells) -> ModelSpace:
    """The knobs and the registers that can change ``cells`` (the others stay at their defaults)."""
    trajs = {int(col[0]) for _, col in cells}
    regs = tuple(r for r in spec.registers if any(ev.touches(r, t) for t in trajs))
    fixed = {r.name: r.values[0] for r in spec.registers if r not in regs}
    return ModelSpace(spec.knobs, regs, fixed)


def objective_for(spec: IdentifySpec, ev: Evaluator, target: View, cells: Cells) -> LossObjective:
    """The loss of ``cells`` against ``target`` on the fit seeds."""
    return LossObjective(
        ev, space_for(spec, ev, cells), target, cells, spec.seeds, spec.loss, spec.controllers
    )


def study_name(spec: IdentifySpec, obj: LossObjective, label: str) -> str:
    """The study of a search: hashed from everything that defines its loss and its sampler, the
    simulation code included (a change to the core starts new studies, never reuses stale trials)."""
    key = {
        "knobs": [k.__dict__ for k in obj.space.knobs],
        "registers": [[r.name, r.field, list(map(str, r.values))] for r in obj.space.registers],
        "fixed": {k: str(v) for k, v in obj.space.fixed.items()},
        "base": spec.base,
        "seeds": obj.seeds,
        "loss": dict(obj.loss),
        "cells": list(obj.cells),
        "target": _digest(sorted((f"{c} {col}", v) for (c, col), v in obj.target.items())),
        "sim": spec.sim,
        "sampler": spec.sampler,
        "seed": spec.sampler_seed,
        "batch": spec.batch_size,
        "code": code_digest(("tuning.experiments.identify.search",)),
    }
    return f"identify-{label}-{_digest(key)[:12]}"


def search(
    spec: IdentifySpec,
    obj: LossObjective,
    storage_path: Path,
    label: str,
    restarts: int,
    trials: int,
    progress: bool,
) -> list[list[dict[str, Any]]]:
    """``restarts`` independent searches of ``trials`` trials each through the tuning engine,
    stored in ``storage_path`` (SQLite: a rerun resumes them and runs only the missing trials).
    Every restart starts from the default point (its first trial). A study that holds more
    trials (a longer convergence run of the same search, :mod:`~tuning.experiments.identify.
    convergence`) gives its first ``trials``. These are the trials a search of this budget runs
    when both budgets are multiples of the batch and give TPE the same start-up phase
    (:func:`tuning.engine.setup.startup_trials`: ``max(10, batch)`` random trials once the
    budget is at least 4x that; every budget >= 64 with the batch of 16): each restart's
    sampler is seeded from its start, and its batches are the same. A study resumed after an
    interruption is re-seeded there and does not repeat a fresh run beyond that point.

    Returns
    -------
    list of list of dict
        Per restart, every complete trial: ``{"restart", "number", "vector", "loss"}``.
    """
    import optuna

    from tuning.engine import Budget, Job, prepare_restarts, restart_names, run_study
    from tuning.storage import open_storage, parse_storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage_path.parent.mkdir(parents=True, exist_ok=True)
    sspec = parse_storage(f"sqlite:///{storage_path}")
    storage = open_storage(sspec)
    name = study_name(spec, obj, label)
    start = obj.space.vector_of(spec.defaults, spec.default_registers)
    studies = prepare_restarts(storage, name, obj.space, [("default", start)], 1, restarts)
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    left = tuple(max(0, trials - len(s.get_trials(deepcopy=False, states=finished))) for s in studies)
    if any(left):
        job = Job(
            obj,
            obj.space,
            sspec,
            name,
            spec.sampler,
            spec.sampler_seed,
            spec.batch_size,
            restarts=restarts,
            trials=trials,
        )
        run_study(job, Budget(left), 1, progress, f"identify {label}")
    out = []
    for r, n in enumerate(restart_names(name, restarts)):
        study = optuna.load_study(study_name=n, storage=storage)
        done = [
            t
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.number < trials and t.value is not None and math.isfinite(t.value)
        ]
        out.append(
            sorted(
                (
                    {
                        "restart": r,
                        "number": t.number,
                        "vector": obj.space.vector(t.params).tolist(),
                        "loss": float(t.value),
                    }
                    for t in done
                ),
                key=lambda x: (x["loss"], x["number"]),
            )
        )
    return out


# ---- verdicts -------------------------------------------------------------------------------------
def verdict(knob: Knob, best: float, accepted: Sequence[float], edge: float = 0.05) -> dict[str, Any]:
    """Identified (interval), bounded on one side, or not identifiable, from the accepted values.

    ``accepted`` holds the slice points within the threshold and the ensemble's values; the
    interval is their span. It touches a bound when it reaches within ``edge`` (of the range,
    on the knob's scale) of it.
    """
    lo, hi = float(min(accepted)), float(max(accepted))
    at_lo, at_hi = knob.unit_of(lo) <= edge, knob.unit_of(hi) >= 1 - edge
    if at_lo and at_hi:
        kind, text = "not identifiable", f"any value in [{knob.lo:g}, {knob.hi:g}] fits"
    elif at_lo:
        kind, text = "upper bound", f"<= {hi:.3g}"
    elif at_hi:
        kind, text = "lower bound", f">= {lo:.3g}"
    else:
        kind, text = "identified", f"[{lo:.3g}, {hi:.3g}]"
    u = knob.unit_of(best)
    return {
        "knob": knob.name,
        "best": best,
        "interval": [lo, hi],
        "verdict": kind,
        "text": text,
        "best_at_bound": "low" if u <= 0.02 else "high" if u >= 0.98 else None,
    }


def register_verdict(name: str, values: Sequence[Any], accepted: set[int]) -> dict[str, Any]:
    """A register's accepted values (indices into ``values``): one (identified), several, or all."""
    acc = [str(values[i]) for i in sorted(accepted)]
    kind = (
        "identified"
        if len(accepted) == 1
        else "not identifiable"
        if len(accepted) == len(values)
        else "narrowed"
    )
    return {
        "register": name,
        "accepted": acc,
        "rejected": [str(v) for i, v in enumerate(values) if i not in accepted],
        "verdict": kind,
    }


# ---- the analysis of one search -------------------------------------------------------------------
def noise_seed_sets(spec: IdentifySpec) -> list[tuple[int, ...]]:
    """``noise_sets`` seed sets the size of the fit's, apart from every other seed of the study."""
    n = len(spec.seeds)
    return [tuple(NOISE_SEED_BASE + i * n + j for j in range(n)) for i in range(spec.noise_sets)]


def slice_points(space: ModelSpace, v: np.ndarray, n: int) -> list[tuple[str, float, np.ndarray]]:
    """One-coordinate moves from ``v``: each knob over ``n`` points of its range (and ``v``'s
    own value), each searched register through every value."""
    out = []
    for j, k in enumerate(space.knobs):
        for x in sorted(set(k.grid(n).tolist()) | {float(v[j])}):
            w = np.array(v, dtype=float)
            w[j] = x
            out.append((k.name, float(x), w))
    for j, r in enumerate(space.registers, start=len(space.knobs)):
        for i in range(len(r.values)):
            w = np.array(v, dtype=float)
            w[j] = i
            out.append((r.name, float(i), w))
    return out


def _verdicts(
    space: ModelSpace,
    best: np.ndarray,
    members: Sequence[np.ndarray],
    slices: Sequence[Mapping[str, Any]],
    threshold: float,
) -> dict[str, Any]:
    """Per knob and per register, from the ensemble ``members`` and the slice points below the
    threshold."""
    below = [s for s in slices if s["loss"] <= threshold]
    knobs = []
    for j, k in enumerate(space.knobs):
        acc = [float(m[j]) for m in members] + [s["value"] for s in below if s["name"] == k.name]
        knobs.append(verdict(k, float(best[j]), acc))
    regs = []
    for j, r in enumerate(space.registers, start=len(space.knobs)):
        acc = {int(m[j]) for m in members} | {int(s["value"]) for s in below if s["name"] == r.name}
        regs.append(register_verdict(r.name, r.values, acc))
    return {"knobs": knobs, "registers": regs}


def pooled_best(space: ModelSpace, runs: Sequence[Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """The best trial over every restart (``best``) and its point (``point``: knobs, registers)."""
    best = min((t for run in runs for t in run), key=lambda t: (t["loss"], t["restart"], t["number"]))
    return {"best": best, "point": _point_json(space, np.array(best["vector"]))}


def analyse(
    spec: IdentifySpec,
    obj: LossObjective,
    runs: Sequence[Sequence[Mapping[str, Any]]],
    delta_floor: float = 0.0,
) -> dict[str, Any]:
    """Best point, loss noise, threshold, ensemble, slices and verdicts of one search.

    The threshold is ``best + max(tolerance x best, noise_factor x sd, delta_floor)``: ``sd`` is
    the standard deviation of the best point's loss over :func:`noise_seed_sets`, and
    ``delta_floor`` the margin the power test found necessary for the truth to be accepted.
    The verdicts are given on the pooled ensemble (every restart's trials below the threshold,
    slices through every restart's best) and for each restart alone (its own trials and
    slices, its own best + the same margin); ``agree`` tells whether every restart reaches the
    same verdict.
    """
    pool = sorted((t for run in runs for t in run), key=lambda t: (t["loss"], t["restart"], t["number"]))
    best = pooled_best(obj.space, runs)["best"]
    bests = [run[0] for run in runs if run]
    vbest = np.array(best["vector"])
    sets = noise_seed_sets(spec)
    noise_losses = [loss_at(obj, [vbest], s)[0] for s in sets]
    sd = float(np.std(noise_losses, ddof=1))
    delta = max(spec.ensemble["tolerance"] * best["loss"], spec.ensemble["noise_factor"] * sd, delta_floor)
    threshold = best["loss"] + delta
    pts = [(r, name, x, w) for r, b in enumerate(bests)
           for name, x, w in slice_points(obj.space, np.array(b["vector"]), spec.slice_points)]
    losses = loss_at(obj, [w for *_, w in pts])
    slices = [{"restart": r, "name": name, "value": x, "loss": lo}
              for (r, name, x, _), lo in zip(pts, losses)]
    members = [np.array(t["vector"]) for t in pool if t["loss"] <= threshold]
    pooled = _verdicts(obj.space, vbest, members, slices, threshold)
    per_restart = []  # each restart as if it had run alone: its own best + the same delta
    for r, b in enumerate(bests):
        own = [np.array(t["vector"]) for t in runs[r] if t["loss"] <= b["loss"] + delta]
        per_restart.append(
            _verdicts(
                obj.space,
                np.array(b["vector"]),
                own,
                [s for s in slices if s["restart"] == r],
                b["loss"] + delta,
            )
        )
    agree = _agreement(pooled, per_restart)
    # the restarts that found the best basin (their best within the threshold): a restart
    # stuck in a worse basin judges another landscape, so agreement is also read among these
    basin = [r for r, b in enumerate(bests) if b["loss"] <= threshold]
    agree_basin = _agreement(pooled, [per_restart[r] for r in basin])
    return {
        "best": best,
        "restart_bests": bests,
        "point": _point_json(obj.space, vbest),
        "noise_losses": noise_losses,
        "noise_sd": sd,
        "delta": delta,
        "delta_floor": delta_floor,
        "threshold": threshold,
        "ensemble_size": len(members),
        "ensemble_restarts": sorted({t["restart"] for t in pool if t["loss"] <= threshold}),
        "slices": slices,
        "verdicts": pooled,
        "per_restart": per_restart,
        "agree": agree,
        "basin_restarts": basin,
        "agree_basin": agree_basin,
    }


def _agreement(pooled: Mapping[str, Any], per_restart: Sequence[Mapping[str, Any]]) -> dict[str, bool]:
    """Knob or register -> whether every one of ``per_restart`` reaches the same verdict (the
    same kind for a knob, the same accepted values for a register)."""
    agree = {v["knob"]: len({p["knobs"][j]["verdict"] for p in per_restart}) == 1
             for j, v in enumerate(pooled["knobs"])}
    agree.update({v["register"]: len({tuple(p["registers"][j]["accepted"]) for p in per_restart}) == 1
                  for j, v in enumerate(pooled["registers"])})
    return agree


def _point_json(space: ModelSpace, v: np.ndarray) -> dict[str, Any]:
    knobs, regs = space.point(v)
    return {"knobs": knobs, "registers": regs}


def point_of(space: ModelSpace, p: Mapping[str, Any]) -> tuple[dict[str, float], dict[str, Any]]:
    """A ``{"knobs", "registers"}`` mapping of :func:`analyse` back as (knobs, registers)."""
    return dict(p["knobs"]), dict(p["registers"])


# ---- folds ----------------------------------------------------------------------------------------
def folds(
    spec: IdentifySpec, ev: Evaluator, target: View, cells: Cells, storage: Path, label: str, progress: bool
) -> list[dict[str, Any]]:
    """Leave-one-controller-out (every controller that the paper shows running somewhere; C2's
    cells, which must fail, stay in every fit) and leave-one-trajectory-out folds. Each fold is
    one search with the main fit's per-restart budget; its best point predicts the held-out
    cells on the report seeds, against the fold's trivial predictor."""
    plan: list[tuple[str, Cells, Cells, View]] = []
    if spec.loco:
        for c in spec.controllers:
            held = tuple(x for x in cells if x[0] == c)
            if not held or all(target[x]["failed"] for x in held):
                continue
            fit = tuple(x for x in cells if x[0] != c)
            plan.append((f"without {c}", fit, held, trivial_loco(target, held, fit)))
    if spec.loto:
        for t in sorted({int(col[0]) for _, col in cells}):
            held = tuple(x for x in cells if int(x[1][0]) == t)
            fit = tuple(x for x in cells if int(x[1][0]) != t)
            if held and fit:
                trajs = sorted({int(col[0]) for _, col in fit})
                plan.append((f"without trajectory {t}", fit, held, trivial_loto(target, held, trajs)))
    out = []
    full = ModelSpace(spec.knobs, spec.registers)
    for i, (name, fit, held, trivial) in enumerate(plan):
        obj = objective_for(spec, ev, target, fit)
        runs = search(spec, obj, storage, f"{label}-fold{i}", 1, spec.cv_trials, progress)
        best = runs[0][0]
        knobs, regs = obj.space.point(np.array(best["vector"]))
        held_obj = LossObjective(ev, full, target, held, spec.check_seeds, spec.loss, spec.controllers)
        view = ev.batch_views([(knobs, regs)], held, spec.check_seeds)[0]
        terms = held_obj.terms(view)
        out.append(
            {
                "fold": name,
                "fit_cells": [list(x) for x in fit],
                "heldout_cells": [list(x) for x in held],
                "trials": len(runs[0]),
                "best_loss": best["loss"],
                "point": {"knobs": knobs, "registers": regs},
                "searched_registers": [r.name for r in obj.space.registers],
                "heldout": {"fitted": loss_of(terms), "trivial": loss_of(held_obj.terms(trivial))},
                "n_terms": len(terms),
                "view": _plain(view),
            }
        )
    return out


def fold_spread(
    spec: IdentifySpec, main: Mapping[str, Any], fold_rows: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """Per knob: the folds' fitted values, their range, and whether they leave the main fit's
    accepted interval (the folds disagree beyond it: a sign of a misspecified model)."""
    out = []
    for v, k in zip(main["verdicts"]["knobs"], spec.knobs):
        vals = [f["point"]["knobs"][k.name] for f in fold_rows]
        lo, hi = v["interval"]
        outside = [f["fold"] for f, x in zip(fold_rows, vals) if not lo - 1e-12 <= x <= hi + 1e-12]
        out.append(
            {
                "knob": k.name,
                "values": vals,
                "min": min(vals) if vals else None,
                "max": max(vals) if vals else None,
                "interval": [lo, hi],
                "outside": outside,
            }
        )
    return out


# ---- views and the scorecard ----------------------------------------------------------------------
def _plain(view: View) -> list[dict[str, Any]]:
    return [{"controller": c, "column": col, **row} for (c, col), row in sorted(view.items())]


def _scorecards(target: View, views: Mapping[str, View]) -> dict[str, Any]:
    """The findings scorecard (without the transient finding) on the target and every row."""
    th = load_repro_config().scorecard
    ref = {f.key: v.status for f, v in scorecard(target, {}, th) if f.key != "transients"}
    judged = [k for k, v in ref.items() if v != "n/a"]  # the paper's tables can decide these
    out: dict[str, Any] = {"target": ref, "rows": {}}
    for name, view in views.items():
        st = {f.key: v.status for f, v in scorecard(view, {}, th) if f.key != "transients"}
        out["rows"][name] = {"status": st, "agree": sum(st[k] == ref[k] for k in judged), "of": len(judged)}
    return out
