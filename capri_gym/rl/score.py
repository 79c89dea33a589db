"""The benchmark score: one number per policy over trajectories x seeds x perturbations.

Every policy (a classical controller with given gains, or a trained agent) runs the same
protocol through the native vector env (:func:`capri_gym.rl.evaluate.episode_metrics`, 20 s
episodes, one lane per seed): on each trajectory of ``trajs`` under each perturbation of
:data:`PERTURBATIONS` (artefact profiles: exact signals, the rig's sensor noise and
quantisation, a 1 ms computation delay, a plant/belief mismatch drawn per seed), with
noise seeds ``0 .. seeds-1``. A controller acts every 1 ms as designed; an agent acts in
the env it was trained on (its variant's action repeat and observation), with the
perturbation's artefacts.

Episode score (1e-4 rad^2 s, lower is better), finite for every episode:

* completed: ``err2`` (the paper's link-2 criterion over 10-20 s), capped at
  ``FAIL_ERR2`` = 1e4;
* failed (diverged, or err2 above 1e4): ``FAIL_ERR2 x (2 - t_fail / T)``, between 1e4 and
  2e4: worse than any completed episode, and better the later it fails.

The policy's ``score`` is the geometric mean of its episode scores (a factor of two on one
trajectory counts the same on every trajectory); the row also holds the failures, the mean
time to failure, the geometric mean per perturbation and per trajectory, and the constraint
monitor's counts (fraction of control periods with a violation of the current, speed or
deflection limit, :mod:`capri_gym.env.task`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.artefacts import get_profile
from capri_gym.env.task import ConstraintLimits
from capri_gym.metrics import FAIL_ERR2
from capri_gym.rl.evaluate import ActFactory, controller_act, episode_metrics
from capri_gym.rl.stats import SCORE_FLOOR, iqm_summary, log_matrix
from capri_gym.rollout import rollout_batch

__all__ = ["PERTURBATIONS", "episode_score", "score_runs", "score_policy", "controller_entry", "iqm_columns",
           "write_row", "leaderboard_markdown", "write_leaderboard", "tuned_gains", "ROW_KEYS",
           "controller_runs", "score_controller", "row_slug"]

PERTURBATIONS: dict[str, str] = {"exact": "ideal", "noise": "paper", "delay": "delay1",
                                 "mismatch": "mismatch"}
"""Perturbation name -> artefact profile (``configs/artefacts.yaml``)."""
ROW_KEYS = ("policy", "kind", "score", "failed", "n", "t_fail_mean", "violation_frac", "err2_t1_exact")


def episode_score(run: Mapping[str, Any], T: float) -> float:
    """Score of one episode (1e-4 rad^2 s): err2 capped at 1e4, or 1e4 (2 - t_fail/T) on failure."""
    if not run["failed"]:
        return float(min(run["err2"], FAIL_ERR2))
    t_fail = float(run["t_end"]) if run.get("diverged") else T
    return FAIL_ERR2 * (2.0 - min(max(t_fail / T, 0.0), 1.0))


def _gmean(values: Sequence[float]) -> float:
    return float(math.exp(np.mean(np.log(np.maximum(values, SCORE_FLOOR))))) if values else math.nan


def score_runs(runs: Sequence[Mapping[str, Any]], T: float = 20.0) -> dict[str, Any]:
    """Aggregate episodes (each with ``traj``, ``perturbation`` and the env's metrics)."""
    scores = [episode_score(r, T) for r in runs]
    failed = [r for r in runs if r["failed"]]
    out: dict[str, Any] = {
        "score": _gmean(scores), "failed": len(failed), "n": len(runs),
        "t_fail_mean": float(np.mean([r["t_end"] for r in failed])) if failed else None,
        "violation_frac": float(np.mean([r["violation_frac"] for r in runs])),
        "by_perturbation": {}, "by_traj": {},
    }
    for key, group in (("by_perturbation", "perturbation"), ("by_traj", "traj")):
        for value in dict.fromkeys(str(r[group]) for r in runs):
            out[key][value] = _gmean([s for s, r in zip(scores, runs) if str(r[group]) == value])
    exact1 = [r["err2"] for r in runs if str(r["traj"]) == "1" and r["perturbation"] == "exact"
              and not r["failed"]]
    out["err2_t1_exact"] = float(np.mean(exact1)) if exact1 else None
    return out


def score_policy(make_act: ActFactory, env_kwargs: Mapping[str, Any] | None = None,
                 trajs: Sequence[Any] = (1, 2, 3), seeds: Sequence[int] = range(4),
                 perturbations: Mapping[str, str] | None = None,
                 episode_length: float = 20.0) -> dict[str, Any]:
    """Run the protocol for one policy: every episode and the aggregate (:func:`score_runs`).

    Parameters
    ----------
    make_act
        Policy factory (:mod:`capri_gym.rl.evaluate`).
    env_kwargs
        The env the policy acts in (an agent's variant); the perturbation sets ``artefacts``.
    trajs, seeds, perturbations
        The protocol (default: trajectories 1-3, seeds 0-3, :data:`PERTURBATIONS`).
    """
    perturbations = dict(PERTURBATIONS if perturbations is None else perturbations)
    runs: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for name, profile in perturbations.items():
        kw = {**dict(env_kwargs or {}), "artefacts": profile}
        for traj in trajs:
            for r in episode_metrics(make_act, traj, list(seeds), kw, episode_length):
                runs.append({**r, "traj": traj, "perturbation": name})
    return {**score_runs(runs, episode_length), "runs": runs, "eval_wall_s": time.perf_counter() - t0,
            "protocol": {"trajs": [str(t) for t in trajs], "seeds": list(seeds),
                         "perturbations": perturbations, "episode_length": episode_length}}


def controller_runs(controller: str, gains: Any, traj: Any, seeds: Sequence[int], artefacts: str,
                    T: float = 20.0) -> list[dict[str, Any]]:
    """The episodes of a controller, from the compiled batch (one call for every seed).

    The same runs, bit for bit, as the controller through the env (:class:`ControllerPolicy`,
    1 ms actions; the env's tests check it), with the constraint monitor applied to the
    batch's full traces: the command of period k against the state at t_(k+1).
    """
    b = rollout_batch(controller, gains, traj, list(seeds), T=T, artefacts=artefacts, saturation="profile",
                      record_full=True, check_bounds=False)
    res, limits = b.result, ConstraintLimits()
    unit = get_profile(artefacts).current_unit_a
    runs = []
    for i, seed in enumerate(seeds):
        n = int(round(float(res.t_end[i]) / b.provenance["Ts"]))
        u, x = res.cmd[i, :n] / unit, res.full[i, 1:n + 1, :6]
        costs = limits.costs(u, np.nan_to_num(x, nan=1e3)).sum(axis=1) if n else np.zeros(0)
        m = {k: np.asarray(v)[i].item() for k, v in b.metrics.items()}
        runs.append({**m, "seed": int(seed), "reason": res.reasons()[i],
                     "violation_frac": float(np.mean(costs > 0.0)) if n else 0.0})
    return runs


def controller_entry(controller: str, gains: Any, label: str) -> tuple[ActFactory, dict[str, Any]]:
    """Policy factory and row identity of a controller (1 ms actions, raw observation)."""
    return controller_act(controller, gains), {"policy": label, "kind": "controller",
                                               "controller": controller, "gains": gains}


def score_controller(controller: str, gains: Any, trajs: Sequence[Any] = (1, 2, 3),
                     seeds: Sequence[int] = range(4), perturbations: Mapping[str, str] | None = None,
                     episode_length: float = 20.0) -> dict[str, Any]:
    """:func:`score_policy` for a controller, run by the compiled batch (:func:`controller_runs`)."""
    perturbations = dict(PERTURBATIONS if perturbations is None else perturbations)
    runs: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for name, profile in perturbations.items():
        for traj in trajs:
            for r in controller_runs(controller, gains, traj, list(seeds), profile, episode_length):
                runs.append({**r, "traj": traj, "perturbation": name})
    return {**score_runs(runs, episode_length), "runs": runs, "eval_wall_s": time.perf_counter() - t0,
            "protocol": {"trajs": [str(t) for t in trajs], "seeds": list(seeds),
                         "perturbations": perturbations, "episode_length": episode_length}}


def iqm_columns(per_seed: Sequence[Sequence[Mapping[str, Any]]], T: float = 20.0) -> dict[str, Any]:
    """IQM of log10 episode scores over (seeds x episodes), its 95 % stratified-bootstrap
    interval (rliable, :func:`capri_gym.rl.stats.iqm_interval`), back-transformed, and each
    seed's geometric mean. ``per_seed``: the episodes of each training seed (one list for a
    controller: its interval is the point)."""
    return iqm_summary(log_matrix([[episode_score(r, T) for r in runs] for runs in per_seed]))


def write_row(path: Path, row: Mapping[str, Any]) -> Path:
    """Add (or replace, by ``policy``) one row of the leaderboard's JSON file."""
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    rows = [r for r in rows if r["policy"] != row["policy"]] + [dict(row)]
    rows.sort(key=lambda r: r["score"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rows": rows}, indent=1, default=_json_default) + "\n")
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _f(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3g}"


def leaderboard_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The leaderboard table, best score first."""
    perts = list(PERTURBATIONS)
    head = ["rank", "policy", "score", "seeds", "IQM [95 % CI]", "failed", "t_fail mean (s)", "violations",
            *[f"{p}" for p in perts], "t1", "t2", "t3", "err2 t1 exact", "training"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for i, r in enumerate(sorted(rows, key=lambda r: r["score"]), start=1):
        bp, bt = r.get("by_perturbation", {}), r.get("by_traj", {})
        if r.get("iqm") is None:
            iqm = "-"
        elif r.get("seeds", 1) > 1:
            iqm = f"{_f(r['iqm'])} [{_f(r['iqm_lo'])}, {_f(r['iqm_hi'])}]"
        else:
            iqm = f"{_f(r['iqm'])} (one run)"
        cells = [str(i), r["policy"], _f(r["score"]), str(r.get("seeds", 1)), iqm, f"{r['failed']}/{r['n']}",
                 _f(r.get("t_fail_mean")),
                 f"{100 * r['violation_frac']:.2g} %", *[_f(bp.get(p)) for p in perts],
                 *[_f(bt.get(t)) for t in ("1", "2", "3")], _f(r.get("err2_t1_exact")), r.get("budget", "-")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def tuned_gains(controller: str, root: Path = Path("results")) -> tuple[dict[str, float] | str, str] | None:
    """The tuned trajectory-1 gains of ``controller`` and where they come from, or ``None``.

    The tuner's exact summary ``<root>/tuning/<ctrl>_traj1/best.json`` when committed, else the
    row of the all-controller study ``<root>/tuning/all_traj1.json`` (4 significant digits).
    """
    from capri_gym.rl.compare import tuned_gains_file

    best = tuned_gains_file(root, controller)
    if best is not None:
        return str(best), str(best)
    table = root / "tuning" / "all_traj1.json"
    if not table.is_file():
        return None
    head, *rows = json.loads(table.read_text())["rows"]
    col = head.index("tuned gains (table units)")
    for row in rows:
        if row[0] == controller and "=" in row[col]:
            pairs = (item.split("=") for item in row[col].split(","))
            return {k.strip(): float(v) for k, v in pairs}, f"{table} (4 significant digits)"
    return None


LEADERBOARD_HEAD = """# Leaderboard: controllers and agents on one protocol

Generated by `capri rl score` (one row per call; do not edit by hand). Protocol: trajectories
1, 2, 3 x noise seeds 0-3 x perturbations {perts}, 20 s episodes (metrics
over 10-20 s). Episode score (1e-4 rad^2 s, lower is better): err2 capped at 1e4; a failed
episode (diverged or err2 > 1e4) scores 1e4 x (2 - t_fail / 20 s), so it ranks below every
completed one and above an earlier failure. **score** = geometric mean over the 48 episodes;
the perturbation and trajectory columns are the geometric means of their episodes. A seed
set's row (`capri rl score SET_DIR`, one agent per training seed) pools its seeds' episodes;
**IQM**: rliable's interquartile mean of the log10 episode scores over (seeds x episodes),
back-transformed, with its 95 % stratified-bootstrap interval (a controller is one run).
violations = fraction of the steps with a constraint violation (current command beyond the
limit, link speed beyond the tachometer range, spring deflection above 0.1 rad). Controllers
act every 1 ms; agents act in the env they were trained in (their variant's action repeat).
Tuned gains: trajectory 1's from `results/tuning` (SLI's exact `best.json`, the others as
printed in `all_traj1.json`, 4 significant digits). The episodes of each row are in
`scores/<row>.json`. See `capri_gym/rl/score.py`. Rerun the controller rows with

    for c in pd sli spb c1 c2 c3 c4; do for g in paper tuned; do capri rl score $c --gains $g; done; done

and an agent's with `capri rl score RUN_DIR --name LABEL`.

"""


def row_slug(label: str) -> str:
    """File name (without ``.json``) of a row's episodes under ``scores/``."""
    return "".join(c if c.isalnum() else "-" for c in label.lower()).strip("-")


def write_leaderboard(json_path: Path, md_path: Path | None = None) -> Path:
    """Render ``leaderboard.md`` beside the leaderboard's JSON file (a row written before the
    IQM columns gets them from its episodes in ``scores/``, split into its seeds, and keeps
    them in the JSON)."""
    md_path = md_path or json_path.with_suffix(".md")
    rows = json.loads(json_path.read_text())["rows"]
    added = False
    for row in rows:
        episodes = json_path.parent / "scores" / f"{row_slug(row['policy'])}.json"
        if row.get("iqm") is None and episodes.is_file():  # its seeds' episodes, in seed order
            stored = json.loads(episodes.read_text())
            runs, k = stored["runs"], int(stored.get("seeds", 1))
            n = len(runs) // k
            row.update(iqm_columns([runs[s * n:(s + 1) * n] for s in range(k)]))
            added = True
    if added:  # keep the computed columns in the JSON too
        json_path.write_text(json.dumps({"rows": rows}, indent=1, default=_json_default) + "\n")
    perts = ", ".join(f"{k} (`{v}`)" for k, v in PERTURBATIONS.items())
    md_path.write_text(LEADERBOARD_HEAD.format(perts=perts) + leaderboard_markdown(rows) + "\n")
    return md_path
