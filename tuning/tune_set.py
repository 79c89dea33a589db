"""A transfer study: one controller tuned on a set of scenarios, evaluated on held-out ones.

:func:`tune_set` is :func:`tuning.tune.tune` for a :class:`tuning.config.TuneConfig` with
``extended`` settings: several training trajectories (``train``, with ``family:`` members),
plant draws (``robust``), several objectives (``objectives``) or constraints. The run
directory is ``<out>/<controller>/<train label>/<run id>/`` with the files of a plain run
(``config.json``, ``command.txt``, ``provenance.json``, the study, ``trials.csv``,
``best.json``, ``transfer.json``) and, for a multi-objective study, ``pareto.csv``,
``pareto.png`` (trials with a failed lane left out, axes with units) and ``front.json`` (every
front point on the training and test columns, held-out seeds); ``tune --pick knee|N`` writes a
front point as a gains file (:func:`pick_front_point`).

``best.json`` rule. Single objective: the best trial (with constraints: the best feasible
trial, else the least infeasible). Several objectives: among the feasible Pareto-front
trials, those no worse than the paper's gains on every objective but the first; of these
the one lowest on the first objective; if there is none, the knee point: the front trial
with the smallest largest ratio to the paper's value over the objectives.

``transfer.json``: every gain set (``tuned``, the paper's ``paper:1``, a paper trajectory's
own ``paper`` column) on the training columns and the test columns, on noise seeds the study
never saw, with ``columns = {"train": [...], "test": [...]}`` and the generalisation gap
(objective on a column / mean objective over the training columns) per gain set.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from capri_gym.controllers import Controller
from capri_gym.provenance import provenance, to_jsonable, write_json
from capri_gym.trajectories import paper_trajectory
from capri_gym.trajectories.families import parse_family_spec
from tuning import report
from tuning.config import TuneConfig
from tuning.engine import prepare_restarts
from tuning.evaluator import Setting
from tuning.objective import Objective
from tuning.restarts import plot_restarts, restart_bests, restart_spread
from tuning.space import SearchSpace
from tuning.storage import exclusive, run_lock
from tuning.trainset import (
    RobustConfig,
    SetObjective,
    TrainItem,
    build_cells,
    parse_constraint,
    parse_objectives,
    resolve_train,
    train_label,
)
from tuning.transfer import CELL_KEYS, traj_label
from tuning.tune import (
    RunResult,
    best_tail,
    check_run_storage,
    make_job,
    make_setting,
    needs_lock,
    open_run_storage,
    paper_gains,
    resolve_traj,
    run_budget,
    stage1_gains,
    storage_for,
    write_command,
)

__all__ = ["tune_set", "build_objective", "select_best", "pareto_front", "pick_front_point",
           "OBJECTIVE_UNITS"]

OBJECTIVE_UNITS = {"tracking": "err2, 1e-4 rad^2 s", "effort": "Ic1 + Ic2 RMS, A",
                   "chattering": "chattering1 + chattering2, A per sample",
                   "saturation": "max saturated share, -", "cost": "weighted objective"}
"""Axis labels of the objectives (:data:`tuning.trainset.OBJECTIVES`)."""


def build_objective(base: Setting, items: Sequence[TrainItem], cfg: TuneConfig,
                    paper: np.ndarray) -> SetObjective:
    """The :class:`SetObjective` of ``cfg`` on ``items``, normalised by the ``paper`` gains."""
    robust = RobustConfig.from_mapping(cfg.robust_config)
    plants = robust.plants(base.scenario.plant) if cfg.robust else None
    metrics = parse_objectives(cfg.objectives) if cfg.objectives else ("cost",)
    constraints = tuple(parse_constraint(c) for c in cfg.constraints)
    objective = SetObjective(tuple(build_cells(base, items, plants)), cfg.seed_list, cfg.T, cfg.objective,
                             metrics, robust.aggregation, robust.alpha, cfg.train_aggregation,
                             cfg.train_alpha, constraints=constraints)
    return objective.with_normaliser(paper)


def _values(t: optuna.trial.FrozenTrial) -> list[float]:
    return list(t.values)


def _feasible(t: optuna.trial.FrozenTrial) -> bool:
    return all(c <= 0 for c in (t.user_attrs.get("criteria") or {}).get("constraints", []))


def pareto_front(trials: Sequence[optuna.trial.FrozenTrial]) -> list[optuna.trial.FrozenTrial]:
    """The non-dominated trials (all objectives minimised), in trial order."""
    v = np.array([_values(t) for t in trials]).reshape(len(trials), -1)
    keep = []
    for i in range(len(trials)):
        dominated = np.any(np.all(v <= v[i], axis=1) & np.any(v < v[i], axis=1))
        if not dominated:
            keep.append(trials[i])
    return keep


def select_best(done: Sequence[optuna.trial.FrozenTrial],
                paper_values: Sequence[float]) -> tuple[optuna.trial.FrozenTrial, str]:
    """Of completed trials, the one ``best.json`` reports and the rule that chose it (module
    docstring)."""
    feasible = [t for t in done if _feasible(t)]
    if len(done[0].values) == 1:
        if feasible:
            return min(feasible, key=lambda t: t.value), "lowest objective among feasible trials"
        return (min(done, key=lambda t: sum(max(0.0, c) for c in t.user_attrs["criteria"]["constraints"])),
                "no feasible trial: the least constraint violation")
    front = pareto_front(feasible or done)
    p = np.asarray(paper_values, dtype=float)
    ok = [t for t in front if np.all(np.asarray(_values(t))[1:] <= p[1:])]
    if ok:
        return (min(ok, key=lambda t: t.values[0]),
                "lowest first objective among Pareto trials no worse than the paper's gains on the others")
    ratio = [float(np.max(np.asarray(_values(t)) / p)) for t in front]
    return front[int(np.argmin(ratio))], "knee: smallest largest ratio to the paper's values (none dominates)"


def _evaluate(objective: SetObjective, sets: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    labels = list(sets)
    res = objective(np.array([sets[k] for k in labels]))
    costs = np.atleast_1d(res.costs) if not objective.multi else res.costs
    out = {}
    for k, c, cr in zip(labels, costs, res.criteria):
        value = float(np.ravel(c)[0])
        out[k] = {"objective": value, "objectives": cr["objectives"], "criteria": cr}
    return out


def _paper_sets(ctrl: Controller, item: TrainItem, paper_label: str,
                paper: np.ndarray) -> dict[str, np.ndarray]:
    sets = {paper_label: paper}
    column = paper_trajectory(item.traj)
    if column is not None and not np.array_equal(ctrl.spec.paper_values(column), paper):
        sets["paper"] = ctrl.spec.paper_values(column)
    return sets


def transfer_columns(setting: Setting, cfg: TuneConfig, columns: Mapping[str, Sequence[TrainItem]],
                     gain_sets: Mapping[str, np.ndarray], paper_label: str, paper: np.ndarray,
                     seeds: Sequence[int]) -> dict[str, Any]:
    """{"matrix": {column: {gain set: cell}}, "columns": {role: [labels]}, "gap": ...} on ``seeds``."""
    ctrl = setting.controller
    matrix: dict[str, dict[str, Any]] = {}
    for items in columns.values():
        for item in items:
            sets = {**gain_sets, **_paper_sets(ctrl, item, paper_label, paper)}
            labels = list(sets)
            objective = Objective(setting.with_traj(item.traj).evaluate, tuple(seeds), cfg.T, cfg.objective)
            res = objective(np.array([sets[k] for k in labels]))
            cells = {}
            for label, cost, crit in zip(labels, res.costs, res.criteria):
                cell: dict[str, Any] = {"objective": float(cost), **{k: crit[k] for k in CELL_KEYS[1:]}}
                cell["n_lanes"] = len(seeds)
                cell["gains"] = ctrl.spec.as_dict(sets[label])
                cells[label] = cell
            matrix[item.label] = cells
    train = [i.label for i in columns["train"]]
    gap = {}
    for label in gain_sets:
        base = np.mean([matrix[c][label]["objective"] for c in train])
        gap[label] = {c: matrix[c][label]["objective"] / base for items in columns.values() for c in
                      (i.label for i in items)}
    return {"matrix": matrix, "columns": {k: [i.label for i in v] for k, v in columns.items()},
            "generalisation_gap": gap}


def _test_items(cfg: TuneConfig, train: Sequence[TrainItem]) -> list[TrainItem]:
    """The held-out columns: ``cfg.test`` (default the transfer trajectories) that are not
    training columns; a ``family:NAME`` item draws ``cfg.members`` members of the test family
    seed (default ``family_seed + 1``: members no study trained on). Raises ``ValueError`` for
    an unknown item, before any study runs."""
    specs = cfg.test or cfg.transfer_trajectories
    labels = {i.label for i in train}
    seed = cfg.family_seed + 1 if cfg.test_family_seed is None else cfg.test_family_seed
    out = []
    for spec in specs:
        if parse_family_spec(spec) is not None:
            out += [i for i in resolve_train((spec,), cfg.members, seed, cfg.T) if i.label not in labels]
            continue
        t = resolve_traj(spec)
        if traj_label(t) not in labels:
            out.append(TrainItem(traj_label(t), t))
    return out


def write_pareto(done: Sequence[optuna.trial.FrozenTrial], space: SearchSpace, names: Sequence[str],
                 paper: Sequence[float], best: optuna.trial.FrozenTrial, run_dir: Path, title: str,
                 plots: bool) -> list[dict]:
    """``pareto.csv`` (the front of the completed trials ``done``) and ``pareto.png`` (every
    trial, the front, paper, best)."""
    front = pareto_front([t for t in done if _feasible(t)] or done)
    rows = [{"number": t.number, **dict(zip(names, t.values)), "feasible": _feasible(t),
             **{f"gain_{k}": v for k, v in t.params.items()}} for t in front]
    path = run_dir / "pareto.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["number"])
        w.writeheader()
        w.writerows(rows)
    if plots:
        _plot_pareto(done, front, names, paper, best, run_dir / "pareto.png", title)
    return rows


def pick_front_point(run_dir: Path, which: str) -> Path:
    """Write a Pareto-front point of a multi-objective run as a gains file (best.json's form):
    ``which`` is ``knee`` (the front point with the smallest largest ratio to the paper's
    values over the objectives) or ``N`` (row N of ``pareto.csv``, from 0).

    Returns
    -------
    Path
        ``<run_dir>/pick-<which>.json`` (``--gains FILE`` of simulate, transfer, rl).

    Raises
    ------
    ValueError
        Not a multi-objective run, or a row outside the front.
    """
    best = json.loads((Path(run_dir) / "best.json").read_text())
    front = best.get("pareto")
    if not front:
        raise ValueError(f"--pick {which}: {run_dir} is not a multi-objective run (no Pareto front in "
                         "best.json); allowed: a run of --objectives A,B")
    names = list(best["study_objective"]["metrics"])
    paper = np.array([best["paper_objectives"][n] for n in names], dtype=float)
    if which == "knee":
        ratios = [float(np.max(np.array([r[n] for n in names]) / paper)) for r in front]
        index = int(np.argmin(ratios))
        rule = "knee: the front point with the smallest largest ratio to the paper's values"
    else:
        try:
            index = int(which)
        except ValueError:
            raise ValueError(f"--pick {which!r}: allowed: knee or a row of pareto.csv, "
                             f"0-{len(front) - 1}") from None
        if not 0 <= index < len(front):
            raise ValueError(f"--pick {which}: the front has rows 0-{len(front) - 1}")
        rule = f"row {index} of pareto.csv"
    row = front[index]
    gains = {k.removeprefix("gain_"): v for k, v in row.items() if k.startswith("gain_")}
    out = {"controller": best["controller"], "gain_scale": best.get("gain_scale"), "gains": gains,
           "objectives": {n: row[n] for n in names}, "paper_objectives": dict(zip(names, paper.tolist())),
           "paper_label": best["paper_label"], "rule": rule, "front_row": index, "trial": row["number"],
           "feasible": row.get("feasible"), "run_id": best["run_id"], "trajectory": best["trajectory"],
           "provenance": provenance(run_id=best["run_id"], picked=which)}
    path = Path(run_dir) / f"pick-{which}.json"
    report.atomic_write_text(path, json.dumps(to_jsonable(out), indent=2) + "\n")
    return path


def _plot_pareto(done: Sequence[Any], front: Sequence[Any], names: Sequence[str], paper: Sequence[float],
                 best: Any, path: Path, title: str) -> None:
    plt = report.pyplot()
    pairs = [(0, j) for j in range(1, len(names))]
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.5 * len(pairs), 4.2), squeeze=False)
    cost = [((t.user_attrs.get("criteria") or {}).get("per_trajectory", {}).get("cost") or {}) for t in done]
    score = [np.mean(list(c.values())) if c else np.inf for c in cost]
    single = done[int(np.argmin(score))] if done else None
    ran = [t for t in done if not (t.user_attrs.get("criteria") or {}).get("n_failed")]
    for ax, (i, j) in zip(axes[0], pairs):
        v = np.array([t.values for t in ran]).reshape(len(ran), -1)
        f = np.array([t.values for t in front])
        ax.scatter(v[:, j], v[:, i], s=6, alpha=0.3, color="0.5",
                   label=f"trial ({len(done) - len(ran)} with a failed lane left out)")
        order = np.argsort(f[:, j])
        ax.plot(f[order, j], f[order, i], "o-", ms=3, color="C0", label="Pareto front")
        ax.scatter([paper[j]], [paper[i]], marker="*", s=160, color="C3", zorder=5, label="paper gains")
        ax.scatter([best.values[j]], [best.values[i]], marker="D", s=60, color="C2", zorder=6,
                   label="best.json")
        if single is not None:
            ax.scatter([single.values[j]], [single.values[i]], marker="s", s=50, facecolor="none",
                       edgecolor="k", zorder=6, label="lowest weighted objective")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"{names[j]} ({OBJECTIVE_UNITS.get(names[j], '-')})")
        ax.set_ylabel(f"{names[i]} ({OBJECTIVE_UNITS.get(names[i], '-')})")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tune_set(controller: str, traj: Any, cfg: TuneConfig, out: Path, command: Sequence[str] = ("tune",),
             resume: bool = False, log: Any = print, more: int | None = None) -> RunResult:
    """Tune ``controller`` on ``cfg.train`` (default ``[traj]``) and write the run directory.

    Returns
    -------
    tuning.tune.RunResult
        ``transfer`` holds the matrix (train and test columns, held-out seeds).
    """
    specs = tuple(cfg.train) or (traj,)
    items = resolve_train(specs, cfg.members, cfg.family_seed, cfg.T)
    base = make_setting(controller, items[0].traj, cfg)
    ctrl = base.controller
    cfg = cfg.for_controller(ctrl.name)
    space = SearchSpace.from_spec(ctrl.spec, cfg.bounds.get(ctrl.name))
    single = len(items) == 1 and isinstance(items[0].traj, int)
    paper_label, paper = (paper_gains(ctrl, items[0].traj) if single
                          else ("paper:1", ctrl.spec.paper_values(1)))
    space.check_contains(paper, f"the paper's gain ({paper_label})")
    label = train_label(specs)
    run_id = cfg.run_id(ctrl.name, label, {"initial": []})
    run_dir = Path(out) / ctrl.name / label / run_id
    if resume and not (run_dir / "config.json").is_file():
        raise ValueError(f"--resume: no run to resume at {run_dir}; allowed: an existing run "
                         f"(run the same command without --resume to start it)")
    test_items = _test_items(cfg, items)  # a bad --test item fails here, before the study
    objective = build_objective(base, items, cfg, paper)
    reported = build_objective(base.with_core(cfg.report_core), items, cfg, paper)
    storage_spec = storage_for(cfg, run_dir)
    check_run_storage(storage_spec, run_dir)
    with run_lock(run_dir) if needs_lock(cfg, storage_spec) else contextlib.nullcontext():
        run_dir.mkdir(parents=True, exist_ok=True)
        write_command(run_dir, command)
        stage1, stage1_info = stage1_gains(ctrl, cfg, space)
        study_name = f"{ctrl.name}-{label}-{run_id}"
        job = make_job(cfg, objective, space, storage_spec, study_name, constrained=bool(cfg.constraints))
        storage = open_run_storage(job, run_dir)
        with exclusive(storage_spec):
            prepare_restarts(storage, study_name, space, [*stage1, (paper_label, paper)],
                             len(objective.metrics), cfg.restarts, cfg.startup, cfg.sampler_seed)
        write_json(run_dir / "config.json", {
            "run_id": run_id, "controller": ctrl.name, "trajectory": label, "train": list(specs),
            "train_members": [{"label": i.label, "definition": _definition(i)} for i in items],
            "tune": cfg.to_dict(), "search_space": space.describe(), "seeds": list(cfg.seed_list),
            "objective": objective.describe(), "setting": base.describe(), "stage1": stage1_info,
            "storage": storage_spec.redacted(), "study_name": study_name,
            "paper_gains": {paper_label: space.params(paper)},
            "initial": [o for o, _ in stage1] + [paper_label], "extra_initial": []})
        write_json(run_dir / "provenance.json", provenance(run_id=run_id, seeds=list(cfg.seed_list),
                                                           command=list(command)))
        added, studies = run_budget(job, storage, cfg, more, run_dir, f"{ctrl.name} on {label}", log)
        best = _write_best(run_dir, studies, space, reported, ctrl, cfg, label, items, (paper_label, paper),
                           run_id)
        report.write_trials_csv(studies, space.names, run_dir / "trials.csv",
                                objectives=objective.metrics if objective.multi else ())
        result = RunResult(run_dir, best, trials_added=added, stage1=stage1_info)
        columns = {"train": items, "test": test_items}
        data = transfer_columns(base.with_core(cfg.report_core), cfg, columns,
                                {"tuned": space.vector(best["gains"])}, paper_label, paper,
                                cfg.held_out_seeds)
        write_json(run_dir / "transfer.json", {"controller": ctrl.name, "tuned_on": label,
                                               "seeds": list(cfg.held_out_seeds), **data,
                                               "note": "noise seeds the study never saw",
                                               "provenance": provenance(seeds=list(cfg.held_out_seeds),
                                                                        run_dir=str(run_dir))})
        if objective.multi and best.get("pareto"):
            front = {f"front:{i}": np.array([row[f"gain_{n}"] for n in space.names], dtype=float)
                     for i, row in enumerate(best["pareto"])}
            fdata = transfer_columns(base.with_core(cfg.report_core), cfg, columns, front, paper_label, paper,
                                     cfg.held_out_seeds)
            write_json(run_dir / "front.json", {"controller": ctrl.name, "tuned_on": label,
                                                "seeds": list(cfg.held_out_seeds), **fdata,
                                                "note": "every Pareto-front point (row i of pareto.csv) on "
                                                        "the training and test columns, held-out seeds",
                                                "provenance": provenance(seeds=list(cfg.held_out_seeds),
                                                                         run_dir=str(run_dir))})
        result.transfer = data["matrix"]
        if cfg.plots:
            report.plot_transfer(data["matrix"], run_dir / "transfer.png",
                                 f"{ctrl.name}: objective of frozen gains (tuned on {label})")
            if not objective.multi:
                plot_restarts(studies, best["paper_objective"], run_dir / "restarts.png",
                              f"{ctrl.name} on {label}: {len(studies)} restart(s)")
        return result


def _definition(item: TrainItem) -> Any:
    return item.traj if isinstance(item.traj, (int, str)) else item.traj.describe()


def _write_best(run_dir: Path, studies: Sequence[optuna.Study], space: SearchSpace, objective: SetObjective,
                ctrl: Controller, cfg: TuneConfig, label: str, items: Sequence[TrainItem],
                paper_set: tuple[str, np.ndarray], run_id: str) -> dict[str, Any]:
    """best.json: the winner over the restarts (single objective: each restart's best by
    :func:`select_best`, the lowest; several objectives: :func:`select_best` on the front of
    every restart's trials together), re-evaluated on the reporting core, and every
    restart's best on held-out seeds (the spread)."""
    paper_label, paper = paper_set
    ev = _evaluate(objective, {paper_label: paper})
    paper_values = [ev[paper_label]["objectives"][k] for k in objective.metrics]
    bests = restart_bests(studies, lambda done: select_best(done, paper_values))
    if objective.multi:
        done = [t for s in studies for t in s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
        trial, rule = select_best(done, paper_values)
        winner = next(r for r, s in enumerate(studies)
                      if any(t._trial_id == trial._trial_id for t in s.trials))
    else:
        winner = min((r for r, b in enumerate(bests) if b is not None),
                      key=lambda r: (not _feasible(bests[r][0]), bests[r][0].value))
        trial, rule = bests[winner]
    gains = space.vector(trial.params)
    ev = _evaluate(objective, {"tuned": gains, paper_label: paper})
    held_objective = dataclasses.replace(objective, seeds=cfg.held_out_seeds)
    restarts, held = restart_spread(space, bests, winner, lambda sets: _evaluate(held_objective, sets),
                                    {"tuned": gains, paper_label: paper})
    tuned, pap = ev["tuned"], ev[paper_label]
    best = {
        "controller": ctrl.name, "gain_scale": ctrl.gain_scale, "gains": space.params(gains),
        "objective": tuned["objective"], "objectives": tuned["objectives"], "criteria": tuned["criteria"],
        "paper_gains": space.params(paper), "paper_label": paper_label,
        "paper_objective": pap["objective"], "paper_objectives": pap["objectives"],
        "paper_criteria": pap["criteria"],
        "improvement": 1.0 - tuned["objective"] / pap["objective"],
        "rule": rule, "trial": trial.number, "trial_values": list(trial.values),
        "origin": trial.user_attrs.get("origin", cfg.sampler),
        "n_trials": sum(len(s.trials) for s in studies),
        "n_complete": sum(len(s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) for s in studies),
        "seeds": list(cfg.seed_list), "objective_config": cfg.objective.to_dict(),
        "study_objective": objective.describe(), "train": [i.label for i in items],
        "held_out": {"seeds": list(cfg.held_out_seeds), "objective": held["tuned"]["objective"],
                     "objectives": held["tuned"]["objectives"],
                     "paper_objective": held[paper_label]["objective"],
                     "paper_objectives": held[paper_label]["objectives"],
                     "note": "the same objective on noise seeds the study never saw"},
        **best_tail(cfg, ctrl, restarts, label, run_id),
    }
    if objective.multi:
        merged = [t for s in studies for t in s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
        best["pareto"] = write_pareto(merged, space, objective.metrics, paper_values, trial, run_dir,
                                      f"{ctrl.name} on {label}: {len(merged)} trials", cfg.plots)
    report.atomic_write_text(run_dir / "best.json", json.dumps(to_jsonable(best), indent=2) + "\n")
    return best
