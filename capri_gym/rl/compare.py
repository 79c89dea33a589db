"""The comparison table: paper gains, tuned gains and RL agents on every trajectory.

Every row runs through the same evaluation (:func:`capri_gym.rl.evaluate.transfer`: native
vector env, one lane per seed, 20 s, the env's episode-end metrics). ``capri rl compare
--out results/rl`` writes ``README.md`` (table, budgets, machine, wall times, commands),
``comparison.json`` (every run of every row, with provenance) and ``comparison.csv``.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from capri_gym.provenance import provenance, write_json
from capri_gym.rl.config import RLConfig
from capri_gym.rl.evaluate import ActFactory, agent_act, controller_act, transfer
from capri_gym.rl.interface import Residual

__all__ = ["compare", "tuned_gains_file", "transfer_text", "markdown_table"]


def tuned_gains_file(root: Path, controller: str, traj: int = 1) -> Path | None:
    """Tuned gains of ``controller`` on ``traj``, or ``None``.

    The committed summary ``<root>/tuning/<controller>_traj<traj>/best.json`` if present, else
    the newest run directory of ``tune``, ``<root>/<controller>/traj<traj>/<run>/best.json``.
    """
    summary = root / "tuning" / f"{controller}_traj{traj}" / "best.json"
    if summary.is_file():
        return summary
    files = sorted((root / controller / f"traj{traj}").glob("*/best.json"), key=lambda p: p.stat().st_mtime)
    return files[-1] if files else None


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.3g}"


def _cell(summary: Mapping[str, Any]) -> tuple[str, str, str]:
    """(err1, err2, failed) cells: means over the seeds that did not fail; 'x' if none."""
    failed = f"{summary['failed']}/{summary['n']}"
    if summary["err2"] is None:
        return "x", "x", failed
    return _fmt(summary["err1"]), _fmt(summary["err2"]), failed


def transfer_text(matrix: Mapping[str, Any]) -> str:
    """Plain-text table of one policy's transfer matrix (one line per trajectory)."""
    head = (f"{'traj':>6} {'err1':>10} {'err2':>10} {'failed':>7} {'Ic2 peak':>9} {'chat. Ic2':>10} "
            f"{'sat2':>7}")
    lines = [head]
    for traj, entry in matrix.items():
        s = entry["summary"]
        e1, e2, failed = _cell(s)
        lines.append(f"{traj:>6} {e1:>10} {e2:>10} {failed:>7} {_fmt(s['ic_peak2']):>9} "
                     f"{_fmt(s['chattering2']):>10} {_fmt(s['sat_frac2']):>7}")
    return "\n".join(lines)


def markdown_table(rows: Sequence[Mapping[str, Any]], trajs: Sequence[Any]) -> str:
    """One row per policy; err1, err2, failed per trajectory."""
    head = ["policy", "budget"] + [f"{name} t{t}" for t in trajs for name in ("err1", "err2", "failed")]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for row in rows:
        cells = [row["policy"], row.get("budget", "")]
        for t in trajs:
            entry = row["matrix"].get(str(t)) if row.get("matrix") else None
            cells += list(_cell(entry["summary"])) if entry else [row.get("note", "-"), "", ""]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _evaluate(make_act: ActFactory, trajs: Sequence[Any], seeds: Sequence[int],
              artefacts: str) -> tuple[dict[str, Any], float]:
    t0 = time.perf_counter()
    matrix = transfer(make_act, trajs, seeds, {"artefacts": artefacts})
    return matrix, time.perf_counter() - t0


def _agent_row(run: str | Path, trajs: Sequence[Any], seeds: Sequence[int], artefacts: str) -> dict[str, Any]:
    from capri_gym.rl.training import load_agent  # the rl extra (SB3), only for agent rows

    model, config, run_dir = load_agent(run)
    summary_file = run_dir / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
    kind = f"residual on {config.residual.controller.upper()} (scale {config.residual.scale:g})" \
        if config.residual else "plain"
    if config.cost_cap is None:
        kind += ", env reward uncapped"
    budget = (f"{summary.get('timesteps', config.timesteps)} steps on traj {config.traj}, "
              f"{summary.get('wall_s', float('nan')):.0f} s")
    matrix, wall = _cached_eval(run_dir, trajs, seeds, artefacts)
    if matrix is None:
        act = agent_act(model, config.residual, config.raw_observation)
        matrix, wall = _evaluate(act, trajs, seeds, artefacts)
    return {"policy": f"{config.algo.upper()} {kind}", "kind": "agent", "run": str(run_dir),
            "budget": budget, "train": summary, "config": config.to_dict(), "matrix": matrix,
            "eval_wall_s": wall}


def _cached_eval(run_dir: Path, trajs: Sequence[Any], seeds: Sequence[int],
                 artefacts: str) -> tuple[dict[str, Any] | None, float]:
    """The matrix of the run's ``eval.json`` (``capri rl eval``) if it covers the same
    trajectories, seeds and profile and is newer than the model; else ``(None, 0)``."""
    path, model = run_dir / "eval.json", run_dir / "model.zip"
    if not path.is_file() or path.stat().st_mtime < model.stat().st_mtime:
        return None, 0.0
    data = json.loads(path.read_text())
    if (data.get("artefacts"), data.get("seeds")) != (artefacts, list(seeds)):
        return None, 0.0
    matrix = data.get("matrix", {})
    if not all(str(t) in matrix for t in trajs):
        return None, 0.0
    return {str(t): matrix[str(t)] for t in trajs}, float(data.get("wall_s", 0.0))


def _residual_bases(runs: Sequence[str | Path]) -> list[Residual]:
    """The distinct controllers-with-gains under the residual agents of ``runs``."""
    bases: dict[tuple[str, tuple[tuple[str, float], ...]], Residual] = {}
    for run in runs:
        run_dir = Path(run) if Path(run).is_dir() else Path(run).parent
        config = RLConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
        if config.residual is not None:
            key = (config.residual.controller, tuple(sorted(config.residual.gains.items())))
            bases.setdefault(key, config.residual)
    return list(bases.values())


def compare(runs: Sequence[str | Path], controllers: Sequence[str], trajs: Sequence[Any],
            seeds: Sequence[int], artefacts: str = "paper", tuned_root: Path = Path("results"),
            out: Path | None = None, notes: str = "", log: Any = print) -> list[dict[str, Any]]:
    """Evaluate every policy and print (and with ``out`` write) the comparison.

    Returns
    -------
    list of dict
        One row per policy: ``policy``, ``kind``, ``budget``, ``matrix`` (transfer matrix).
    """
    rows: list[dict[str, Any]] = []
    for name in controllers:
        matrix, wall = _evaluate(controller_act(name, "paper"), trajs, seeds, artefacts)
        rows.append({"policy": f"{name.upper()} paper gains", "kind": "paper", "budget": "-",
                     "matrix": matrix, "eval_wall_s": wall})
        log(f"{rows[-1]['policy']}: {wall:.0f} s")
        best = tuned_gains_file(tuned_root, name)
        if best is None:
            rows.append({"policy": f"{name.upper()} tuned gains", "kind": "tuned", "budget": "-",
                         "note": "not tuned", "matrix": None})
            continue
        matrix, wall = _evaluate(controller_act(name, str(best)), trajs, seeds, artefacts)
        rows.append({"policy": f"{name.upper()} tuned gains ({best.parent.name})", "kind": "tuned",
                     "budget": "tuned on traj 1", "gains_file": str(best), "matrix": matrix,
                     "eval_wall_s": wall})
        log(f"{rows[-1]['policy']}: {wall:.0f} s")
    for base in _residual_bases(runs):
        matrix, wall = _evaluate(controller_act(base.controller, dict(base.gains)), trajs, seeds, artefacts)
        rows.append({"policy": f"{base.controller.upper()} frozen base gains of the residual agents",
                     "kind": "base", "budget": "-", "gains": dict(base.gains), "matrix": matrix,
                     "eval_wall_s": wall})
        log(f"{rows[-1]['policy']}: {wall:.0f} s")
    for run in runs:
        rows.append(_agent_row(run, trajs, seeds, artefacts))
        log(f"{rows[-1]['policy']}: {rows[-1]['eval_wall_s']:.0f} s")
    table = markdown_table(rows, trajs)
    print(table)
    if out is not None:
        _write(out, rows, trajs, seeds, artefacts, table, notes)
    return rows


def _machine() -> str:
    return (f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} "
            f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f} at the end of the "
            "comparison")


def _write(out: Path, rows: list[dict[str, Any]], trajs: Sequence[Any], seeds: Sequence[int],
           artefacts: str, table: str, notes: str) -> None:
    from capri_gym.rl.training import rl_versions

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "comparison.json", {"trajectories": [str(t) for t in trajs], "seeds": list(seeds),
                                         "artefacts": artefacts, "rows": rows,
                                         "provenance": provenance(rl_versions=rl_versions())})
    with (out / "comparison.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["policy", "kind", "traj", "err1", "err2", "failed", "n", "ic_peak2",
                         "chattering2", "sat_frac2"])
        for row in rows:
            for t, entry in (row["matrix"] or {}).items():
                s = entry["summary"]
                writer.writerow([row["policy"], row["kind"], t, s["err1"], s["err2"], s["failed"], s["n"],
                                 s["ic_peak2"], s["chattering2"], s["sat_frac2"]])
    agents = [r for r in rows if r["kind"] == "agent"]
    curves = out / "curves"  # run directories are not committed: copy what the README shows
    curves.mkdir(exist_ok=True)
    for r in agents:
        name = Path(r["run"]).name
        for src, dst in (("curve.png", f"{name}.png"), ("evals.csv", f"{name}-evals.csv"),
                         ("episodes.csv", f"{name}-episodes.csv")):
            if (Path(r["run"]) / src).is_file():
                shutil.copyfile(Path(r["run"]) / src, curves / dst)
    budget_lines = [f"- {r['policy']}: {r['budget']} ({r['train'].get('steps_per_s', float('nan')):.0f} "
                    f"steps/s including its periodic 20 s evaluations, load average "
                    f"{r['train'].get('loadavg_start', float('nan')):.1f}-"
                    f"{r['train'].get('loadavg_end', float('nan')):.1f}); learning curve "
                    f"[{Path(r['run']).name}](curves/{Path(r['run']).name}.png), evaluation "
                    f"{r['eval_wall_s']:.0f} s" for r in agents]
    versions = rl_versions()
    text = "\n".join([
        "# RL baseline: agents and controllers on the same env",
        "",
        "Generated by `capri rl compare` (do not edit by hand; notes below are from `--notes`).",
        f"Artefact profile `{artefacts}`, 20 s episodes, noise seeds {list(seeds)}; err1, err2 in",
        "1e-4 rad^2 s over 10-20 s (means over the seeds that did not fail; x = every seed failed),",
        "failed = diverged or err2 > 1e4, counted over the seeds. Paper gains: the paper's column of",
        "each trajectory; tuned gains and agents are frozen (trained or tuned on trajectory 1). A",
        "residual agent's controller keeps the gains it was trained with on every trajectory: the",
        "\"frozen base gains\" row is that controller alone, the reference the residual improves on.",
        "",
        table,
        "",
        "## Budgets",
        "",
        *budget_lines,
        "",
        f"Machine: {_machine()}; torch {versions.get('torch')} (1 thread), "
        f"stable-baselines3 {versions.get('stable-baselines3')}.",
        "",
        notes.strip(),
        "",
    ])
    (out / "README.md").write_text(text)
