"""Does a tuning run give the same answer when rerun? The same command with other sampler seeds.

``python -m tuning.experiments.repeat --controller sli --traj 1 --sampler-seeds 1 2 3 4 5 [tune options]``
runs ``tune`` (its defaults, plus the options given) once per sampler seed into a scratch
results root and tabulates each run's best objective on the held-out noise seeds, its gains,
its wall time, and max/min over the runs: the spread a user who runs the command once should
expect. ``--controller all`` does it for every controller. ``--md FILE`` writes the table, and
``--report-only JSON`` rewrites it from a committed ``--json`` file.

Five runs agreeing is five draws. The report therefore also pools every restart of every run:
a restart *misses* when its best is more than 5 % above the best any restart found. From the
pooled count k/n it gives the miss rate p with its 95 % Clopper-Pearson interval, and the
chance that all R restarts of one run miss (p^R, at the point estimate and at the interval's
upper end): how often a user's single run lands in a worse basin.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.cli import main as capri_main
from capri_gym.controllers import controller_names

__all__ = ["repeat", "main"]


def repeat(controller: str, seeds: Sequence[int], extra: Sequence[str], root: Path) -> dict[str, Any]:
    """``tune`` once per sampler seed; held-out objectives, gains and wall times."""
    runs = []
    for s in seeds:
        out = root / f"seed{s}"
        argv = ["tune", "--controller", controller, "--sampler-seed", str(s), "--out", str(out),
                "--no-plots", "--no-progress", "--transfer", "1", *extra]
        t0 = time.perf_counter()
        code = capri_main(argv)
        wall = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f"tune {' '.join(argv[1:])} exited with {code}: no result to tabulate")
        (best_file,) = out.glob(f"{controller}/*/*/best.json")
        b = json.loads(best_file.read_text())
        runs.append({"sampler_seed": s, "exit": code, "wall_s": wall, "held_out": b["held_out"]["objective"],
                     "search": b["objective"], "gains": b["gains"], "n_complete": b["n_complete"],
                     "restart_spread": (b.get("restarts") or {}).get("held_out"), "run_id": b["run_id"]})
    h = np.array([r["held_out"] for r in runs])
    return {"controller": controller, "runs": runs, "held_out": {"min": float(h.min()), "max": float(h.max()),
                                                                "median": float(np.median(h)),
                                                                "max_over_min": float(h.max() / h.min())},
            "wall_s_median": float(np.median([r["wall_s"] for r in runs]))}


MISS = 1.05
"""A restart misses when its held-out best is above this times the best of every restart."""


def misses(result: dict[str, Any]) -> dict[str, Any]:
    """Pooled over the runs' restarts: misses k of n, the rate with its 95 % Clopper-Pearson
    interval, and the chance that all R restarts of a run miss (point and upper end)."""
    from scipy.stats import beta

    values = [v for run in result["runs"] for v in run["restart_spread"]["values"]]
    restarts = len(result["runs"][0]["restart_spread"]["values"])
    n, k = len(values), sum(v > MISS * min(values) for v in values)
    low = float(beta.ppf(0.025, k, n - k + 1)) if k else 0.0
    high = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return {"k": k, "n": n, "restarts": restarts, "rate": k / n, "interval": [low, high],
            "all_miss": (k / n) ** restarts, "all_miss_high": high ** restarts}


def _table(results: Sequence[dict[str, Any]], command: str) -> str:
    lines = ["# The same tuning command, other sampler seeds", "", f"    {command}", "",
             "| controller | held-out objective per sampler seed | min / median / max | max/min | "
             "wall (s, median) | gains' range (max/min) | restarts that miss (> 5 % above the best) | "
             "all of a run's restarts miss |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        per = ", ".join(f"{x['sampler_seed']}: {x['held_out']:.4g}" for x in r["runs"])
        names = list(r["runs"][0]["gains"])
        g = {n: [x["gains"][n] for x in r["runs"]] for n in names}
        rng = ", ".join(f"{n} {max(v) / min(v):.2f}" for n, v in g.items())
        h = r["held_out"]
        m = misses(r)
        lines.append(f"| {r['controller']} | {per} | {h['min']:.4g} / {h['median']:.4g} / {h['max']:.4g} | "
                     f"{h['max_over_min']:.3f} | {r['wall_s_median']:.0f} | {rng} | {m['k']}/{m['n']}: "
                     f"{m['rate']:.2f} [{m['interval'][0]:.2f}, {m['interval'][1]:.2f}] | "
                     f"{m['all_miss']:.2g} (up to {m['all_miss_high']:.2g}) |")
    lines += ["", "Misses pool every restart of every run (each restart has its own sampler seed); the "
              "interval is 95 % Clopper-Pearson, and 'all of a run's restarts miss' is rate^R at the point "
              "estimate and at the interval's upper end. Wall times are as measured on a shared 2-core "
              "machine (the runs of `repeat_all` ran beside the test suite)."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m tuning.experiments.repeat",
                                description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="sli")
    p.add_argument("--sampler-seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    p.add_argument("--md", default=None, metavar="FILE")
    p.add_argument("--json", default=None, metavar="FILE")
    p.add_argument("--report-only", default=None, metavar="JSON",
                   help="rewrite --md from a --json file of an earlier run")
    args, extra = p.parse_known_args(argv)
    if args.report_only:
        data = json.loads(Path(args.report_only).read_text())
        Path(args.md or Path(args.report_only).with_suffix(".md")).write_text(
            _table(data["results"], data["command"]))
        return 0
    names = list(controller_names()) if args.controller == "all" else [args.controller]
    results = []
    with tempfile.TemporaryDirectory(prefix="capri-repeat-") as tmp:
        for name in names:
            r = repeat(name, args.sampler_seeds, extra, Path(tmp) / name)
            results.append(r)
            h = r["held_out"]
            print(f"{name}: held-out {h['min']:.4g} / {h['median']:.4g} / {h['max']:.4g}, max/min "
                  f"{h['max_over_min']:.3f}, {r['wall_s_median']:.0f} s per run", flush=True)
    command = " ".join(["python -m tuning.experiments.repeat", *(sys.argv[1:] if argv is None else argv)])
    if args.md:
        Path(args.md).parent.mkdir(parents=True, exist_ok=True)
        Path(args.md).write_text(_table(results, command))
    if args.json:
        from capri_gym.provenance import provenance, write_json

        write_json(Path(args.json), {"command": command, "results": results, "provenance": provenance()})
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
