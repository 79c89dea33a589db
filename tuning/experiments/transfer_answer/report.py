"""Tables, figures and README of the transfer answer from its ``answer.json``.

``python -m tuning.experiments.transfer_answer.report [DIR]`` rewrites ``DIR/README.md`` (up to the line
``<!-- findings -->``, below which the hand-written findings are kept), ``DIR/answer.csv``,
``DIR/robust.csv``, ``DIR/pareto_c4.csv`` and the PNGs from ``DIR/answer.json``.
"""

from __future__ import annotations

import csv
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tuning.report import markdown_table, pyplot

__all__ = ["write_report", "sines_verdict"]

SETS = ("paper:1", "tuned:1", "tuned:1+2", "tuned:sines", "robust:1")
COLUMNS = ("1", "2", "3", "user")
MARKER = "<!-- findings -->"


def _g(v: Any) -> str:
    return "x" if v is None else f"{v:.3g}"


def _cell(c: Mapping[str, Any]) -> str:
    fail = f" ({c['n_failed']}/{c['n_lanes']} failed)" if c["n_failed"] else ""
    return f"{_g(c['objective'])} / {_g(c['err2'])}{fail}"


def sines_verdict(ctrl: Mapping[str, Any]) -> dict[str, Any]:
    """Sines-tuned against paper:1 on trajectories 1-3 (held-out seeds): per column and mean."""
    m = ctrl["matrix"]
    ratio = {c: m[c]["tuned:sines"]["objective"] / m[c]["paper:1"]["objective"] for c in ("1", "2", "3")}
    mean_s = float(np.mean([m[c]["tuned:sines"]["objective"] for c in ("1", "2", "3")]))
    mean_p = float(np.mean([m[c]["paper:1"]["objective"] for c in ("1", "2", "3")]))
    return {"ratio": ratio, "mean_sines": mean_s, "mean_paper": mean_p,
            "no_worse_everywhere": all(r <= 1.0 for r in ratio.values()), "better_on_mean": mean_s < mean_p}


def _rows_csv(data: Mapping[str, Any], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "gains", "column", "role", "objective", "err2", "err1", "chattering2",
                    "ic_rms2", "n_failed", "n_lanes", "gap"])
        for name, c in data["controllers"].items():
            for col, cells in c["matrix"].items():
                for k, cell in cells.items():
                    role = "train" if col in c["train_columns"][k] else "test"
                    w.writerow([name, k, col, role, cell["objective"], cell["err2"], cell["err1"],
                                cell["chattering2"], cell["ic_rms2"], cell["n_failed"], cell["n_lanes"],
                                c["generalisation_gap"][k].get(col, "")])


def _plot_ratios(data: Mapping[str, Any], path: Path) -> None:
    plt = pyplot()
    names = list(data["controllers"])
    fig, axes = plt.subplots(1, len(names), figsize=(2.6 * len(names) + 1, 3.6), squeeze=False)
    for ax, name in zip(axes[0], names):
        m = data["controllers"][name]["matrix"]
        z = np.array([[np.log10(m[c][k]["objective"] / m[c]["paper:1"]["objective"]) for c in COLUMNS]
                      for k in SETS])
        im = ax.imshow(z, cmap="RdBu_r", vmin=-1.5, vmax=1.5)
        ax.set_xticks(range(len(COLUMNS)), [f"traj{c}" if c != "user" else "user" for c in COLUMNS],
                      fontsize=7)
        ax.set_yticks(range(len(SETS)), SETS if ax is axes[0][0] else [], fontsize=7)
        for i in range(len(SETS)):
            for j in range(len(COLUMNS)):
                ax.text(j, i, f"{10 ** z[i, j]:.2g}", ha="center", va="center", fontsize=6)
        ax.set_title(name)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.7, label="log10(objective / paper:1)")
    fig.suptitle("objective relative to the paper's trajectory-1 gains, held-out seeds (blue: better)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _plot_pareto(p: Mapping[str, Any], path: Path) -> None:
    plt = pyplot()
    front = p["front"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, other in zip(axes, ("chattering", "effort")):
        x = np.array([r[other] for r in front])
        y = np.array([r["tracking"] for r in front])
        ax.scatter(x, y, s=14, color="C0", label="Pareto front (3 objectives)")
        ax.scatter([p["paper"][other]], [p["paper"]["tracking"]], marker="*", s=180, color="C3",
                   label="paper gains")
        ax.scatter([p["best"][other]], [p["best"]["tracking"]], marker="D", s=60, color="C2",
                   label="best.json")
        dom = p["dominating"]
        if dom:
            ax.scatter([r[other] for r in dom], [r["tracking"] for r in dom], s=40, facecolor="none",
                       edgecolor="k", label="dominates the paper (err2, chattering)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel({"chattering": "chattering1 + chattering2 (A/sample)",
                       "effort": "Ic1 RMS + Ic2 RMS (A)"}[other])
        ax.set_ylabel("err2 (1e-4 rad^2 s)")
        ax.legend(fontsize=7)
    fig.suptitle("C4 on trajectory 1: multi-objective TPE, training seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _controller_section(name: str, c: Mapping[str, Any]) -> list[str]:
    rows = [["gains", *[f"traj{col}" if col != "user" else "user (held out)" for col in COLUMNS],
             "gap traj3", "gap user"]]
    for k in SETS:
        cells = []
        for col in COLUMNS:
            text = _cell(c["matrix"][col][k])
            cells.append(f"**{text}**" if col in c["train_columns"][k] else text)
        gap = c["generalisation_gap"][k]
        rows.append([k, *cells, _g(gap["3"]), _g(gap["user"])])
    walls = ", ".join(f"{k} {v:.0f} s" for k, v in c["wall_s"].items())
    return [f"### {name}", "", markdown_table(rows), f"Wall time: {walls}.", ""]


def write_report(out: Path) -> Path:
    """Regenerate the files of ``out`` from ``out/answer.json``."""
    data = json.loads((out / "answer.json").read_text())
    _rows_csv(data, out / "answer.csv")
    _plot_ratios(data, out / "transfer_ratios.png")
    ctrls = data["controllers"]
    lines = _head(data)
    lines += ["## 1. Tuned on the sines family, evaluated on the paper's trajectories", ""]
    rows = [["controller", "traj1 sines/paper", "traj2", "traj3", "mean 1-3 sines", "mean 1-3 paper:1",
             "no worse on each", "better on mean"]]
    for name, c in ctrls.items():
        v = sines_verdict(c)
        rows.append([name, *(_g(v["ratio"][k]) for k in ("1", "2", "3")), _g(v["mean_sines"]),
                     _g(v["mean_paper"]), "yes" if v["no_worse_everywhere"] else "**no**",
                     "yes" if v["better_on_mean"] else "**no**"])
    lines += [markdown_table(rows), "Ratios are objective(sines-tuned) / objective(paper:1) on noise seeds "
              "no study saw; below 1 is better.", ""]
    lines += _steps_section(data.get("steps_check", {}))
    lines += ["## 2. Every gain set on every trajectory", "",
              "Cells: objective / err2 (1e-4 rad^2 s) on the held-out noise seeds, failed lanes "
              "counted; **bold** = a trajectory the gain set was trained on (the sines-tuned set "
              "trained on family members only, so all four columns are test columns for it). "
              "Gap = objective on the column / objective on the set's own training trajectories "
              "(for tuned:sines the mean over its family members on the same seeds).", "",
              "![ratios](transfer_ratios.png)", ""]
    for name, c in ctrls.items():
        lines += _controller_section(name, c)
    lines += _robust_section(ctrls, out)
    if "pareto_c4" in data:
        lines += _pareto_section(data["pareto_c4"], out)
    text = "\n".join(lines) + "\n" + MARKER + "\n"
    path = out / "README.md"
    if path.is_file() and MARKER in path.read_text():
        text += path.read_text().split(MARKER, 1)[1].lstrip("\n")
    path.write_text(text)
    return path


def _short(v: Mapping[str, Any]) -> str:
    return _g(v["objective"]) + (f" ({v['n_failed']}/{v['n_lanes']})" if v["n_failed"] else "")


def _steps_section(checks: Mapping[str, Any]) -> list[str]:
    if not checks:
        return []
    out = ["### 1b. Steps: why a sines-tuned set can fail on trajectory 3", "",
           "Each set also on members of `family:steps` (filtered random steps, like trajectory 3, never "
           "trained on except by `tuned:sines+steps`, a study on sines and steps members together). "
           "Cells: objective (failed lanes) on the held-out seeds.", ""]
    for name, c in checks.items():
        m = c["matrix"]
        members = c["steps_members"]
        rows = [["gains", "traj1", "traj2", "traj3", "user", "steps members (mean)", "steps failed"]]
        for k in ("paper:1", "tuned:sines", "tuned:sines+steps", "tuned:1+2"):
            mean = np.mean([m[s][k]["objective"] for s in members])
            failed = sum(m[s][k]["n_failed"] for s in members)
            lanes = sum(m[s][k]["n_lanes"] for s in members)
            rows.append([k, *(_short(m[col][k]) for col in ("1", "2", "3", "user")), _g(mean),
                         f"{failed}/{lanes}"])
        gains = ", ".join(f"{g}={v:.3g}" for g, v in c["gains"].items())
        out += [f"{name} (sines+steps study {c['wall_s']:.0f} s; its gains: {gains}):", "",
                markdown_table(rows)]
    return out


def _search(tune: Mapping[str, Any]) -> str:
    """The sampler and restarts the answer's studies ran with (an answer made before issue 27
    records neither restarts nor start points: TPE, one restart)."""
    sampler = {"tpe": "TPE", "cma": "CMA-ES", "cmaes": "Optuna CMA-ES"}.get(tune.get("sampler", "tpe"),
                                                                           tune.get("sampler", "tpe"))
    restarts = int(tune.get("restarts", 1))
    return sampler if restarts == 1 else f"{sampler}, best of {restarts} restarts"


_RENAMED = {"python -m tuning.answer": "python -m tuning.experiments.transfer_answer"}
"""Module paths of the commands recorded in answer.json -> today's (the package was reorganised)."""


def _today(command: str) -> str:
    for old, new in _RENAMED.items():
        if command == old or command.startswith(old + " "):
            return new + command[len(old):]
    return command


def _head(data: Mapping[str, Any]) -> list[str]:
    s, prov = data["settings"], data["provenance"]
    extra = sorted({c["command"] for c in data.get("steps_check", {}).values()})
    renamed = _today(data["command"]) != data["command"]
    return [
        "# Tuning for transfer: do tuned gains carry over? (issue 15)", "",
        "The answer in err2 with 95 % intervals, tuned by the engine with restarts on training sets "
        "that never hold trajectory 2 or 3, is [held_out.md](held_out.md) "
        "(`python -m tuning.experiments.transfer_answer.held_out`). The tables below are the first "
        "engine's (one TPE study per set, 96 trials, no spread): read them as one draw each.", "",
        "Regenerate (about the wall time below on this shared 2-core machine)"
        + (f"; `answer.json` records the commands as run, `{data['command']}`, before the module moved"
           if renamed else "") + ":", "",
        f"    {_today(data['command'])}", *(f"    {_today(c)}" for c in extra),
        "    python -m tuning.experiments.transfer_answer.report results/tuning/transfer", "",
        f"Every study: {_search(data.get('tune', {}))}, {s['trials']} trials in batches of 16, noise seeds "
        f"0-{s['seeds'] - 1} "
        f"(the same for every trial), artefacts `paper`, T = 20 s, the objective of "
        f"`configs/tuning.yaml`. Sets: `paper:1` the paper's trajectory-1 gains; `tuned:1` tuned on "
        f"trajectory 1; `tuned:1+2` on trajectories 1 and 2 (each normalised by the paper gains' "
        f"value, mean); `tuned:sines` on {s['members']} members of `family:sines` (seed 0), never on "
        f"1-3; `robust:1` on trajectory 1 over {s['robust_draws']} plant draws with +-10 % error on "
        f"m2, a2, I1, I2, k, J11, J22, Kt (mean over draws). Evaluation: noise seeds "
        f"{s['eval_seed']}-{s['eval_seed'] + s['eval_seeds'] - 1}, which no study saw; the user "
        f"trajectory is `configs/trajectory_example.yaml`, which no study trained on.", "",
        f"Wall time {data['wall_s'] / 60:.1f} min; capri-gym {prov['version']}, commit "
        f"{prov['git']['commit']} (dirty: {prov['git']['dirty']}), {prov['time_utc']}. Machine-readable: "
        "`answer.json` (everything, with gains and per-run wall times), `answer.csv`, `robust.csv`, "
        "`pareto_c4.csv`.", ""]


def _robust_section(ctrls: Mapping[str, Any], out: Path) -> list[str]:
    rows = [["controller", "paper:1 failed", "tuned:1 (nominal) failed", "robust:1 failed",
             "median err2 paper:1", "median err2 nominal", "median err2 robust"]]
    with (out / "robust.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "gains", "failed", "draws", "rate", "err2_median"])
        for name, c in ctrls.items():
            r = c["robust"]
            for k, v in r.items():
                w.writerow([name, k, v["failed"], v["draws"], v["rate"], v["err2_median"]])
            counts = (f"{r[k]['failed']}/{r[k]['draws']}" for k in ("paper:1", "tuned:1", "robust:1"))
            rows.append([name, *counts, _g(r["paper:1"]["err2_median"]),
                         _g(r["tuned:1"]["err2_median"]), _g(r["robust:1"]["err2_median"])])
    return ["## 3. Robust tuning: failures on 100 held-out plant draws", "",
            "Trajectory 1, noise seed of the evaluation, each draw +-10 % on the parameters above "
            "(streams never used by a study); failed = diverged or err2 > the failure threshold of "
            "`capri_gym.metrics`.", "", markdown_table(rows)]


def _pareto_section(p: Mapping[str, Any], out: Path) -> list[str]:
    _plot_pareto(p, out / "pareto_c4.png")
    keys = ["tracking", "chattering", "effort"]
    with (out / "pareto_c4.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(p["front"][0]) if p["front"] else keys)
        w.writeheader()
        w.writerows(p["front"])
    rows = [["point", *keys], ["paper gains", *(_g(p["paper"][k]) for k in keys)],
            ["best.json", *(_g(p["best"][k]) for k in keys)]]
    verdict = (f"{len(p['dominating'])} of the {len(p['front'])} front points have lower err2 **and** lower "
               "chattering than the paper's gains" if p["dominating"] else
               "no front point has both lower err2 and lower chattering than the paper's gains")
    return ["## 4. C4 on trajectory 1: the Pareto front", "",
            f"Objectives err2, chattering1 + chattering2 and Ic1 + Ic2 RMS, multi-objective TPE "
            f"({p['wall_s'] / 60:.1f} min). best.json rule: {p['rule']}. {verdict}.", "",
            markdown_table(rows), "![C4 Pareto front](pareto_c4.png)", ""]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tuning.experiments.transfer_answer.report [DIR]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    print(write_report(Path(args[0] if args else "results/tuning/transfer")))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
