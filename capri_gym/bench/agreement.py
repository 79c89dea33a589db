"""The fast trig mode against the exact one on the rows of capri-artefacts.md 7.4 (case (c)).

``python -m capri_gym.bench.agreement [--seeds 32] [--out results/core]`` runs, for every
controller and every distinct column of the err2 table of section 7.4 (trajectory 1 with gains
1, trajectory 2 with gains 2 and 1, trajectory 3 with gains 3 and 1), seeds 0 .. N-1 on the
paper artefacts through the lane-vector core in both trig modes, and judges each metric: the
mean over the seeds that ran in both modes agrees when it is within 2 % of exact or within two
standard errors of the per-seed difference, whichever is larger; failure counts must be equal.
Writes ``agreement.json`` and ``agreement.md`` with their provenance.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS = ((1, "paper"), (2, "paper"), (2, "paper:1"), (3, "paper"), (3, "paper:1"))
"""(trajectory, gains) of the distinct columns of the section-7.4 tables."""
METRICS = ("err1", "err2", "ic_rms2", "chattering2", "hf_rms2")


def _judge(exact: np.ndarray, fast: np.ndarray) -> dict[str, Any]:
    """Mean of each mode over the lanes finite in both, and whether they agree."""
    ok = np.isfinite(exact) & np.isfinite(fast)
    if not ok.any():
        return {"n": 0, "agree": True}
    e, f = exact[ok], fast[ok]
    diff = f - e
    se = float(np.std(diff, ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else 0.0
    tol = max(0.02 * abs(float(np.mean(e))), 2.0 * se)
    return {"n": int(ok.sum()), "exact": float(np.mean(e)), "fast": float(np.mean(f)),
            "rel": float(np.mean(f) / np.mean(e) - 1.0) if np.mean(e) != 0 else 0.0,
            "tol": tol, "agree": bool(abs(float(np.mean(diff))) <= tol)}


def run(seeds: int = 32) -> dict[str, Any]:
    """Every (controller, column) in both trig modes; returns the JSON-ready comparison."""
    from capri_gym.controllers import reported_controllers
    from capri_gym.rollout import rollout_batch

    rows = []
    for c in reported_controllers() + ("c2",):
        for traj, gains in COLUMNS:
            runs = {core: rollout_batch(c, gains, traj=traj, seeds=np.arange(seeds),
                                        artefacts="paper", core=core)
                    for core in ("exact", "fast")}
            m = {core: r.metrics for core, r in runs.items()}
            failed = {core: int(np.sum(m[core]["failed"])) for core in m}
            row = {"controller": c, "traj": traj, "gains": gains, "failed": failed,
                   "failures_equal": failed["exact"] == failed["fast"],
                   "metrics": {k: _judge(np.where(m["exact"]["failed"], np.nan, m["exact"][k]),
                                         np.where(m["fast"]["failed"], np.nan, m["fast"][k]))
                               for k in METRICS}}
            row["agree"] = row["failures_equal"] and all(v["agree"] for v in row["metrics"].values())
            rows.append(row)
            print(f"{c} traj {traj} gains {gains}: failed {failed['exact']}/{seeds} exact, "
                  f"{failed['fast']}/{seeds} fast; agree {row['agree']}", flush=True)
    return {"seeds": seeds, "rows": rows, "agree": sum(r["agree"] for r in rows), "of": len(rows)}


def _fmt(d: dict[str, Any], k: str) -> str:
    return f"{d[k]:.4g}" if k in d else "-"


def markdown(res: dict[str, Any]) -> str:
    """The comparison as a markdown table (err2 and chattering shown; every metric judged)."""
    lines = ["# Fast trig against exact, capri-artefacts.md 7.4 rows (paper artefacts)", "",
             f"Seeds 0-{res['seeds'] - 1}. A metric agrees when its mean over the seeds that ran in "
             "both modes is within max(2 % of exact, 2 standard errors of the per-seed difference); "
             f"failure counts must be equal. **{res['agree']}/{res['of']} rows agree.**", "",
             "| controller | traj | gains | failed exact / fast | err2 exact | err2 fast | "
             "chattering2 exact | chattering2 fast | metrics agreeing | row |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["rows"]:
        e2, ch = r["metrics"]["err2"], r["metrics"]["chattering2"]
        n_ok = sum(v["agree"] for v in r["metrics"].values())
        lines.append(f"| {r['controller']} | {r['traj']} | {r['gains']} | {r['failed']['exact']} / "
                     f"{r['failed']['fast']} | {_fmt(e2, 'exact')} | {_fmt(e2, 'fast')} | "
                     f"{_fmt(ch, 'exact')} | {_fmt(ch, 'fast')} | {n_ok}/{len(r['metrics'])} | "
                     f"{'agrees' if r['agree'] else 'DIFFERS'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    """Command line: run, print, write the JSON and markdown reports."""
    from capri_gym.provenance import provenance

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--out", type=Path, default=Path("results/core"))
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error(f"--seeds must be >= 2 (standard errors), got {args.seeds}")
    res = run(args.seeds)
    res["provenance"] = provenance(command="python -m capri_gym.bench.agreement", seeds=args.seeds,
                                   artefacts="paper", gains=[g for _, g in COLUMNS],
                                   cores=["exact", "fast"])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "agreement.json").write_text(json.dumps(res, indent=2))
    (args.out / "agreement.md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
