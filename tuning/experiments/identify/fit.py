"""The identification: the Optuna fit, the near-optimal ensemble, loss slices, knob verdicts,
the register enumeration, validation rows and leave-one-trajectory-out folds.

Call order (:func:`identify`): fit on the fit trajectory (Optuna, SQLite, resumable) ->
loss noise at the best point (a second set of seeds) -> ensemble (trials within
``max(tolerance x best, noise_factor x noise)`` of the best loss) -> 1-D slices of the loss
through the best point -> a verdict per knob -> every combination of the registers that touch
the fit trajectory evaluated once at the best point (the others: once per value on the
held-out cells) -> validation rows (ideal, default, fitted, trivial) on the held-out cells,
with the ensemble's spread -> the findings scorecard -> the other folds (fit on trajectory 2,
then 3; the held-out cells are the other trajectories').
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.reproduce.config import load_repro_config
from capri_gym.reproduce.findings import scorecard
from capri_gym.reproduce.summary import COLUMNS
from tuning.experiments.identify.study import (
    Evaluator,
    IdentifySpec,
    View,
    _digest,
    cell_terms,
    columns_of,
    loss_of,
    target_view,
)

__all__ = ["identify", "fit", "trivial_view", "verdict"]


# ---- the fit ------------------------------------------------------------------------------------
def fit(
    spec: IdentifySpec,
    ev: Evaluator,
    target: View,
    traj: int,
    trials: int,
    storage: Path,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Optuna over the continuous knobs on the columns of ``traj`` (registers at their defaults).

    The study lives in ``storage`` (SQLite) under a name hashed from everything that defines
    the loss: a rerun resumes it and runs only the missing trials. The default point is the
    first trial.

    Returns
    -------
    list of dict
        Every complete trial: ``{"number", "values": {knob: value}, "loss"}``.
    """
    import optuna
    from tqdm.auto import tqdm

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    cols = columns_of(traj)
    name = (
        "identify-"
        + _digest(
            {
                "knobs": [k.__dict__ for k in spec.knobs],
                "base": spec.base,
                "seeds": spec.seeds,
                "loss": spec.loss,
                "cols": cols,
                "controllers": spec.controllers,
                "target": spec.target,
                "sim": spec.sim,
                "sampler": spec.sampler,
                "seed": spec.sampler_seed,
            }
        )[:16]
    )
    storage.parent.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{storage}"
    sampler = (
        optuna.samplers.TPESampler(seed=spec.sampler_seed, multivariate=True, n_startup_trials=16)
        if spec.sampler == "tpe"
        else optuna.samplers.RandomSampler(seed=spec.sampler_seed)
    )
    study = optuna.create_study(
        study_name=name, storage=url, direction="minimize", sampler=sampler, load_if_exists=True
    )
    dists = {
        k.name: optuna.distributions.FloatDistribution(k.lo, k.hi, log=k.log, step=k.step) for k in spec.knobs
    }
    done = [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]
    if not done:
        study.enqueue_trial(spec.defaults)
    regs = spec.default_registers
    left = max(0, trials - len(done))
    bar = tqdm(total=left, desc=f"identify fit traj {traj}", disable=not progress or not left, unit="trial")
    for _ in range(left):
        trial = study.ask(dists)
        sim = ev.view(trial.params, regs, cols)
        study.tell(trial, loss_of(cell_terms(sim, target, cols, spec.loss, spec.controllers)))
        bar.update(1)
    bar.close()
    out = []
    for t in study.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None and math.isfinite(t.value):
            out.append(
                {
                    "number": t.number,
                    "values": {k.name: float(t.params[k.name]) for k in spec.knobs},
                    "loss": float(t.value),
                }
            )
    return sorted(out, key=lambda r: (r["loss"], r["number"]))


def trivial_view(target: View, traj: int) -> View:
    """The trivial predictor: every cell = the controller's own cell ``traj/traj`` of the target."""
    out: View = {}
    for c, col in target:
        own = target.get((c, f"{traj}/{traj}"))
        if own is not None:
            out[(c, col)] = dict(own)
    return out


# ---- verdicts ------------------------------------------------------------------------------------
def verdict(knob: Any, best: float, accepted: Sequence[float], edge: float = 0.05) -> dict[str, Any]:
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


# ---- the study ------------------------------------------------------------------------------------
def identify(spec: IdentifySpec, out: Path, progress: bool = True) -> dict[str, Any]:
    """Run the whole identification; every number of the report, as plain data."""
    t0 = time.perf_counter()
    ev = Evaluator(spec, out / ".cache")
    target = target_view(spec, ev)
    traj = spec.fit_trajectory
    fcols = columns_of(traj)
    hcols = [c for t in spec.validate for c in columns_of(t)]
    trials = fit(spec, ev, target, traj, spec.trials, out / "study.db", progress)
    best = trials[0]
    regs0 = spec.default_registers

    def terms(view: View, cols: Sequence[str]) -> list[dict[str, Any]]:
        return cell_terms(view, target, cols, spec.loss, spec.controllers)

    # loss noise: the best point on a second set of seeds
    check = loss_of(terms(ev.view(best["values"], regs0, fcols, spec.check_seeds), fcols))
    noise = abs(check - best["loss"])
    delta = max(spec.ensemble["tolerance"] * best["loss"], spec.ensemble["noise_factor"] * noise)
    threshold = best["loss"] + delta
    near = [t for t in trials if t["loss"] <= threshold]
    # slices and verdicts
    slices, verdicts = {}, []
    for k in spec.knobs:
        grid = sorted(set(k.grid(spec.slice_points).tolist()) | {best["values"][k.name]})
        losses = [
            loss_of(terms(ev.view(dict(best["values"], **{k.name: float(v)}), regs0, fcols), fcols))
            for v in grid
        ]
        slices[k.name] = {"values": grid, "loss": losses}
        acc = [v for v, lo in zip(grid, losses) if lo <= threshold] + [t["values"][k.name] for t in near]
        verdicts.append(verdict(k, best["values"][k.name], acc))
    registers = _registers(spec, ev, target, best["values"], threshold, fcols, hcols)
    # validation rows on the held-out cells (and on the fit cells)
    views = {name: ev.view({}, regs0, COLUMNS, base=ov) for name, ov in spec.rows.items()}
    views["fitted"] = ev.view(best["values"], regs0, COLUMNS)
    views["trivial"] = trivial_view(target, traj)
    ens = _spread(near, int(spec.ensemble["max_points"]))
    ens_views = [ev.view(t["values"], regs0, [*fcols, *hcols]) for t in ens]
    validation = _validation(spec, target, views, ens_views, fcols, hcols)
    cards = _scorecards(target, views)
    folds = _folds(spec, ev, target, out, progress)
    return {
        "fit_trajectory": traj,
        "fit_columns": list(fcols),
        "heldout_columns": hcols,
        "target": spec.target,
        "trials": trials,
        "best": best,
        "check_loss": check,
        "noise": noise,
        "threshold": threshold,
        "delta": delta,
        "ensemble": near,
        "ensemble_evaluated": len(ens),
        "slices": slices,
        "verdicts": verdicts,
        "registers": registers,
        "validation": validation,
        "scorecard": cards,
        "folds": folds,
        "views": {r: _plain(v) for r, v in views.items()},
        "target_view": _plain(target),
        "evaluations": ev.computed,
        "wall_s": time.perf_counter() - t0,
    }


def _spread(near: Sequence[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """Up to ``n`` members of the ensemble evenly spaced in loss rank (the best included), so
    that the held-out spread is not that of the sampler's densest cluster only."""
    if len(near) <= n:
        return list(near)
    idx = sorted({int(round(i)) for i in np.linspace(0, len(near) - 1, n)})
    return [near[i] for i in idx]


def _plain(view: View) -> list[dict[str, Any]]:
    return [{"controller": c, "column": col, **row} for (c, col), row in sorted(view.items())]


def _validation(
    spec: IdentifySpec,
    target: View,
    views: Mapping[str, View],
    ens: Sequence[View],
    fcols: Sequence[str],
    hcols: Sequence[str],
) -> dict[str, Any]:
    """Per model row: loss on the fit cells, on the held-out cells (and per trajectory), the
    held-out cells themselves, and the ensemble's range per held-out cell."""
    out: dict[str, Any] = {"rows": {}, "cells": []}
    for name, view in views.items():
        ht = cell_terms(view, target, hcols, spec.loss, spec.controllers)
        row = {
            "fit": loss_of(cell_terms(view, target, fcols, spec.loss, spec.controllers)),
            "heldout": loss_of(ht),
            "n_terms": len(ht),
        }
        for t in sorted({int(c[0]) for c in hcols}):
            row[f"traj{t}"] = loss_of([x for x in ht if x["column"].startswith(f"{t}/")])
        out["rows"][name] = row
    out["ensemble_heldout"] = [
        loss_of(cell_terms(v, target, hcols, spec.loss, spec.controllers)) for v in ens
    ]
    for c in spec.controllers:
        for col in [*fcols, *hcols]:
            t = target.get((c, col))
            if t is None:
                continue
            cell = {
                "controller": c,
                "column": col,
                "fit": col in fcols,
                "paper_failed": t["failed"],
                "paper_err1": t.get("err1"),
                "paper_err2": t.get("err2"),
            }
            for name, view in views.items():
                s = view.get((c, col)) or {}
                cell[f"{name}_failed"] = s.get("failed")
                cell[f"{name}_err1"], cell[f"{name}_err2"] = s.get("err1"), s.get("err2")
            e2 = [v[(c, col)]["err2"] for v in ens if (c, col) in v and v[(c, col)]["err2"] is not None]
            cell["ensemble_err2_lo"] = min(e2) if e2 else None
            cell["ensemble_err2_hi"] = max(e2) if e2 else None
            cell["ensemble_failed"] = sum(1 for v in ens if (c, col) in v and v[(c, col)]["failed"])
            out["cells"].append(cell)
    return out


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


def _registers(
    spec: IdentifySpec,
    ev: Evaluator,
    target: View,
    best: Mapping[str, float],
    threshold: float,
    fcols: Sequence[str],
    hcols: Sequence[str],
) -> dict[str, Any]:
    """Every combination of the registers that touch the fit cells at the best point (one
    evaluation each); each register's values on the held-out cells (one flip from the defaults)."""
    fitregs = [r for r in spec.registers if any(ev.touches(r, int(c[0])) for c in fcols)]
    other = [r for r in spec.registers if r not in fitregs]
    regs0 = spec.default_registers

    def terms(regs: Mapping[str, Any], cols: Sequence[str]) -> list[dict[str, Any]]:
        return cell_terms(ev.view(best, regs, cols), target, cols, spec.loss, spec.controllers)

    combos = []
    for vals in itertools.product(*[r.values for r in fitregs]):
        regs = dict(regs0, **{r.name: v for r, v in zip(fitregs, vals)})
        combos.append(
            {"registers": {r.name: v for r, v in zip(fitregs, vals)}, "loss": loss_of(terms(regs, fcols))}
        )
    base_terms = terms(regs0, fcols)
    best_combo = (
        min(combos, key=lambda c: c["loss"]) if combos else {"registers": {}, "loss": loss_of(base_terms)}
    )
    choices = []
    for r in spec.registers:
        for v in r.values:
            regs = dict(regs0, **{r.name: v})
            on_fit = r in fitregs
            fl = (
                min((c["loss"] for c in combos if c["registers"][r.name] == v), default=float("nan"))
                if on_fit
                else float("nan")
            )
            ht = terms(regs, hcols)
            ft = terms(regs, fcols) if on_fit else []
            decide = _deciding(base_terms, ft) if on_fit and v != r.values[0] else []
            fails = [
                f"{t['controller'].upper()} {t['column']}"
                for t in ft
                if t["metric"] == "err2" and t["sim"] is None
            ]
            choices.append(
                {
                    "register": r.name,
                    "field": r.field,
                    "value": v,
                    "default": v == r.values[0],
                    "on_fit": on_fit,
                    "best_fit_loss": fl,
                    "flip_fit_loss": loss_of(ft) if ft else None,
                    "heldout_loss": loss_of(ht),
                    "fails_on_fit": fails,
                    "deciding": decide,
                    "rejected": bool(on_fit and fl > threshold),
                }
            )
    return {
        "combos": combos,
        "best_combo": best_combo,
        "choices": choices,
        "fit_registers": [r.name for r in fitregs],
        "heldout_registers": [r.name for r in other],
    }


def _deciding(base: Sequence[Mapping[str, Any]], flip: Sequence[Mapping[str, Any]], n: int = 3) -> list[str]:
    """The cells whose weighted squared term changes most between the defaults and a flip."""
    b = {(t["controller"], t["column"], t["metric"]): t for t in base}
    d = []
    for t in flip:
        k = (t["controller"], t["column"], t["metric"])
        if k in b:
            d.append((t["w"] * (t["r"] ** 2 - b[k]["r"] ** 2), t, b[k]))
    d.sort(key=lambda x: -abs(x[0]))
    return [
        f"{t['controller'].upper()} {t['column']} {t['metric']}: {_v(bb['sim'])} -> {_v(t['sim'])} "
        f"(paper {_v(t['target'])})"
        for _, t, bb in d[:n]
        if abs(_) > 1e-9
    ]


def _v(x: Any) -> str:
    return "x" if x is None else f"{x:.3g}"


def _folds(
    spec: IdentifySpec, ev: Evaluator, target: View, out: Path, progress: bool
) -> list[dict[str, Any]]:
    """Leave-one-trajectory-out: fit on each other trajectory, predict the rest."""
    folds = []
    if spec.cv_trials <= 0:
        return folds
    regs0 = spec.default_registers
    for traj in (t for t in (1, 2, 3) if t != spec.fit_trajectory):
        fcols = columns_of(traj)
        hcols = [c for t in (1, 2, 3) if t != traj for c in columns_of(t)]
        trials = fit(spec, ev, target, traj, spec.cv_trials, out / "study.db", progress)
        best = trials[0]
        rows = {name: ev.view({}, regs0, hcols, base=ov) for name, ov in spec.rows.items()}
        rows["fitted"] = ev.view(best["values"], regs0, hcols)
        rows["trivial"] = trivial_view(target, traj)
        losses = {
            name: loss_of(cell_terms(v, target, hcols, spec.loss, spec.controllers))
            for name, v in rows.items()
        }
        folds.append(
            {
                "fit_trajectory": traj,
                "fit_columns": list(fcols),
                "heldout_columns": hcols,
                "trials": len(trials),
                "best": best,
                "heldout": losses,
            }
        )
    return folds
