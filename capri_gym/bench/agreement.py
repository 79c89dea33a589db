"""A core or noise against the exact core on the rows of capri-artefacts.md 7.4 (case (c)).

``python -m capri_gym.bench.agreement [--seeds 32] [--candidate fast] [--out results/core]``
runs, for every controller and every distinct column of the err2 table of section 7.4
(trajectory 1 with gains 1, trajectory 2 with gains 2 and 1, trajectory 3 with gains 3 and
1), seeds 0 .. N-1 on the paper artefacts through the reference (the exact lane core with the
default PCG64 noise, whose bits are the scalar core's) and the candidate, and judges each
metric: the mean over the seeds that ran in both agrees when it is within 2 % of the
reference or within two standard errors of the per-seed difference, whichever is larger.

The candidate is ``CORE`` or ``CORE:NOISE`` (``fast``, the default: the fast trig mode on the
same noise; ``fast:philox``, ``exact:philox``: the counter-based noise of
:mod:`capri_gym.artefacts.philox`, another random sequence). Failure counts: on the same
noise they must be equal; on another noise, whose failures are other random events, they
agree when they differ by at most two standard errors of a difference of two counts,
``2 sqrt(a + b)`` (Poisson). Writes ``agreement.json`` and ``agreement.md`` (``fast``) or
``agreement_<core>_<noise>.json`` / ``.md`` with their provenance.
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


def parse_candidate(text: str) -> tuple[str, str]:
    """``CORE`` or ``CORE:NOISE`` -> (core, noise); a ValueError names the allowed values."""
    from capri_gym.artefacts.philox import NOISES, check_noise
    from capri_gym.sim.tiles import TRIG_MODES

    core, _, noise = text.partition(":")
    if core not in TRIG_MODES:
        raise ValueError(f"candidate core must be one of {TRIG_MODES}, got {core!r} (in {text!r})")
    noise = check_noise(noise or NOISES[0])
    if (core, noise) == REFERENCE:
        raise ValueError(f"candidate {text!r} is the reference {REFERENCE[0]}:{REFERENCE[1]}")
    return core, noise


REFERENCE = ("exact", "pcg64")
"""(core, noise) of the reference: the exact lane core, the scalar core's bits."""


def _failures_agree(a: int, b: int, same_noise: bool) -> bool:
    return a == b if same_noise else abs(a - b) <= 2.0 * math.sqrt(a + b)


def run(seeds: int = 32, candidate: str = "fast") -> dict[str, Any]:
    """Every (controller, column) on the reference and the candidate (``CORE[:NOISE]``);
    returns the JSON-ready comparison, with ``"exact"`` the reference's and ``"fast"`` the
    candidate's values (the names of the first comparison, kept)."""
    from capri_gym.controllers import reported_controllers
    from capri_gym.rollout import rollout_batch

    cand = parse_candidate(candidate)
    same_noise = cand[1] == REFERENCE[1]
    rows = []
    for c in reported_controllers() + ("c2",):
        for traj, gains in COLUMNS:
            runs = {side: rollout_batch(c, gains, traj=traj, seeds=np.arange(seeds), artefacts="paper",
                                        core=core, noise=noise)
                    for side, (core, noise) in (("exact", REFERENCE), ("fast", cand))}
            m = {side: r.metrics for side, r in runs.items()}
            failed = {side: int(np.sum(m[side]["failed"])) for side in m}
            row = {"controller": c, "traj": traj, "gains": gains, "failed": failed,
                   "failures_equal": _failures_agree(failed["exact"], failed["fast"], same_noise),
                   "metrics": {k: _judge(np.where(m["exact"]["failed"], np.nan, m["exact"][k]),
                                         np.where(m["fast"]["failed"], np.nan, m["fast"][k]))
                               for k in METRICS}}
            row["agree"] = row["failures_equal"] and all(v["agree"] for v in row["metrics"].values())
            rows.append(row)
            print(f"{c} traj {traj} gains {gains}: failed {failed['exact']}/{seeds} reference, "
                  f"{failed['fast']}/{seeds} {candidate}; agree {row['agree']}", flush=True)
    return {"seeds": seeds, "reference": ":".join(REFERENCE), "candidate": ":".join(cand),
            "rows": rows, "agree": sum(r["agree"] for r in rows), "of": len(rows)}


def _fmt(d: dict[str, Any], k: str) -> str:
    return f"{d[k]:.4g}" if k in d else "-"


def markdown(res: dict[str, Any]) -> str:
    """The comparison as a markdown table (err2 and chattering shown; every metric judged)."""
    ref, cand = res.get("reference", "exact:pcg64"), res.get("candidate", "fast:pcg64")
    same_noise = ref.split(":")[1] == cand.split(":")[1]
    rule = ("failure counts must be equal" if same_noise else
            "failure counts (other random events on another noise) within 2 sqrt(a + b)")
    lines = [f"# {cand} against {ref} (core:noise), capri-artefacts.md 7.4 rows (paper artefacts)", "",
             f"Seeds 0-{res['seeds'] - 1}. A metric agrees when its mean over the seeds that ran in "
             "both is within max(2 % of the reference, 2 standard errors of the per-seed difference); "
             f"{rule}. **{res['agree']}/{res['of']} rows agree.**", "",
             f"| controller | traj | gains | failed {ref} / {cand} | err2 {ref} | err2 {cand} | "
             f"chattering2 {ref} | chattering2 {cand} | metrics agreeing | row |",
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
    ap.add_argument("--candidate", default="fast",
                    help="CORE or CORE:NOISE against exact:pcg64 (default fast; e.g. fast:philox)")
    ap.add_argument("--out", type=Path, default=Path("results/core"))
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error(f"--seeds must be >= 2 (standard errors), got {args.seeds}")
    try:
        core, noise = parse_candidate(args.candidate)
    except ValueError as exc:
        ap.error(str(exc))
    res = run(args.seeds, args.candidate)
    command = f"python -m capri_gym.bench.agreement --candidate {args.candidate}"
    res["provenance"] = provenance(command=command, seeds=args.seeds, artefacts="paper",
                                   gains=[g for _, g in COLUMNS], cores=["exact", core],
                                   noises=[REFERENCE[1], noise])
    stem = "agreement" if args.candidate == "fast" else f"agreement_{core}_{noise}"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{stem}.json").write_text(json.dumps(res, indent=2))
    (args.out / f"{stem}.md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
