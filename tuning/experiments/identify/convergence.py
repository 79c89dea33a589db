"""Convergence of the identification's search: the best loss so far against trials, over
restarts, per sampler; the budget of ``fit.trials`` by the tuner's rule (doubling gains < 2 %).

The search is the joint fit's (:func:`tuning.experiments.identify.fit.search`, label
``joint``): the same studies, in the same ``study.db``, so the joint fit of a budget B (a
multiple of the batch, at least 64 with the study file's batch of 16) reads the first B trials
of these studies and runs nothing again (see :func:`~tuning.experiments.identify.fit.search`
for why they are the trials a search of budget B runs).

Usage::

    python -m tuning.experiments.identify.convergence --samplers tpe cma --restarts 5 --trials 768

writes ``results/studies/identify/convergence/`` (README.md, convergence.json, curves.csv,
convergence.png; ``--out DIR`` elsewhere, ``--merge DIR ...`` joins runs of one sampler each).
``fit.sampler`` and ``fit.trials`` of ``configs/studies/identify.yaml`` are meant to follow
the rule's sampler and budget; the identification's report says whether they do.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from capri_gym.provenance import provenance, write_json
from tuning.experiments.convergence import GAIN, _plot, best_so_far, budget_rule, checkpoint_stats, defaults
from tuning.experiments.identify.fit import objective_for, search, table_cells
from tuning.experiments.identify.search import loss_at
from tuning.experiments.identify.study import Evaluator, IdentifySpec, parse_identify, target_view

__all__ = ["run", "write", "read", "budget_record", "main"]

STUDY_FILE = Path("configs/studies/identify.yaml")
LABEL = "identify"
"""The curves' name in the shared plot and the defaults (the tuner's are per controller)."""


def load_spec(path: Path = STUDY_FILE) -> IdentifySpec:
    """The identification study file as a validated spec."""
    return parse_identify(yaml.safe_load(path.read_text()), path.stem)


def run(spec: IdentifySpec, sampler: str, restarts: int, trials: int, out: Path, progress: bool = True
        ) -> dict[str, Any]:
    """``restarts`` x ``trials`` of the joint fit's search with ``sampler``: the curves (best so
    far on the fit seeds, trial order) and each restart's best on the report seeds."""
    spec = dataclasses.replace(spec, sampler=sampler)
    ev = Evaluator(spec, out / ".cache")
    target = target_view(spec, ev)
    cells, _ = table_cells(spec, target)
    obj = objective_for(spec, ev, target, cells)
    t0 = time.perf_counter()
    runs = search(spec, obj, out / "study.db", "joint", restarts, trials, progress)
    wall = time.perf_counter() - t0
    c = best_so_far([[t["loss"] for t in sorted(r, key=lambda t: t["number"])] for r in runs])
    finals = [min(r, key=lambda t: t["loss"]) for r in runs]
    held = np.array(loss_at(obj, [np.array(t["vector"]) for t in finals], spec.check_seeds))
    return {
        "controller": LABEL, "sampler": sampler, "restarts": restarts, "trials": int(c.shape[1]),
        "wall_s": wall, "curves": c.tolist(), "checkpoints": checkpoint_stats(c),
        "held_out": {"values": held.tolist(), "min": float(held.min()), "median": float(np.median(held)),
                     "max": float(held.max()), "max_over_min": float(held.max() / held.min())},
        "final_points": [obj.space.params(np.array(t["vector"])) for t in finals],
        "budget": budget_rule(c),
    }


def _readme(results: Sequence[dict[str, Any]], spec: IdentifySpec, command: str) -> str:
    d = defaults(results)[LABEL]
    rows = []
    for r in results:
        cps = "; ".join(f"{n}: {v['median']:.3g} [{v['min']:.3g}, {v['max']:.3g}]"
                        for n, v in r["checkpoints"].items() if int(n) in (64, 128, 256, 512, 768, 1024))
        h = r["held_out"]
        end = np.asarray(r["curves"])[:, -1]
        near = int(np.sum(end <= 1.05 * end.min()))
        rows.append(f"| {r['sampler']} | {r['restarts']} x {r['trials']} | {cps} | {r['budget']} | "
                    f"{near} of {len(end)} | "
                    f"{h['min']:.3g} / {h['median']:.3g} / {h['max']:.3g} | {r['wall_s'] / 60:.0f} |")
    verdict = (f"converged by the rule at {d['budget']} trials per restart" if d["converged"] else
               f"**not converged** by the rule within {d['budget']} trials per restart")
    return "\n".join([
        "# Convergence of the identification's search", "",
        f"    {command}", "",
        f"The joint fit of `{STUDY_FILE}` (9 knobs and the registers as categorical knobs, every "
        f"column of Tables 1-2, fit seeds {list(spec.seeds)}, batches of {spec.batch_size}), each "
        "restart with its own sampler seed, starting from the default point. Best so far is the "
        f"loss (decades^2) on the fit seeds; the finals are each restart's best on the report seeds "
        f"{list(spec.check_seeds)}.", "",
        f"Budget rule (the tuner's, `tuning/experiments/convergence.py`): the smallest n of 16, 24, "
        f"32, 48, 64, ... from which doubling, and every further doubling measured, lowers the "
        f"median best by less than {100 * GAIN:g} %.", "",
        "| sampler | restarts x trials | best so far at 64 / 128 / 256 / 512 / 768 (median [min, max]) | "
        "budget by the rule | restarts within 5 % of the best at the end | finals on the report seeds: "
        "min / median / max | wall (min) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows, "",
        "The rule reads the median; the restarts themselves end in different basins (the column "
        "before the finals), which is why the study judges its verdicts per restart as well.", "",
        f"**The default this gives** (`fit.sampler`, `fit.trials` in `{STUDY_FILE}`): "
        f"{d['sampler']}, {d['budget']} trials per restart, {verdict}; median best at the end: "
        + ", ".join(f"{s} {v:.3g}" for s, v in d["median_end"].items()) + ".", "",
        "![curves](convergence.png)", "",
    ])


def write(out: Path, results: Sequence[dict[str, Any]], spec: IdentifySpec, command: str,
          measured: Sequence[dict[str, Any]] | None = None) -> None:
    """convergence.json, curves.csv, convergence.png and README.md in ``out``; ``measured``:
    the provenance of the runs a merge joins (their commits, not the merge's)."""
    out.mkdir(parents=True, exist_ok=True)
    summary = [{k: v for k, v in r.items() if k != "curves"} for r in results]
    prov = provenance(seeds=list(spec.seeds))
    write_json(out / "convergence.json", {
        "results": summary, "rule": {"gain": GAIN, "first": 16}, "defaults": defaults(results),
        "study_file": str(STUDY_FILE), "command": command,
        "provenance": measured[0] if measured else prov, "measured_by": list(measured or [prov]),
        "written_by": prov})
    with (out / "curves.csv").open("w") as fh:
        fh.write("sampler,restart,trials,best_so_far\n")
        for r in results:
            for i, row in enumerate(r["curves"]):
                fh.writelines(f"{r['sampler']},{i},{n + 1},{v!r}\n" for n, v in enumerate(row))
    _plot(results, out / "convergence.png", "best loss so far (decades^2)")
    (out / "README.md").write_text(_readme(results, spec, command))


def read(out: Path) -> list[dict[str, Any]]:
    """The results written by :func:`write` in ``out``, curves included."""
    data = json.loads((out / "convergence.json").read_text())
    rows: dict[str, dict[int, list[float]]] = {}
    with (out / "curves.csv").open() as fh:
        next(fh)
        for line in fh:
            s, r, _, v = line.strip().split(",")
            rows.setdefault(s, {}).setdefault(int(r), []).append(float(v))
    return [{**r, "curves": [v for _, v in sorted(rows[r["sampler"]].items())]} for r in data["results"]]


def budget_record(study_dir: Path, spec: IdentifySpec) -> dict[str, Any] | None:
    """What the convergence curves in ``<study_dir>/convergence`` say about the study's budget
    (``None`` when they were not measured): the rule's sampler and budget, and whether the
    study file's ``fit.sampler`` and ``fit.trials`` follow them."""
    path = study_dir / "convergence" / "convergence.json"
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    d = data["defaults"][LABEL]
    runs = {r["sampler"]: {"restarts": r["restarts"], "trials": r["trials"], "budget": r["budget"],
                           "median_end": d["median_end"].get(r["sampler"])} for r in data["results"]}
    return {"sampler": d["sampler"], "budget": d["budget"], "converged": d["converged"], "runs": runs,
            "gain": data["rule"]["gain"],
            "follows": spec.sampler == d["sampler"] and spec.trials == d["budget"]}


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m tuning.experiments.identify.convergence",
                                description=__doc__.splitlines()[0])
    p.add_argument("--samplers", nargs="+", default=["tpe", "cma"], choices=["tpe", "cma", "random"])
    p.add_argument("--restarts", type=int, default=5)
    p.add_argument("--trials", type=int, default=768)
    p.add_argument("--study-dir", default="results/studies/identify",
                   help="where the joint fit's study.db lives (default: the study's)")
    p.add_argument("--out", default=None, help="default: <study-dir>/convergence")
    p.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                   help="write --out from the results in these folders (runs nothing)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    study_dir = Path(args.study_dir)
    out = Path(args.out) if args.out else study_dir / "convergence"
    argv = sys.argv[1:] if argv is None else argv
    if args.merge:
        results = [r for d in args.merge for r in read(Path(d))]
        data = [json.loads((Path(d) / "convergence.json").read_text()) for d in args.merge]
        write(out, results, load_spec(), "; ".join(x["command"] for x in data),
              [x["provenance"] for x in data])
        return 0
    if args.restarts < 2 or args.trials < 32:
        p.error(f"--restarts {args.restarts} --trials {args.trials}: a curve needs >= 2 restarts and "
                ">= 32 trials")
    spec = load_spec()
    results = []
    for sampler in args.samplers:
        r = run(spec, sampler, args.restarts, args.trials, study_dir, not args.no_progress)
        results.append(r)
        print(f"{sampler}: budget {r['budget']}, median best at the end "
              f"{np.median(np.array(r['curves'])[:, -1]):.4g}, {r['wall_s'] / 60:.1f} min", flush=True)
    command = " ".join(["python -m tuning.experiments.identify.convergence", *argv])
    write(out, results, spec, command)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
