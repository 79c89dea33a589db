"""The whole identification in order: cells, the joint search, the power test, the analysis,
the validation rows and the folds (the call order of :mod:`tuning.experiments.identify.fit`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from capri_gym.reproduce.summary import COLUMNS
from tuning.experiments.identify.convergence import budget_record
from tuning.experiments.identify.fit import (
    _plain,
    _scorecards,
    analyse,
    fold_spread,
    folds,
    objective_for,
    point_of,
    pooled_best,
    search,
    table_cells,
)
from tuning.experiments.identify.power import power_test
from tuning.experiments.identify.study import Evaluator, IdentifySpec, loss_of, target_view

__all__ = ["identify"]


def identify(spec: IdentifySpec, out: Path, progress: bool = True) -> dict[str, Any]:
    """Run the whole identification; every number of the report, as plain data."""
    t0 = time.perf_counter()
    ev = Evaluator(spec, out / ".cache")
    target = target_view(spec, ev)
    cells, dropped = table_cells(spec, target)
    obj = objective_for(spec, ev, target, cells)
    storage = out / "study.db"
    runs = search(spec, obj, storage, "joint", spec.restarts, spec.trials, progress)
    first = pooled_best(obj.space, runs)
    power = power_test(spec, ev, cells, first, storage, progress) if spec.power else None
    main = analyse(spec, obj, runs, delta_floor=power["delta"] if power else 0.0)
    knobs, regs = point_of(obj.space, main["point"])
    all_cells = tuple((c, col) for c in spec.controllers for col in COLUMNS if (c, col) in target)
    views = {
        name: ev.view({}, spec.default_registers, COLUMNS, spec.check_seeds, base=ov)
        for name, ov in spec.rows.items()
    }
    views["fitted"] = ev.batch_views([(knobs, regs)], all_cells, spec.check_seeds)[0]
    terms = {name: obj.terms(view) for name, view in views.items()}
    rows = {name: {"loss": loss_of(t), "n_terms": len(t)} for name, t in terms.items()}
    fold_rows = folds(spec, ev, target, cells, storage, "joint", progress)
    return {
        "cells": [list(x) for x in cells],
        "dropped": dropped,
        "target": spec.target,
        "trials": [t for run in runs for t in run],
        "budget": budget_record(out, spec),
        "space": {
            "knobs": [k.name for k in obj.space.knobs],
            "registers": [r.name for r in obj.space.registers],
        },
        "fit": main,
        "power": power,
        "rows": rows,
        "scorecard": _scorecards(target, views),
        "folds": fold_rows,
        "fold_spread": fold_spread(spec, main, fold_rows),
        "views": {r: _plain(v) for r, v in views.items()},
        "target_view": _plain(target),
        "evaluations": ev.computed,
        "wall_s": time.perf_counter() - t0,
    }
