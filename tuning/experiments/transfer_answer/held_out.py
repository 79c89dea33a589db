"""The transfer answer in err2, with intervals: ``python -m tuning.experiments.transfer_answer.held_out``.

For each controller (default SLI, SPB, C3, C4) and each training set that never holds
trajectory 2 or 3 (default: trajectory 1; three members of the ``sines`` family; trajectory 1
with three ``steps`` members), one run of the tuning engine with its restarts (the defaults of
``configs/tuning.yaml`` but the budget given here). Then every restart's best gains and the
paper's trajectory-1 gains run on trajectories 1, 2 and 3, on noise seeds no run saw, on the
exact core. Per trajectory the ratio err2(tuned) / err2(paper:1) and the same for the tuning
objective, each with its 95 % interval: a paired bootstrap over the restarts (the winner by
search value among those drawn) and the seeds (:func:`tuning.intervals.ratio_interval`).

A training set is *no worse than the paper's gains* on a trajectory when the interval's
upper end is <= 1; the verdict holds when it is on all three, else the report gives the
largest upper end (by how much it misses). Run directories go to ``--work``; ``--out`` gets
``held_out.json`` (every number, gains, seeds and provenance), ``held_out.md`` and
``held_out.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.provenance import provenance, write_json
from tuning.config import TuneConfig, load_tune_config
from tuning.intervals import ratio_interval, seed_mean
from tuning.objective import lane_costs
from tuning.report import markdown_table, pyplot
from tuning.tune import make_setting
from tuning.tune_set import tune_set

__all__ = ["SETS", "run_set", "evaluate", "verdicts", "main"]

SETS: dict[str, tuple[Any, ...]] = {"1": (1,), "sines": ("family:sines",), "1+steps": (1, "family:steps")}
"""Training sets (``--train`` items): none holds trajectory 2 or 3."""
TRAJECTORIES = (1, 2, 3)


def run_set(name: str, train: Sequence[Any], cfg: TuneConfig, work: Path, command: Sequence[str]) -> dict:
    """One engine run on ``train``: its best.json (every restart's best gains and search value)."""
    result = tune_set(name, 1, cfg.replace(train=tuple(train)), work, command, log=lambda *_: None)
    return result.best


def evaluate(name: str, cfg: TuneConfig, restart_gains: np.ndarray, paper: np.ndarray,
             seeds: Sequence[int]) -> dict[str, dict[str, np.ndarray]]:
    """Per trajectory: err2 and the tuning objective's lane cost, (R + 1, S) (the restarts, then
    the paper's gains), err2 ``nan`` where a seed failed; one batched call per trajectory."""
    G = np.vstack([restart_gains, paper[None]])
    S = len(seeds)
    out = {}
    for traj in TRAJECTORIES:
        setting = make_setting(name, traj, cfg, core=cfg.report_core)
        m = setting.evaluate(np.repeat(G, S, axis=0), np.tile(np.asarray(seeds, dtype=np.int64), len(G)))
        err2 = np.where(np.asarray(m["failed"], dtype=bool), np.nan, np.asarray(m["err2"], dtype=float))
        cost = lane_costs(m, cfg.T, cfg.objective)
        out[str(traj)] = {"err2": err2.reshape(len(G), S), "objective": np.asarray(cost).reshape(len(G), S)}
    return out


def verdicts(values: Mapping[str, Mapping[str, np.ndarray]], search: Sequence[float]) -> dict[str, Any]:
    """Per metric and trajectory: the winner's point ratio to the paper's gains and its 95 %
    interval; per metric the verdict (upper ends <= 1 on every trajectory) and the worst upper end."""
    tuning = np.asarray(search, dtype=float)
    winner = int(np.argmin(tuning))
    out: dict[str, Any] = {}
    for metric in ("err2", "objective"):
        per: dict[str, Any] = {}
        for traj, v in values.items():
            x = v[metric]
            restarts, paper = x[:-1], x[-1]
            lo, hi = ratio_interval(restarts, tuning, paper)
            tuned, ref = float(seed_mean(restarts[winner])), float(seed_mean(paper))
            per[traj] = {"ratio": tuned / ref, "low": lo, "high": hi, "tuned_mean": tuned, "paper_mean": ref}
        worst = max((p["high"] for p in per.values()), key=lambda h: -math.inf if math.isnan(h) else h)
        out[metric] = {"trajectories": per, "no_worse_on_all": bool(worst <= 1.0), "worst_high": worst}
    return out


def run_controller(name: str, cfg: TuneConfig, work: Path, seeds: Sequence[int], command: Sequence[str],
                   log: Any = print) -> dict[str, Any]:
    """Every training set of one controller: the run, the evaluation, the verdicts."""
    from capri_gym.controllers import get_controller

    spec = get_controller(name).spec
    paper = spec.paper_values(1)
    out: dict[str, Any] = {}
    for label, train in SETS.items():
        t0 = time.monotonic()
        best = run_set(name, train, cfg, work, command)
        block = best["restarts"]
        gains = np.array([[g[n] for n in spec.names] for g in block["best_gains"]])
        search = block["search"]["values"]
        values = evaluate(name, cfg, gains, paper, seeds)
        out[label] = {"train": [str(t) for t in train], "verdicts": _tagged(verdicts(values, search)),
                      "winner": int(np.argmin(search)), "search": search,
                      "gains": block["best_gains"], "run_id": best["run_id"],
                      "trials_per_restart": cfg.trials, "restarts": len(search),
                      "values": {t: {k: v.tolist() for k, v in d.items()} for t, d in values.items()},
                      "wall_s": time.monotonic() - t0}
        v = out[label]["verdicts"]["err2"]
        log(f"{name} {label}: {out[label]['wall_s']:.0f} s; err2 ratio upper ends "
            + ", ".join(f"t{t} {_fmt(p['high'])}" for t, p in v["trajectories"].items()))
    return out


def report(data: Mapping[str, Any], out: Path) -> Path:
    """``held_out.md`` and ``held_out.png`` from ``held_out.json``'s data."""
    lines = [
        "# The transfer answer in err2, with intervals",
        "",
        __doc__.split("\n\n", 1)[1].strip(),
        "",
        f"Command: `{data['command']}`. Budget: {data['settings']['trials']} trials per restart, "
        f"{data['restarts_note']}; {data['settings']['seeds']} tuning seeds; evaluation seeds "
        f"{data['eval_seeds'][0]}-{data['eval_seeds'][-1]} (no run saw them). Wall time "
        f"{data['wall_s'] / 60:.1f} min on this machine ({_threads_text(data)}, shared with other jobs).",
        "",
    ]
    for metric, what in (("err2", "err2 (the paper's tracking measure)"),
                         ("objective", "the tuning objective")):
        rows = [["controller", "trained on", *(f"traj {t}" for t in TRAJECTORIES), "no worse on 1-3"]]
        for name, sets in data["controllers"].items():
            for label, s in sets.items():
                v = s["verdicts"][metric]
                verdict = ("**yes**" if v["no_worse_on_all"]
                           else f"no (worst upper end {_fmt(v['worst_high'])})")
                rows.append([name.upper(), label, *(_cell(p) for p in v["trajectories"].values()), verdict])
        lines += [f"## Ratio of {what}: tuned / paper:1 (point [95 % interval])", "",
                  markdown_table(rows), ""]
    lines += _answer(data) + ["![ratios](held_out.png)", ""]
    _plot(data, out / "held_out.png")
    path = out / "held_out.md"
    path.write_text("\n".join(lines))
    return path


def _answer(data: Mapping[str, Any]) -> list[str]:
    out = ["## Answer", ""]
    for name, sets in data["controllers"].items():
        good = [label for label, s in sets.items() if s["verdicts"]["err2"]["no_worse_on_all"]]
        if good:
            out.append(f"- {name.upper()}: trained on {', '.join(good)}, no worse than the paper's "
                       "trajectory-1 gains in err2 on trajectories 1-3 at the intervals' upper ends.")
        else:
            best = min(sets, key=lambda k: _number(sets[k]["verdicts"]["err2"]["worst_high"]))
            out.append(f"- {name.upper()}: no training set is; the closest, {best}, misses with a worst "
                       f"upper end of {_fmt(sets[best]['verdicts']['err2']['worst_high'])} (1 = as good "
                       "as the paper's gains).")
    return out + [""]


def _fmt(x: float | str | None) -> str:
    """A ratio for the tables: ``fails`` where the tuned gains fail (``inf``; JSON's null of a
    file written before the tags), ``x`` where the paper's gains fail (``nan``)."""
    if x is None or x == "inf" or (isinstance(x, float) and math.isinf(x)):
        return "fails"
    if x == "nan" or (isinstance(x, float) and math.isnan(x)):
        return "x"
    return f"{float(x):.3g}"


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _threads_text(data: Mapping[str, Any]) -> str:
    n = data.get("numba_threads")
    return "2 cores; threads not recorded by this run" if n is None else f"{n} numba thread(s)"


def _number(x: Any) -> float:
    return math.inf if x is None or x in ("inf", "nan") else float(x)


def _tagged(x: Any) -> Any:
    """Non-finite floats as the strings ``inf``/``nan`` (JSON has no such numbers)."""
    if isinstance(x, dict):
        return {k: _tagged(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return "nan" if math.isnan(x) else "inf"
    return x


def _cell(p: Mapping[str, float]) -> str:
    return f"{_fmt(p['ratio'])} [{_fmt(p['low'])}, {_fmt(p['high'])}]"


def _plot(data: Mapping[str, Any], path: Path) -> None:
    plt = pyplot()
    names = list(data["controllers"])
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6), squeeze=False, sharey=True)
    for ax, name in zip(axes[0], names):
        sets = data["controllers"][name]
        for i, (label, s) in enumerate(sets.items()):
            tr = s["verdicts"]["err2"]["trajectories"]
            x = np.arange(len(tr)) + (i - (len(sets) - 1) / 2) * 0.22
            mid = [min(_number(p["ratio"]), 1e3) for p in tr.values()]
            lo = [min(_number(p["low"]), 1e3) for p in tr.values()]
            hi = [min(_number(p["high"]), 1e3) for p in tr.values()]
            ax.errorbar(x, mid, yerr=[np.subtract(mid, lo), np.subtract(hi, mid)], fmt="o", ms=4, capsize=3,
                        label=label)
        ax.axhline(1.0, color="0.4", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xticks(range(3), [f"traj {t}" for t in TRAJECTORIES])
        ax.set_title(name.upper())
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("err2 tuned / err2 paper:1 (log; clipped at 1e3)")
    axes[0][-1].legend(fontsize=7, title="trained on", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sets and write ``--out``."""
    p = argparse.ArgumentParser(prog="python -m tuning.experiments.transfer_answer.held_out",
                                description=__doc__.splitlines()[0])
    p.add_argument("--controllers", default="sli,spb,c3,c4")
    p.add_argument("--trials", type=int, default=192, help="trials per restart (default 192)")
    p.add_argument("--seeds", type=int, default=2, help="tuning seeds (default 2)")
    p.add_argument("--eval-seed", type=int, default=100)
    p.add_argument("--eval-seeds", type=int, default=8)
    p.add_argument("--T", type=float, default=20.0, help="episode length (s); shorter only for a smoke run")
    p.add_argument("--work", default="results/tuning/transfer/runs")
    p.add_argument("--out", default="results/tuning/transfer")
    p.add_argument("--report-only", action="store_true", help="rewrite held_out.md/png from held_out.json")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.report_only:
        report(json.loads((out / "held_out.json").read_text()), out)
        return 0
    argv = sys.argv[1:] if argv is None else list(argv)
    command = ["python", "-m", "tuning.experiments.transfer_answer.held_out", *argv]
    cfg = load_tune_config().replace(trials=args.trials, seeds=args.seeds, T=args.T, transfer_trajectories=(),
                                     test=(), plots=False, progress=False)
    seeds = tuple(range(args.eval_seed, args.eval_seed + args.eval_seeds))
    clash = set(seeds) & (set(cfg.seed_list) | set(cfg.held_out_seeds))
    if clash:
        raise SystemExit(f"--eval-seed {args.eval_seed}: seeds {sorted(clash)} are tuning or spread seeds")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    data: dict[str, Any] = {"command": shlex.join(command), "settings": vars(args), "tune": cfg.to_dict(),
                            "numba_threads": _threads(),
                            "eval_seeds": list(seeds), "controllers": {},
                            "restarts_note": f"{cfg.restarts} restarts"
                            + "".join(f", {c}: {r}" for c, r in cfg.restarts_for.items())}
    for name in args.controllers.split(","):
        data["controllers"][name] = run_controller(name, cfg, Path(args.work), seeds, command)
        data["wall_s"] = time.monotonic() - t0
        data["provenance"] = provenance(seeds=list(seeds))
        write_json(out / "held_out.json", data)  # after every controller: a partial answer survives
    report(data, out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
