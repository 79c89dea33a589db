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

from capri_gym.rl.rungs import RUNGS, TRAINED_ON, RungProtocol, log_scores, rung_protocol, score_on_rung
from capri_gym.rl.stats import TAUS, iqm_interval, profile

__all__ = ["find_sets", "seed_dirs", "score_seed", "score_controller_rung", "set_row", "build",
           "CONTROLLER_ROWS"]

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


def score_seed(run_dir: Path, protocol: RungProtocol) -> list[dict[str, Any]]:
    """The rung's episodes of one trained seed (cached in ``run_dir/rung-<rung>.json``)."""
    from capri_gym.rl import agent_act, load_agent

    cache = run_dir / f"rung-{protocol.rung}.json"
    key = _cache_key(run_dir / "model.zip", protocol)
    if cache.is_file():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            return _scored(stored["episodes"], protocol)
    model, config, _ = load_agent(run_dir)
    kw = {k: v for k, v in config.env_kwargs().items() if k not in ("trajectory", "episode_length")}
    episodes = score_on_rung(agent_act(model, config.residual, config.raw_observation), protocol, kw)
    cache.write_text(json.dumps({"key": key, "episodes": episodes}, indent=1) + "\n")
    return episodes


def score_controller_rung(controller: str, gains: Any, protocol: RungProtocol,
                          cache_dir: Path | None = None) -> list[dict[str, Any]]:
    """The rung's episodes of a controller (1 ms actions, the rung's env otherwise), cached in
    ``cache_dir/<rung>-<controller>-<gains>.json`` when given."""
    from capri_gym.rl import controller_act

    cache = key = None
    if cache_dir is not None:
        cache = cache_dir / f"{protocol.rung}-{controller}-{gains}.json"
        key = _cache_key(json.dumps([controller, gains]), protocol)
        if cache.is_file() and json.loads(cache.read_text()).get("key") == key:
            return _scored(json.loads(cache.read_text())["episodes"], protocol)
    env = protocol.env_kwargs(controller=True)
    episodes = score_on_rung(controller_act(controller, gains), protocol, env)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps({"key": key, "episodes": episodes}, indent=1) + "\n")
    return episodes


def set_row(label: str, kind: str, per_seed: Sequence[Sequence[Mapping[str, Any]]],
            extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One table row: IQM of log10 scores with its interval, per-seed geometric means, failures."""
    matrix = log_scores(per_seed)
    iqm, lo, hi = iqm_interval(matrix)
    failed = sum(int(e["failed"]) for seed in per_seed for e in seed)
    completed = [e["err2"] for seed in per_seed for e in seed if not e["failed"]]
    return {"policy": label, "kind": kind, "seeds": len(per_seed), "episodes": int(matrix.size),
            "iqm": 10 ** iqm, "iqm_lo": 10 ** lo, "iqm_hi": 10 ** hi,
            "seed_scores": [float(10 ** m) for m in matrix.mean(axis=1)],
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
    from capri_gym.provenance import provenance, write_json

    out.mkdir(parents=True, exist_ok=True)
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
        profile_figure(rung, rows, out / f"profile-{rung}.png")
        curves_figure(rung, rows, out / f"curves-{rung}.png")
    result = {"rungs": rungs, "provenance": provenance(sets=[s.name for s in sets])}
    write_json(out / "baselines.json", result)
    (out / "README.md").write_text(markdown(rungs))
    log(f"wrote {out}")
    return result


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


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def profile_figure(rung: str, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Performance profiles of a rung's rows: fraction of episodes with score <= tau."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in rows:
        matrix = log_scores(r["runs"])
        curve, band = profile(matrix)
        style = "-" if r["kind"] == "agent" else "--"
        label = f"{r['policy']} ({r['seeds']} seeds)" if r["kind"] == "agent" else r["policy"]
        (line,) = ax.plot(TAUS, curve, style, lw=1.5 if r["kind"] == "agent" else 1.0, label=label)
        if r["kind"] == "agent":
            ax.fill_between(TAUS, band[0], band[1], color=line.get_color(), alpha=0.2)
    ax.axvline(1e4, color="gray", lw=0.8, ls=":")
    ax.annotate("failure floor", (1e4, 0.02), fontsize=7, color="gray", rotation=90, ha="right")
    ax.set_xscale("log")
    ax.set_xlabel("tau: episode score (1e-4 rad^2 s)")
    ax.set_ylabel("fraction of episodes with score <= tau")
    ax.set_title(f"{rung}: performance profiles (95 % bands over training seeds)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def curves_figure(rung: str, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Learning curves of a rung's agent sets: IQM over seeds of the periodic evaluations'
    log10 scores (trajectory 1, the training env), with 95 % bootstrap bands; the controllers'
    trajectory-1 episodes of the rung (geometric mean) as dashed levels."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in rows:
        if r["kind"] == "controller":  # its trajectory-1 episodes of the rung, as a level
            t1 = [e["score"] for e in r["runs"][0] if str(e["traj"]) == "1"]
            if t1:
                level = float(np.exp(np.mean(np.log(t1))))
                ax.axhline(level, color="gray", lw=0.7, ls="--")
                ax.annotate(r["policy"], (0, level), fontsize=6, color="gray", va="bottom")
            continue
        by_step: dict[int, list[float]] = {}
        for seed_evals in r["evals"]:
            for e in seed_evals:
                by_step.setdefault(e["timesteps"], []).append(math.log10(max(e["score"], 1e-12)))
        steps = [s for s, v in sorted(by_step.items()) if len(v) == r["seeds"]]  # every seed evaluated
        if not steps:
            continue
        stats = [iqm_interval(np.array(by_step[s])[:, None], reps=2000) for s in steps]
        (line,) = ax.plot(steps, [10 ** m for m, _, _ in stats], "o-", ms=3,
                          label=f"{r['policy']} ({r['seeds']} seeds)")
        ax.fill_between(steps, [10 ** lo for _, lo, _ in stats], [10 ** hi for _, _, hi in stats],
                        color=line.get_color(), alpha=0.2)
    ax.axhline(1e4, color="gray", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("agent steps (5 ms each)")
    ax.set_ylabel("evaluation score, trajectory 1 (1e-4 rad^2 s)")
    ax.set_title(f"{rung}: learning curves (IQM over seeds, 95 % bands)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
