"""Convergence of the tuning engine: best-so-far against trials, over restarts, per controller.

``python -m tuning.experiments.convergence [CONTROLLER ...] --samplers tpe cma --restarts 5 --trials 512``
tunes each controller on trajectory 1 (the main job's problem: paper profile, 4 noise seeds,
20 s) with R independent restarts of each sampler, through the engine, and writes to
``--out`` (default ``results/tuning/convergence``):

- ``curves.csv``: controller, sampler, restart, trials, best so far (search seeds and core);
- ``convergence.json``: per controller and sampler, the best so far at 16, 32, 64, ... trials
  (median, min and max over the restarts), every restart's final best on held-out seeds on
  the reporting core, and the budget rule's answer;
- ``convergence.png``: one panel per controller, median and range band per sampler;
- ``README.md``: the table and the rule.

The budget rule: the default budget of a controller is the smallest trial count n of the
half-octave grid 16, 24, 32, 48, ... from which doubling, and every further doubling
measured, lowers the median
best-so-far by less than 2 % in all (the median at the end of the curves within 2 % of the
median at n, n at most half the curves' length); a sampler whose curves never meet it within
the run says so (``None``). ``--report-only`` recomputes the tables, the rule and the figure
from the committed ``curves.csv`` and ``convergence.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from capri_gym.controllers import controller_names, get_controller
from capri_gym.provenance import provenance, write_json
from tuning.config import TuneConfig
from tuning.engine import Budget, Job, prepare_restarts, run_job
from tuning.objective import Objective
from tuning.space import SearchSpace
from tuning.tune import make_setting, paper_gains, stage1_gains

__all__ = ["curves", "best_so_far", "checkpoints", "checkpoint_stats", "budget_rule", "run", "main"]

GAIN = 0.02
"""Doubling the budget must lower the median best by less than this (2 %)."""


def curves(studies: Sequence[optuna.Study]) -> np.ndarray:
    """(R, N) best so far of each restart after 1 .. N trials (in evaluation order)."""
    return best_so_far([[t.value for t in s.get_trials(deepcopy=False)
                         if t.state == optuna.trial.TrialState.COMPLETE] for s in studies])


def best_so_far(values: Sequence[Sequence[float]]) -> np.ndarray:
    """(R, N) running minimum of each restart's values (in evaluation order), cut to the
    shortest restart's N."""
    rows = [np.minimum.accumulate(np.asarray(v, dtype=float)) for v in values]
    n = min(len(r) for r in rows)
    return np.array([r[:n] for r in rows])


def checkpoints(n: int, first: int = 16) -> list[int]:
    """The half-octave grid 16, 24, 32, 48, 64, 96, ... up to ``n``."""
    out, k = [], first
    while k <= n:
        out.append(k)
        if k * 3 // 2 <= n:
            out.append(k * 3 // 2)
        k *= 2
    return out


def budget_rule(c: np.ndarray, first: int = 16, gain: float = GAIN) -> int | None:
    """The smallest n of the half-octave grid (:func:`checkpoints`) from which doubling, and
    every further doubling
    the curves measured, lowers the median best by less than ``gain`` in all: the median at
    the curves' end is more than ``1 - gain`` of the median at n, n at most half the curves
    (``None``: not reached). A plateau followed by a later drop does not count as converged."""
    med = np.median(c, axis=0)
    for n in checkpoints(c.shape[1] // 2, first):
        if med[-1] > (1 - gain) * med[n - 1]:
            return n
    return None


def checkpoint_stats(c: np.ndarray) -> dict[str, dict[str, float]]:
    """{n: median, min and max over the restarts of the best after n trials} on the grid."""
    return {str(n): {"median": float(np.median(c[:, n - 1])), "min": float(c[:, n - 1].min()),
                     "max": float(c[:, n - 1].max())} for n in checkpoints(c.shape[1])}


def defaults(results: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per controller, the sampler the curves favour (the lower median best at the curves'
    end) and its budget by the rule; a curve that never meets the rule gets its own length,
    marked ``converged: False``. ``configs/tuning.yaml`` holds these (a test compares them)."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r["controller"] for r in results):
        rs = [r for r in results if r["controller"] == name]
        best = min(rs, key=lambda r: float(np.median(np.asarray(r["curves"])[:, -1])))
        out[name] = {"sampler": best["sampler"], "budget": best["budget"] or best["trials"],
                     "converged": best["budget"] is not None,
                     "median_end": {r["sampler"]: float(np.median(np.asarray(r["curves"])[:, -1]))
                                    for r in rs}}
    return out


def _problem(controller: str, cfg: TuneConfig) -> tuple[Objective, Objective, SearchSpace, list]:
    setting = make_setting(controller, 1, cfg)
    ctrl = setting.controller
    space = SearchSpace.from_spec(ctrl.spec, cfg.bounds.get(ctrl.name))
    stage1, _ = stage1_gains(ctrl, cfg, space)
    label, paper = paper_gains(ctrl, 1)
    search = Objective(setting.evaluate, cfg.seed_list, cfg.T, cfg.objective)
    held = Objective(setting.with_core(cfg.report_core).evaluate, cfg.held_out_seeds, cfg.T, cfg.objective)
    return search, held, space, [*stage1, (label, paper)]


def run(controller: str, sampler: str, cfg: TuneConfig) -> dict[str, Any]:
    """R restarts of ``sampler`` on ``controller``, trajectory 1: curves and held-out finals."""
    cfg = cfg.replace(sampler=sampler)
    search, held, space, initial = _problem(controller, cfg)
    storage = optuna.storages.InMemoryStorage()
    name = f"convergence-{controller}-{sampler}"
    prepare_restarts(storage, name, space, initial, 1, cfg.restarts, cfg.startup, cfg.sampler_seed)
    job = Job(search, space, None, name, sampler, cfg.sampler_seed, cfg.batch_size, restarts=cfg.restarts,
              trials=cfg.trials, sigma0=cfg.cma_sigma0)
    t0 = time.perf_counter()
    run_job(job, Budget(cfg.trials), storage=storage)
    wall = time.perf_counter() - t0
    studies = [optuna.load_study(study_name=n, storage=storage) for n in job.study_names()]
    c = curves(studies)
    finals = np.array([space.vector(s.best_trial.params) for s in studies])
    h = held(finals).costs
    return {
        "controller": controller, "sampler": sampler, "restarts": cfg.restarts, "trials": int(c.shape[1]),
        "wall_s": wall, "curves": c.tolist(),
        "checkpoints": checkpoint_stats(c),
        "held_out": {"values": [float(v) for v in h], "min": float(h.min()), "median": float(np.median(h)),
                     "max": float(h.max()), "max_over_min": float(h.max() / h.min())},
        "final_gains": [space.params(g) for g in finals],
        "budget": budget_rule(c),
    }


def _plot(results: Sequence[dict[str, Any]], path: Path, ylabel: str = "best objective so far") -> None:
    from tuning.report import pyplot

    plt = pyplot()
    names = list(dict.fromkeys(r["controller"] for r in results))
    cols = min(4, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names):
        for i, r in enumerate(x for x in results if x["controller"] == name):
            c = np.array(r["curves"])
            n = np.arange(1, c.shape[1] + 1)
            ax.fill_between(n, c.min(axis=0), c.max(axis=0), color=f"C{i}", alpha=0.2)
            ax.plot(n, np.median(c, axis=0), color=f"C{i}", label=f"{r['sampler']} (median, range of "
                                                                  f"{r['restarts']})")
            if r["budget"]:
                ax.axvline(r["budget"], color=f"C{i}", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("trials per restart")
        ax.set_ylabel(ylabel)
        ax.set_title(name.upper())
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _readme(results: Sequence[dict[str, Any]], cfg: TuneConfig, command: str) -> str:
    rows = ["| controller | sampler | trials | best so far at 64 / 128 / 256 / 384 (median [min, max]) | "
            "budget by the rule | held-out final: min / median / max (max/min) | wall (s) |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        cps = "; ".join(f"{n}: {v['median']:.4g} [{v['min']:.4g}, {v['max']:.4g}]"
                        for n, v in r["checkpoints"].items() if int(n) in (64, 128, 256, 384, 512))
        h = r["held_out"]
        rows.append(f"| {r['controller']} | {r['sampler']} | {r['trials']} | {cps} | {r['budget']} | "
                    f"{h['min']:.4g} / {h['median']:.4g} / {h['max']:.4g} ({h['max_over_min']:.3f}) | "
                    f"{r['wall_s']:.0f} |")
    return "\n".join([
        "# Convergence of the tuning engine", "",
        f"    {command}", "",
        f"Each controller tuned on trajectory 1 ({cfg.artefacts} profile, noise seeds {list(cfg.seed_list)}, "
        f"T = {cfg.T:g} s, search core `{cfg.core}`), {results[0]['restarts']} restarts per sampler, each "
        "with its own sampler seed, started from the stage-1 and paper gains. Best so far is on the "
        f"search seeds; the held-out finals are each restart's best gains on seeds "
        f"{list(cfg.held_out_seeds)} on the `{cfg.report_core}` core. CMA-ES random start points per "
        f"restart: {cfg.cma_startup} (`startup_sli/` compares 0 and 16 on SLI with 8 restarts).", "",
        f"Budget rule: the smallest n of 16, 24, 32, 48, 64, ... from which doubling, and every further "
        "doubling "
        f"measured (up to the curves' end), lowers the median best by less than {100 * GAIN:g} % in all.", "",
        *rows, "", "![curves](convergence.png)", "",
        "## The defaults this gives (`configs/tuning.yaml`)", "",
        "The sampler with the lower median best at the curves' end, and its budget by the rule (a "
        "curve that never meets the rule: its length, marked not converged):", "",
        "| controller | sampler | budget (trials per restart) | converged by the rule | "
        "median best at the end |",
        "| --- | --- | --- | --- | --- |",
        *[f"| {c} | {d['sampler']} | {d['budget']} | {'yes' if d['converged'] else '**no**'} | "
          + ", ".join(f"{s} {v:.4g}" for s, v in d["median_end"].items()) + " |"
          for c, d in defaults(results).items()], "",
        "Do these defaults give the same answer when rerun? `repeat_sli.md` and `repeat_all.md`: the "
        "`tune` command on these defaults with sampler seeds 1-5, each run's best on held-out seeds "
        "(`python -m tuning.experiments.repeat --controller sli|all --sampler-seeds 1 2 3 4 5 "
        "--md FILE --json FILE`).",
        "",
        "The median curves above cannot see how often a restart lands in the best basin. C3 is where "
        "they mislead: on 4 restarts its five runs spread 15.5-18.0 (max/min 1.163, `repeat_all.md`), "
        "15 of 20 restarts missing the best by more than 5 %. `repeat_c3.md`: 8 restarts "
        "(`restarts_for: {c3: 8}` in configs/tuning.yaml) give 15.50-15.61 (1.007) at twice the wall "
        "time; `repeat_c3_sigma05.md`: a wider first step (`cma_sigma0: 0.5`) on 4 restarts misses "
        "less often (11/20) but still spreads 1.084, so the default step stays 0.25.",
        "",
    ])


def _write(out: Path, results: Sequence[dict[str, Any]], cfg: TuneConfig, command: str) -> None:
    summary = [{k: v for k, v in r.items() if k != "curves"} for r in results]
    write_json(out / "convergence.json", {"results": summary, "rule": {"gain": GAIN, "first": 16},
                                          "defaults": defaults(results),
                                          "config": cfg.to_dict(), "command": command,
                                          "provenance": provenance(seeds=list(cfg.seed_list))})
    _plot(results, out / "convergence.png")
    (out / "README.md").write_text(_readme(results, cfg, command))


def _report_only(out: Path) -> int:
    data = json.loads((out / "convergence.json").read_text())
    rows: dict[tuple[str, str], dict[int, list[float]]] = {}
    with (out / "curves.csv").open() as fh:
        next(fh)
        for line in fh:
            c, s, r, _, v = line.strip().split(",")
            rows.setdefault((c, s), {}).setdefault(int(r), []).append(float(v))
    results = []
    for r in data["results"]:
        curves_ = np.array([v for _, v in sorted(rows[(r["controller"], r["sampler"])].items())])
        results.append({**r, "curves": curves_.tolist(), "budget": budget_rule(curves_),
                        "checkpoints": checkpoint_stats(curves_)})
    cfg = TuneConfig().replace(**{k: v for k, v in data["config"].items()})
    _plot(results, out / "convergence.png")  # convergence.json keeps the measurement's provenance
    (out / "README.md").write_text(_readme(results, cfg, data["command"]))
    print(f"rewrote {out} from its curves")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m tuning.experiments.convergence",
                                description=__doc__.splitlines()[0])
    p.add_argument("controllers", nargs="*", default=None, help="default: every controller")
    p.add_argument("--samplers", nargs="+", default=["tpe", "cma"])
    p.add_argument("--restarts", type=int, default=5)
    p.add_argument("--trials", type=int, default=512)
    p.add_argument("--core", default="fast")
    p.add_argument("--cma-startup", type=int, default=0)
    p.add_argument("--sampler-seed", type=int, default=0)
    p.add_argument("--out", default="results/tuning/convergence")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the report from the curves.csv and convergence.json in --out")
    args = p.parse_args(argv)
    if args.report_only:
        return _report_only(Path(args.out))
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    names = args.controllers or list(controller_names())
    for n in names:
        get_controller(n)
    cfg = TuneConfig(restarts=args.restarts, trials=args.trials, core=args.core,
                     sampler_seed=args.sampler_seed, cma_startup=args.cma_startup, progress=False,
                     plots=False)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for name in names:
        for sampler in args.samplers:
            r = run(name, sampler, cfg)
            results.append(r)
            h = r["held_out"]
            print(f"{name} {sampler}: budget {r['budget']}, final best on held-out seeds {h['min']:.4g} / "
                  f"{h['median']:.4g} / {h['max']:.4g}, {r['wall_s']:.0f} s", flush=True)
    argv = sys.argv[1:] if argv is None else argv
    command = " ".join(["python -m tuning.experiments.convergence", *argv])
    with (out / "curves.csv").open("w") as fh:
        fh.write("controller,sampler,restart,trials,best_so_far\n")
        for r in results:
            for k, row in enumerate(r["curves"]):
                for n, v in enumerate(row, 1):
                    fh.write(f"{r['controller']},{r['sampler']},{k},{n},{v!r}\n")
    _write(out, results, cfg, command)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
