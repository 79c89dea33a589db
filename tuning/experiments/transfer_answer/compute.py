"""The committed transfer answer: ``python -m tuning.experiments.transfer_answer`` ->
``results/tuning/transfer/``.

For every controller, five gain sets (the paper's trajectory-1 gains and gains tuned on
trajectory 1, on trajectories 1+2, on the ``sines`` family and robust-tuned on trajectory 1
with 10 % plant error) are evaluated on trajectories 1, 2, 3 and a user trajectory that no
study saw (``configs/trajectory_example.yaml``), on noise seeds no study saw; the robust and
nominal gains also on 100 held-out plant draws; C4 gets a multi-objective study (err2,
chattering, input RMS) on trajectory 1. The studies' run directories go to ``--work``; only the
tables, figures and provenance are written to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.config import config_dir
from capri_gym.provenance import provenance, write_json
from tuning.config import TuneConfig, load_tune_config
from tuning.objective import Objective
from tuning.trainset import RobustConfig, resolve_train
from tuning.tune import make_setting, tune
from tuning.tune_set import tune_set

__all__ = ["main", "SETS", "evaluate_sets"]

SETS = ("paper:1", "tuned:1", "tuned:1+2", "tuned:sines", "robust:1")
"""Row labels: the paper's trajectory-1 gains and the four tuned sets."""
COLUMNS = ("1", "2", "3", "user")


def _studies(cfg: TuneConfig, robust_draws: int, members: int) -> dict[str, tuple[Any, TuneConfig]]:
    return {"tuned:1": (1, cfg), "tuned:1+2": (1, cfg.replace(train=(1, 2))),
            "tuned:sines": (1, cfg.replace(train=("family:sines",), members=members)),
            "robust:1": (1, cfg.replace(robust=True, robust_config={**cfg.robust_config,
                                                                  "draws": robust_draws}))}


def _run(name: str, traj: Any, cfg: TuneConfig, work: Path, command: Sequence[str]) -> tuple[dict, float]:
    t0 = time.monotonic()
    runner = tune_set if cfg.extended else tune
    result = runner(name, traj, cfg, work, command, log=lambda *_: None)
    return result.best, time.monotonic() - t0


def evaluate_sets(name: str, cfg: TuneConfig, sets: Mapping[str, np.ndarray], columns: Mapping[str, Any],
                  seeds: Sequence[int]) -> dict[str, dict[str, dict[str, Any]]]:
    """{column: {set: {objective, err2, n_failed, ...}}}: one batched call per column."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for col, traj in columns.items():
        setting = make_setting(name, traj, cfg)
        labels = list(sets)
        objective = Objective(setting.evaluate, tuple(seeds), cfg.T, cfg.objective)
        res = objective(np.array([sets[k] for k in labels]))
        out[col] = {k: {"objective": float(c), "err2": cr["err2"], "err1": cr["err1"],
                        "chattering2": cr["chattering2"], "ic_rms2": cr["ic_rms2"],
                        "n_failed": cr["n_failed"], "n_lanes": len(seeds)}
                    for k, c, cr in zip(labels, res.costs, res.criteria)}
    return out


def robust_failures(name: str, cfg: TuneConfig, sets: Mapping[str, np.ndarray], draws: int,
                    seed: int) -> dict[str, dict[str, Any]]:
    """Failure rate of each gain set on ``draws`` held-out plant draws (trajectory 1, one seed)."""
    robust = RobustConfig.from_mapping(cfg.robust_config)
    base = make_setting(name, 1, cfg)
    labels = list(sets)
    gains = np.array([sets[k] for k in labels])
    failed = np.zeros(len(labels), dtype=int)
    err2: list[list[float]] = [[] for _ in labels]
    for plant in robust.plants(base.scenario.plant, draws, held_out=True):
        m = base.replace(plant=plant).evaluate(gains, np.full(len(labels), seed, dtype=np.int64))
        failed += np.asarray(m["failed"], dtype=bool)
        for i, e in enumerate(np.asarray(m["err2"], dtype=float)):
            err2[i].append(float(e))
    return {k: {"failed": int(failed[i]), "draws": draws, "rate": float(failed[i]) / draws,
                "err2_median": float(np.nanmedian(err2[i])) if np.isfinite(err2[i]).any() else None}
            for i, k in enumerate(labels)}


def _gains(best: Mapping[str, Any], spec: Any) -> np.ndarray:
    return np.array([best["gains"][n] for n in spec.names], dtype=float)


def run_controller(name: str, cfg: TuneConfig, work: Path, args: argparse.Namespace,
                   command: Sequence[str], log: Any) -> dict[str, Any]:
    """The four studies of one controller and their evaluation."""
    from capri_gym.controllers import get_controller

    spec = get_controller(name).spec
    sets = {"paper:1": spec.paper_values(1)}
    walls: dict[str, float] = {}
    bests: dict[str, Any] = {}
    for label, (traj, sub) in _studies(cfg, args.robust_draws, args.members).items():
        best, wall = _run(name, traj, sub, work, command)
        sets[label], walls[label], bests[label] = _gains(best, spec), wall, best
        log(f"{name} {label}: {wall:.0f} s, objective {best['objective']:.4g} "
            f"(paper {best['paper_objective']:.4g})")
    seeds = tuple(range(args.eval_seed, args.eval_seed + args.eval_seeds))
    user = str(config_dir() / "trajectory_example.yaml")
    columns = {"1": 1, "2": 2, "3": 3, "user": user}
    family = resolve_train(("family:sines",), args.members, cfg.family_seed, cfg.T)
    members = {i.label: i.traj for i in family}
    t0 = time.monotonic()
    matrix = evaluate_sets(name, cfg, sets, {**columns, **members}, seeds)
    robust = robust_failures(name, cfg, {k: sets[k] for k in ("paper:1", "tuned:1", "robust:1")},
                             args.robust_eval_draws, args.eval_seed)
    walls["evaluation"] = time.monotonic() - t0
    train_cols = {"paper:1": ["1"], "tuned:1": ["1"], "tuned:1+2": ["1", "2"], "tuned:sines": list(members),
                  "robust:1": ["1"]}
    gap = {k: {c: matrix[c][k]["objective"] / np.mean([matrix[t][k]["objective"] for t in train_cols[k]])
               for c in COLUMNS} for k in sets}
    return {"controller": name, "gains": {k: spec.as_dict(v) for k, v in sets.items()}, "matrix": matrix,
            "train_columns": train_cols, "generalisation_gap": gap, "robust": robust, "wall_s": walls,
            "runs": {k: {"run_id": b["run_id"], "trajectory": b["trajectory"], "objective": b["objective"],
                         "paper_objective": b["paper_objective"], "n_complete": b["n_complete"]}
                     for k, b in bests.items()},
            "eval_seeds": list(seeds)}


def run_pareto(cfg: TuneConfig, work: Path, trials: int, command: Sequence[str]) -> dict[str, Any]:
    """C4 on trajectory 1, objectives err2, chattering, input RMS: front, paper, dominating points."""
    sub = cfg.replace(objectives=("tracking", "chattering", "effort"), trials=trials)
    t0 = time.monotonic()
    result = tune_set("c4", 1, sub, work, command, log=lambda *_: None)
    best = result.best
    paper = best["paper_objectives"]
    front = best["pareto"]
    dominating = [r for r in front
                  if r["tracking"] < paper["tracking"] and r["chattering"] < paper["chattering"]]
    return {"run_dir": str(result.run_dir), "paper": paper, "best": best["objectives"], "rule": best["rule"],
            "best_gains": best["gains"], "held_out": best["held_out"], "front": front,
            "dominating": dominating, "wall_s": time.monotonic() - t0}


def steps_check(name: str, cfg: TuneConfig, work: Path, args: argparse.Namespace, data: Mapping[str, Any],
                command: Sequence[str]) -> dict[str, Any]:
    """Why a sines-tuned set fails on trajectory 3: every set on ``steps`` family members, and a
    study trained on ``family:sines`` + ``family:steps`` evaluated like the others."""
    from capri_gym.controllers import get_controller

    spec = get_controller(name).spec
    sets = {k: np.array([v[n] for n in spec.names]) for k, v in data["controllers"][name]["gains"].items()}
    sub = cfg.replace(train=("family:sines", "family:steps"), members=args.members)
    best, wall = _run(name, 1, sub, work, command)
    sets["tuned:sines+steps"] = _gains(best, spec)
    seeds = tuple(range(args.eval_seed, args.eval_seed + args.eval_seeds))
    steps = {i.label: i.traj for i in resolve_train(("family:steps",), args.members, cfg.family_seed, cfg.T)}
    columns = {"1": 1, "2": 2, "3": 3, "user": str(config_dir() / "trajectory_example.yaml"), **steps}
    return {"matrix": evaluate_sets(name, cfg, sets, columns, seeds), "wall_s": wall,
            "gains": spec.as_dict(sets["tuned:sines+steps"]), "steps_members": list(steps)}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the studies and write ``--out``."""
    p = argparse.ArgumentParser(prog="python -m tuning.experiments.transfer_answer",
                                description=__doc__.splitlines()[0])
    p.add_argument("--controllers", default="sli,spb,c3,c4,pd,c1,c2")
    p.add_argument("--trials", type=int, default=96)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--members", type=int, default=3)
    p.add_argument("--robust-draws", type=int, default=4)
    p.add_argument("--robust-eval-draws", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=100)
    p.add_argument("--eval-seeds", type=int, default=8)
    p.add_argument("--pareto-trials", type=int, default=160)
    p.add_argument("--T", type=float, default=20.0, help="episode length (s); shorter only for a smoke run")
    p.add_argument("--work", default="results/tuning/transfer/runs")
    p.add_argument("--out", default="results/tuning/transfer")
    p.add_argument("--steps-check", default=None, metavar="C1,C2",
                   help="only add the steps check of these controllers to an existing answer.json")
    args = p.parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    command = ["python", "-m", "tuning.experiments.transfer_answer", *argv]
    cfg = load_tune_config().replace(trials=args.trials, seeds=args.seeds, T=args.T, transfer_trajectories=(),
                                     plots=False, progress=False)
    out, work = Path(args.out), Path(args.work)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    if args.steps_check:
        data = json.loads((out / "answer.json").read_text())
        data.setdefault("steps_check", {})
        for name in args.steps_check.split(","):
            data["steps_check"][name] = steps_check(name, cfg, work, args, data, command)
            data["steps_check"][name]["command"] = shlex.join(command)
            write_json(out / "answer.json", data)
        return 0
    data: dict[str, Any] = {"command": shlex.join(command), "settings": vars(args), "tune": cfg.to_dict(),
                            "controllers": {}}
    for name in args.controllers.split(","):
        data["controllers"][name] = run_controller(name, cfg, work, args, command, print)
        data["wall_s"] = time.monotonic() - t0
        data["provenance"] = provenance(seeds=list(cfg.seed_list))
        write_json(out / "answer.json", data)  # after every controller: a partial answer survives
        if name == "c4":
            data["pareto_c4"] = run_pareto(cfg, work, args.pareto_trials, command)
            write_json(out / "answer.json", data)
    data["wall_s"] = time.monotonic() - t0
    write_json(out / "answer.json", data)
    print(json.dumps({"wall_s": data["wall_s"]}))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
