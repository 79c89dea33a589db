"""Summaries of tuning runs: the terminal table of one run, and the table of every controller.

The table of ``tune --controller all`` (``<out>/all/<traj>/summary.md`` and ``summary.json``
with provenance) lists, per controller, the tuned gains, the objective of the tuned and the
paper's gains on the tuning trajectory (same seeds), and the transfer matrix to the other
trajectories (frozen tuned gains against the paper's).
"""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from capri_gym.provenance import provenance, write_json
from tuning import report
from tuning.config import TuneConfig
from tuning.transfer import traj_label
from tuning.tune import RunResult, bound_warnings

__all__ = ["print_run_summary", "write_run_summary", "write_all_summary", "all_rows", "criteria_changes",
           "worse_tracking"]


_CRITERIA = ("err1", "err2", "ic_rms1", "ic_rms2", "chattering1", "chattering2", "sat_frac1", "sat_frac2",
             "cost_err", "cost_input", "cost_chattering", "cost_saturation", "n_diverged", "n_failed")
_CHANGES = (("err1", "1e-4 rad^2 s"), ("err2", "1e-4 rad^2 s"), ("ic_rms1", "A"), ("ic_rms2", "A"),
            ("chattering1", "A/sample"), ("chattering2", "A/sample"), ("sat_frac2", "-"))
"""The criteria whose change from the paper's gains every run summary shows."""


def _g(v: Any) -> str:
    if v is None:
        return "x"
    return str(v) if isinstance(v, int) else f"{v:.4g}"


def criteria_changes(b: Mapping[str, Any]) -> list[list[str]]:
    """Rows [criterion, unit, tuned, paper, change] of the tuned against the paper's gains on the
    tuning trajectory, so that a lower objective with worse tracking is visible."""
    rows = [["criterion", "unit", "tuned", b["paper_label"], "change"]]
    for key, unit in _CHANGES:
        t, p = b["criteria"].get(key), b["paper_criteria"].get(key)
        if t is None or p is None:
            change = "x"
        elif p == 0:
            change = "0" if t == 0 else "+inf"
        else:
            change = f"{100 * (t - p) / abs(p):+.1f} %"
        rows.append([key, unit, _g(t), _g(p), change])
    return rows


def worse_tracking(b: Mapping[str, Any]) -> list[str]:
    """The tracking errors (err1, err2) that got worse while the objective got better."""
    if b["improvement"] <= 0:
        return []
    out = []
    for key in ("err1", "err2"):
        t, p = b["criteria"].get(key), b["paper_criteria"].get(key)
        if t is not None and p is not None and t > p:
            out.append(key)
    return out


def print_run_summary(result: RunResult, out: Any = print) -> None:
    """Best vs paper on the tuning trajectory, each criterion's change, the transfer matrix."""
    b = result.best
    gains = ", ".join(f"{k}={v:.4g}" for k, v in b["gains"].items())
    out(f"\n{b['controller']} on {traj_label(b['trajectory'])}: {b['n_complete']} trials "
        f"({result.trials_added} new), run {result.run_dir}")
    out(f"  tuned gains: {gains}")
    verdict = (f"{100 * b['improvement']:.1f} % lower than the paper's" if b["improvement"] >= 0
               else "the paper's gains are better")
    failed = b["criteria"].get("n_failed")
    seeds = len(b["seeds"])
    out(f"  objective: tuned {_g(b['objective'])}, paper ({b['paper_label']}) {_g(b['paper_objective'])} "
        f"on seeds {b['seeds']}: {verdict}")
    if failed:
        out(f"  the tuned gains FAIL on {failed}/{seeds} seeds (diverged or err2 above 1e4): not a result")
    h = b.get("held_out")
    if h:
        out(f"  on held-out seeds {h['seeds']}: tuned {_g(h['objective'])}, paper {_g(h['paper_objective'])}")
    if spread_text(b):
        out(f"  {spread_text(b)}")
    for line in report.text_table(criteria_changes(b)).splitlines():
        out(f"  {line}")
    for line in bound_warnings(b):
        out(f"  {line}")
    worse = worse_tracking(b)
    if worse:
        out(f"  note: {' and '.join(worse)} got worse with the tuned gains; the lower objective comes "
            "from the other terms (inputs, chattering, saturation): check the weights in configs/tuning.yaml")
    if result.transfer:
        out("")
        out(report.text_table(report.transfer_table(result.transfer)))
        for line in report.transfer_legend(result.transfer):
            out(f"  {line}")
    out(f"  files in {result.run_dir}: {', '.join(run_files(result.run_dir))} (what each holds: README.md, "
        "'Where results land')")


def run_files(run_dir: Path) -> list[str]:
    """The files of a run directory (``summary.md`` included: it is written after the printout)."""
    names = {p.name for p in Path(run_dir).iterdir() if p.is_file() and not p.name.startswith(".")} \
        if Path(run_dir).is_dir() else set()
    names -= {"study.db-wal", "study.db-shm"}
    return sorted(names | {"summary.md"})


def spread_text(b: Mapping[str, Any]) -> str:
    """The restarts' spread in one sentence (empty for one restart)."""
    r = b.get("restarts") or {}
    if r.get("restarts", 1) < 2:
        return ""
    h = r["held_out"]
    wide = [f"{n} {g['min']:.4g}-{g['max']:.4g}" for n, g in r["gains"].items() if g["max_over_min"] > 1.1]
    return (f"{r['restarts']} restarts (best: restart {r['winner']}); each restart's best on the held-out "
            f"seeds: min {_g(h['min'])}, median {_g(h['median'])}, max {_g(h['max'])} (max/min "
            f"{h['max_over_min']:.3f})" + (f"; gains that differ by more than 10 %: {', '.join(wide)}"
                                          if wide else "") + ".")


def _held_out_text(b: Mapping[str, Any]) -> str:
    h = b.get("held_out")
    if not h:
        return ""
    return (f" On noise seeds the study never saw ({h['seeds']}): tuned {_g(h['objective'])}, paper "
            f"{_g(h['paper_objective'])}.")


def _commands(run_dir: Path, command: Sequence[str]) -> list[str]:
    path = run_dir / "command.txt"
    if not path.is_file():
        return [shlex.join(command)]
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")]


def _front_lines(b: dict[str, Any]) -> list[str]:
    """The Pareto front of a multi-objective run, best.json's point marked."""
    front = b.get("pareto")
    if not front:
        return []
    names = list(b["study_objective"]["metrics"])
    rows = [["row", "trial", *names, "feasible", ""]]
    rows += [[str(i), str(r["number"]), *(_g(r[n]) for n in names), str(r["feasible"]),
              "best.json" if r["number"] == b["trial"] and list(b["trial_values"]) == [r[n] for n in names]
              else ""] for i, r in enumerate(front)]
    rows.append(["paper", b["paper_label"], *(_g(b["paper_objectives"][n]) for n in names), "", ""])
    return [f"Pareto front ({len(front)} points; `pareto.csv`, every point on every column in "
            "`front.json`); `tune --resume RUN_DIR --pick N` (or `--pick knee`) writes row N as a gains "
            "file:",
            "", report.markdown_table(rows)]


def write_run_summary(result: RunResult, command: Sequence[str]) -> Path:
    """``summary.md`` in the run directory: tuned vs paper gains and the transfer matrix."""
    b = result.best
    prov = b["provenance"]
    lines = [
        f"# {b['controller']} tuned on {traj_label(b['trajectory'])}",
        "",
        "Commands that ran in this run directory (`command.txt`):",
        "",
        *[f"    {line}" for line in _commands(result.run_dir, command)],
        "",
        f"{b['n_complete']} completed trials; best trial {b['trial']} ({b['origin']}). Objective on noise "
        f"seeds {b['seeds']}, artefacts `{b['artefacts']}`, T = {b['T']:g} s: tuned "
        f"**{_g(b['objective'])}**, the paper's gains ({b['paper_label']}) **{_g(b['paper_objective'])}**: "
        f"{100 * b['improvement']:.1f} % lower." + _held_out_text(b),
        "",
        *([spread_text(b), ""] if spread_text(b) else []),
        report.markdown_table([["gain", *b["gains"]], ["tuned", *(f"{v:.4g}" for v in b["gains"].values())],
                               [b["paper_label"], *(f"{v:.4g}" for v in b["paper_gains"].values())]]),
        "Criteria on the tuning trajectory (means over the seeds; err in 1e-4 rad^2 s, currents in A, "
        "chattering in A per sample; `cost_*` are the weighted terms of the objective):",
        "",
        report.markdown_table([["gains", *_CRITERIA],
                               ["tuned", *(_g(b["criteria"].get(k)) for k in _CRITERIA)],
                               [b["paper_label"], *(_g(b["paper_criteria"].get(k)) for k in _CRITERIA)]]),
        *[f"**{line}**\n" for line in bound_warnings(b)],
        "Each criterion of the tuned gains against the paper's on the tuning trajectory:",
        "",
        report.markdown_table(criteria_changes(b)),
        "Transfer: the frozen gains on every trajectory (means over the seeds; a cell where a seed "
        "failed shows the count instead of its errors).",
        "",
        report.markdown_table(report.transfer_table(result.transfer)) if result.transfer else "(none)\n",
        *_legend_lines(result.transfer),
        *_front_lines(b),
        f"capri-gym {prov['version']}, commit {prov['git']['commit']} (dirty: {prov['git']['dirty']}), "
        + ", ".join(f"{k} {v}" for k, v in prov["versions"].items() if v) + f", {prov['time_utc']}.",
        "",
    ]
    return report.atomic_write_text(result.run_dir / "summary.md", "\n".join(lines))


def _legend_lines(matrix: Mapping[str, Any]) -> list[str]:
    return [f"- {line}" for line in report.transfer_legend(matrix)] + [""] if matrix else []


def all_rows(results: Mapping[str, RunResult]) -> list[list[str]]:
    """One row per controller: tuned gains, objectives, and the transfer cells."""
    tuned_on = {traj_label(r.best["trajectory"]) for r in results.values()}
    trajs = [t for t in dict.fromkeys(t for r in results.values() for t in r.transfer) if t not in tuned_on]
    head = ["controller", "stage 1: max rel. pole error", "tuned gains (table units)", "objective tuned",
            "objective paper", "gain", "held-out seeds: tuned / paper",
            "restarts: held-out min / median / max (max/min)"]
    for t in trajs:
        head += [f"{t} tuned", f"{t} paper:1", f"{t} paper own"]
    rows = [head]
    for name, r in results.items():
        b = r.best
        gains = ", ".join(f"{k}={v:.4g}" for k, v in b["gains"].items())
        h = b.get("held_out") or {}
        row = [name, _stage1(r.stage1), gains, _g(b["objective"]), _g(b["paper_objective"]),
               f"{100 * b['improvement']:.1f} %",
               f"{_g(h.get('objective'))} / {_g(h.get('paper_objective'))}", _spread_cell(b)]
        for t in trajs:
            cells = r.transfer.get(t, {})
            own = cells.get("paper", cells.get(b["paper_label"], {}))
            row += [_g(cells.get("tuned", {}).get("objective")),
                    _g(cells.get(b["paper_label"], {}).get("objective")), _g(own.get("objective"))]
        rows.append(row)
    return rows


def _spread_cell(b: Mapping[str, Any]) -> str:
    """The restarts' held-out spread in a table cell ("1 restart" when there is no spread)."""
    r = b.get("restarts") or {}
    if r.get("restarts", 1) < 2:
        return "1 restart"
    h = r["held_out"]
    return (f"{r['restarts']}: {_g(h['min'])} / {_g(h['median'])} / {_g(h['max'])} "
            f"({h['max_over_min']:.3f})")


def _stage1(info: Mapping[str, Any]) -> str:
    if not info.get("enabled", False):
        return "off"
    if not info.get("supported", False):
        return "not supported (paper gains)"
    return f"{info['max_rel_pole_error']:.3g}"


def _trial_counts(results: Mapping[str, RunResult]) -> str:
    counts = sorted({int(r.best["n_complete"]) for r in results.values()})
    return str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"


def _err_rows(results: Mapping[str, RunResult]) -> list[list[str]]:
    rows = [["controller", *report.TRANSFER_HEAD]]
    for name, r in results.items():
        rows += [[name, *row] for row in report.transfer_table(r.transfer)[1:]]
    return rows


def write_all_summary(results: Mapping[str, RunResult], traj: Any, cfg: TuneConfig, out: Path,
                      command: Sequence[str]) -> Path:
    """Write ``<out>/all/<traj>/summary.md`` and ``summary.json``; return the markdown path."""
    folder = Path(out) / "all" / traj_label(traj)
    prov = provenance(seeds=list(cfg.seed_list), command=list(command))
    rows = all_rows(results)
    commands = dict.fromkeys(c for r in results.values() for c in _commands(r.run_dir, command))
    lines = [
        f"# Tuned gains on {traj_label(traj)} and their transfer",
        "",
        f"Command: `{shlex.join(command)}`; the commands that ran in the run directories:",
        "",
        *[f"    {line}" for line in commands],
        "",
        f"Objective (lower is better): err1 + err2 (1e-4 rad^2 s, 10-20 s) + {cfg.objective.input:g} x input "
        f"RMS + {cfg.objective.chattering:g} x chattering + {cfg.objective.saturation:g} x saturation "
        f"fraction, {cfg.objective.aggregation} over noise seeds {list(cfg.seed_list)}; a diverged "
        f"seed costs {cfg.objective.divergence:g} x (2 - t_end/T). Artefacts `{cfg.artefacts}`, "
        f"T = {cfg.T:g} s, "
        f"sampler `{cfg.sampler}`, {_trial_counts(results)} completed trials per controller. "
        "`paper:1` = the paper's trajectory-1 gains (the paper's brackets), "
        f"`paper own` = the paper's gains for that trajectory.",
        "",
        report.markdown_table(rows),
        "Stage 1 is the cvxpy pole placement of the single-link linearisation (`tuning/poles.py`); its "
        "gains and the paper's were the first trials of each study. `gain` = how much lower the tuned "
        "objective is than the paper gains' objective on the same seeds (held-out: the same objective on "
        "as many noise seeds the study never saw); the trajectory columns hold the "
        "objective of the frozen gains on the other trajectories (same seeds and weights). An objective "
        f"of {cfg.objective.divergence:g} or more means a diverged or useless run (completed runs are capped "
        "there).",
        "",
        "## Errors behind each cell",
        "",
        report.markdown_table(_err_rows(results)),
        "## Provenance",
        "",
        f"capri-gym {prov['version']}, commit {prov['git']['commit']} (dirty: {prov['git']['dirty']}), "
        f"python {prov['python']}, " + ", ".join(f"{k} {v}" for k, v in prov["versions"].items() if v)
        + f", {prov['time_utc']}. Run directories: "
        + ", ".join(f"`{r.run_dir}`" for r in results.values()) + ".",
        "",
    ]
    path = report.atomic_write_text(folder / "summary.md", "\n".join(lines))
    write_json(folder / "summary.json", {
        "trajectory": traj, "rows": rows,
        "runs": {k: {"run_dir": str(r.run_dir), "best": {x: r.best[x] for x in (
            "gains", "objective", "paper_objective", "improvement", "criteria", "paper_criteria")},
            "transfer": r.transfer} for k, r in results.items()},
        "config": cfg.to_dict(), "provenance": prov})
    return path
