"""The baselines of every rung: seed sets of agents beside the controllers, with intervals.

``capri rl baselines RUNS --out DIR`` finds the seed sets under ``RUNS`` (folders holding
``seed-<S>/`` run directories of ``capri rl train --seeds``), scores every seed on its rung's
protocol (:mod:`capri_gym.rl.rungs`; a Rig set also on the Transfer rung, whose training env
it is), scores the controllers on the same episodes, and writes into ``DIR``:

====================  ====================================================================
``README.md``         per rung: one row per policy, IQM score with its 95 % interval, the
                      per-seed scores, failed episodes, the budget; the verdict inputs
``baselines.json``    every episode of every row, the protocol, provenance
``profile-<rung>.png``  performance profiles (fraction of episodes scoring <= tau), bands
``curves-<rung>.png``   learning curves: IQM over seeds of the periodic evaluations, bands
``controllers/``      the controllers' episodes, cached like the seeds'
====================  ====================================================================

A seed's scores are cached in its run directory (``rung-<rung>.json``), keyed by the model
file's SHA-256, the protocol and the code digest of the scoring path: a retrained model or a
changed simulator rescores.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.rl.plots import curves_figure, profile_figure
from capri_gym.rl.rungs import RUNGS, TRAINED_ON, RungProtocol, rung_protocol, score_on_rung
from capri_gym.rl.stats import iqm_summary, log_scores

__all__ = ["find_sets", "seed_dirs", "score_seed", "score_controller_rung", "set_row", "build",
           "report_only", "recompute", "markdown", "CONTROLLER_ROWS"]

CONTROLLER_ROWS = (("c4", "paper"), ("c3", "paper"), ("c1", "paper"), ("sli", "paper"), ("pd", "paper"))
"""Controllers scored on every rung beside the agents (paper gains: each trajectory's column)."""
SCORE_MODULES = ("capri_gym.rl.evaluate", "capri_gym.rl.training", "capri_gym.metrics")
"""Modules whose code keys the cached episodes: the episode loop, the agents, the metrics (and
everything they import: the env, the core). The episode scores and statistics are computed from
the cached metrics on every build, so a change to them does not rescore."""


def seed_dirs(set_dir: Path) -> list[Path]:
    """The run directories ``seed-<S>/`` of a seed set that hold a model, by seed."""
    found = [p for p in Path(set_dir).glob("seed-*") if (p / "model.zip").is_file()]
    return sorted(found, key=lambda p: int(p.name.removeprefix("seed-")))


def find_sets(root: Path) -> list[Path]:
    """Seed sets under ``root`` (itself, or its sub-folders), by name."""
    root = Path(root)
    if seed_dirs(root):
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and seed_dirs(p))


def _config(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "config.json").read_text())


def set_rungs(set_dir: Path) -> list[str]:
    """The rungs a set is scored on: its training variant's, and the rungs trained in that env."""
    trained = (_config(seed_dirs(set_dir)[0]).get("variant") or "").removeprefix("capri_gym/")
    return [r for r in RUNGS if r == trained or TRAINED_ON.get(r) == trained]


def _cache_key(model: Path | str, protocol: RungProtocol) -> str:
    """SHA-256 of the policy (a model file's bytes, or a controller's name and gains), the
    protocol and the scoring code."""
    from capri_gym.sources import code_digest

    h = hashlib.sha256(model.read_bytes() if isinstance(model, Path) else model.encode())
    h.update(json.dumps([protocol.rung, [str(t) for t in protocol.trajs], list(protocol.seeds),
                         protocol.episode_length]).encode())
    h.update(code_digest(SCORE_MODULES).encode())
    return h.hexdigest()


def _scored(episodes: list[dict[str, Any]], protocol: RungProtocol) -> list[dict[str, Any]]:
    """Cached episodes with their score recomputed by today's rule."""
    from capri_gym.rl.score import episode_score

    return [{**e, "score": episode_score(e, protocol.episode_length)} for e in episodes]


def _cached(cache: Path | None, key: str, protocol: RungProtocol,
            compute: Callable[[], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The episodes stored in ``cache`` under ``key`` (rescored by today's rule), or
    ``compute()``'s, stored there (no cache: computed)."""
    if cache is not None and cache.is_file():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            return _scored(stored["episodes"], protocol)
    episodes = compute()
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps({"key": key, "episodes": episodes}, indent=1) + "\n")
    return episodes


def score_seed(run_dir: Path, protocol: RungProtocol) -> list[dict[str, Any]]:
    """The rung's episodes of one trained seed (cached in ``run_dir/rung-<rung>.json``)."""
    from capri_gym.rl import agent_act, load_agent

    def compute() -> list[dict[str, Any]]:
        model, config, _ = load_agent(run_dir)
        kw = {k: v for k, v in config.env_kwargs().items() if k not in ("trajectory", "episode_length")}
        return score_on_rung(agent_act(model, config.residual, config.raw_observation), protocol, kw)

    return _cached(run_dir / f"rung-{protocol.rung}.json", _cache_key(run_dir / "model.zip", protocol),
                   protocol, compute)


def score_controller_rung(controller: str, gains: Any, protocol: RungProtocol,
                          cache_dir: Path | None = None) -> list[dict[str, Any]]:
    """The rung's episodes of a controller (1 ms actions, the rung's env otherwise), cached in
    ``cache_dir/<rung>-<controller>-<gains>.json`` when given."""
    from capri_gym.rl import controller_act

    cache = None if cache_dir is None else cache_dir / f"{protocol.rung}-{controller}-{gains}.json"
    return _cached(cache, _cache_key(json.dumps([controller, gains]), protocol), protocol,
                   lambda: score_on_rung(controller_act(controller, gains), protocol,
                                         protocol.env_kwargs(controller=True)))


def set_row(label: str, kind: str, per_seed: Sequence[Sequence[Mapping[str, Any]]],
            extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One table row: IQM of log10 scores with its interval, per-seed geometric means, failures."""
    matrix = log_scores(per_seed)
    failed = sum(int(e["failed"]) for seed in per_seed for e in seed)
    completed = [e["err2"] for seed in per_seed for e in seed if not e["failed"]]
    return {"policy": label, "kind": kind, "episodes": int(matrix.size), **iqm_summary(matrix),
            "failed": failed, "failed_frac": failed / matrix.size,
            "median_err2_completed": float(np.median(completed)) if completed else None,
            **dict(extra or {}), "runs": [list(s) for s in per_seed]}


def _budget(run_dirs: Sequence[Path]) -> dict[str, Any]:
    summaries = [json.loads((d / "summary.json").read_text()) for d in run_dirs]
    steps = sorted({int(s["timesteps"]) for s in summaries})
    walls = [float(s["wall_s"]) for s in summaries]
    return {"timesteps": steps, "wall_s_median": float(np.median(walls)), "wall_s": walls,
            "loadavg": [[s.get("loadavg_start"), s.get("loadavg_end")] for s in summaries],
            "cpus": summaries[0].get("cpus"), "torch_threads": summaries[0].get("torch_threads")}


def _label(set_dir: Path) -> str:
    cfg = _config(seed_dirs(set_dir)[0])
    res = cfg.get("residual")
    algo = cfg["algo"].upper()
    return f"{algo} residual on {res['controller'].upper()}" if res else algo


def build(root: Path, out: Path, controllers: Sequence[tuple[str, Any]] = CONTROLLER_ROWS,
          log: Callable[[str], None] = print) -> dict[str, Any]:
    """Score every set under ``root`` and the controllers; write the report into ``out``."""
    from capri_gym.provenance import provenance

    sets = find_sets(root)
    if not sets:
        raise ValueError(f"no seed sets under {root} (folders of seed-<S>/ run directories with model.zip)")
    rungs: dict[str, dict[str, Any]] = {}
    for rung in RUNGS:
        protocol = rung_protocol(rung)
        rows = []
        for set_dir in sets:
            if rung not in set_rungs(set_dir):
                continue
            dirs = seed_dirs(set_dir)
            log(f"[{rung}] {set_dir.name}: {len(dirs)} seeds")
            per_seed = [score_seed(d, protocol) for d in dirs]
            evals = [_evals(d) for d in dirs]
            rows.append(set_row(_label(set_dir), "agent", per_seed, {
                "set": set_dir.name, "train_seeds": [int(d.name.removeprefix("seed-")) for d in dirs],
                "budget": _budget(dirs), "evals": evals,
                "command": _command(dirs[0], set_dir)}))
        if not rows:
            continue
        for name, gains in controllers:
            log(f"[{rung}] {name} {gains} gains")
            rows.append(set_row(f"{name.upper()} {gains} gains", "controller",
                                [score_controller_rung(name, gains, protocol, out / "controllers")]))
        rows.sort(key=lambda r: r["iqm"])
        rungs[rung] = {"protocol": {"trajs": [str(t) for t in protocol.trajs], "seeds": list(protocol.seeds),
                                    "episode_length": protocol.episode_length,
                                    "env": protocol.env_kwargs(), "trained_in": TRAINED_ON.get(rung, rung)},
                       "rows": rows}
    result = {"rungs": rungs, "provenance": provenance(sets=[s.name for s in sets])}
    _write_report(result, out)
    log(f"wrote {out}")
    return result


ROW_INPUTS = ("set", "train_seeds", "budget", "evals", "command")
"""Stored fields of an agent row that are inputs, not statistics (kept by :func:`report_only`)."""


def recompute(stored: Mapping[str, Any]) -> dict[str, Any]:
    """A stored report (``baselines.json``'s content) with every row's statistics (IQM,
    interval, seed scores, failures) recomputed from its stored episodes, their scores by
    today's rule; no policy is run. The runs' provenance is kept."""
    rungs: dict[str, dict[str, Any]] = {}
    for rung, block in stored["rungs"].items():
        p = block["protocol"]
        protocol = RungProtocol(rung, tuple(p["trajs"]), tuple(p["seeds"]), float(p["episode_length"]))
        rows = [set_row(r["policy"], r["kind"], [_scored(runs, protocol) for runs in r["runs"]],
                        {k: r[k] for k in ROW_INPUTS if k in r}) for r in block["rows"]]
        rows.sort(key=lambda r: r["iqm"])
        rungs[rung] = {**block, "rows": rows}
    return {"rungs": rungs, "provenance": stored["provenance"]}


def report_only(out: Path, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Rewrite the report in ``out`` from its ``baselines.json`` (:func:`recompute`) and redraw
    the figures; this rendering's provenance is added as ``report_provenance``. Trained models
    live in run directories, which are not committed: rescoring them needs the training
    commands the report lists.

    Raises
    ------
    ValueError
        ``out`` has no ``baselines.json``.
    """
    from capri_gym.provenance import provenance

    path = Path(out) / "baselines.json"
    if not path.is_file():
        raise ValueError(f"{path}: no baselines.json to rewrite the report from "
                         "(run `capri rl baselines RUNS`)")
    result = {**recompute(json.loads(path.read_text())), "report_provenance": provenance()}
    _write_report(result, Path(out))
    log(f"rewrote {out} from {path}")
    return result


def _write_report(result: Mapping[str, Any], out: Path) -> None:
    """baselines.json, README.md and each rung's profile and curves figures."""
    from capri_gym.provenance import write_json

    out.mkdir(parents=True, exist_ok=True)
    for rung, block in result["rungs"].items():
        profile_figure(rung, block["rows"], out / f"profile-{rung}.png")
        curves_figure(rung, block["rows"], out / f"curves-{rung}.png")
    write_json(out / "baselines.json", dict(result))
    (out / "README.md").write_text(markdown(result["rungs"]))


def _command(run_dir: Path, set_dir: Path) -> str:
    """Seed 0's training command as a user types it: ``capri ...``, ``--out`` under results."""
    import shlex

    argv = shlex.split((run_dir / "command.txt").read_text())
    argv = [a for a in argv if a not in ("-c", "capri")]
    if "--out" in argv:
        argv[argv.index("--out") + 1] = f"results/rl/baselines/runs/{set_dir.name}/{run_dir.name}"
    return shlex.join(["capri", *argv])


def _evals(run_dir: Path) -> list[dict[str, Any]]:
    """The periodic evaluations of a run: timesteps and the episode score of each (1e-4 rad^2 s;
    a failed evaluation counts as 1e4, the failure floor, since evals.csv holds no t_fail)."""
    rows = []
    with (run_dir / "evals.csv").open() as fh:
        for r in csv.DictReader(fh):
            failed = r["failed"] not in ("0", "False", "")
            err2 = float(r["err2"]) if r["err2"] not in ("", "nan") else math.nan
            rows.append({"timesteps": int(r["timesteps"]), "failed": failed,
                         "score": 1e4 if failed or not math.isfinite(err2) else min(err2, 1e4)})
    return rows


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}"


def markdown(rungs: Mapping[str, Any]) -> str:
    """The report's tables (one per rung)."""
    lines = ["# Baselines on every rung: seed sets beside the controllers", "",
             "Generated by `capri rl baselines` (do not edit by hand; the verdicts are in "
             "`results/rl/ladder.md`). Episode score: 1e-4 rad^2 s, lower is better (err2 over "
             "10-20 s capped at 1e4; a failure 1e4 x (2 - t_fail / 20 s)). **IQM**: rliable's "
             "interquartile mean over (training seeds x episodes) of log10 scores, back-transformed, "
             "with its 95 % stratified-bootstrap interval (10,000 replicates); a controller is one "
             "deterministic run, its interval is the point. Seed scores: each training seed's "
             "geometric mean over the rung's episodes. Controllers act every 1 ms, agents as they "
             "were trained (5 ms actions).", ""]
    for rung, block in rungs.items():
        p = block["protocol"]
        lines += [f"## {rung}", "",
                  f"Episodes: trajectories {', '.join(p['trajs'])} x held-out noise seeds "
                  f"{p['seeds'][0]}-{p['seeds'][-1]}, {p['episode_length']:g} s, in the env of "
                  f"`{p['trained_in']}`. Figures: [profile](profile-{rung}.png), "
                  f"[curves](curves-{rung}.png).", "",
                  "| policy | seeds | IQM score [95 % CI] | seed scores | failed episodes | "
                  "median err2 of the completed | budget |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in block["rows"]:
            ci = (f"{_fmt(r['iqm'])} [{_fmt(r['iqm_lo'])}, {_fmt(r['iqm_hi'])}]" if r["kind"] == "agent"
                  else f"{_fmt(r['iqm'])} (one run)")
            seeds = ", ".join(_fmt(s) for s in r["seed_scores"]) if r["kind"] == "agent" else "-"
            budget = "-"
            if r["kind"] == "agent":
                b = r["budget"]
                steps = "/".join(str(s) for s in b["timesteps"])
                budget = f"{steps} steps, median {b['wall_s_median']:.0f} s"
            n_seeds = r["seeds"] if r["kind"] == "agent" else "-"
            lines.append(f"| {r['policy']} | {n_seeds} | {ci} | {seeds} | {r['failed']}/{r['episodes']} | "
                         f"{_fmt(r['median_err2_completed'])} | {budget} |")
        lines.append("")
        commands = [r["command"] for r in block["rows"] if r["kind"] == "agent"]
        if commands:
            lines += ["Seed 0's training command of each set (the other seeds differ in `--seed`):", ""]
            lines += [f"    {c}" for c in commands] + [""]
    return "\n".join(lines)
