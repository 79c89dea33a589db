"""Markdown tables of the report: Tables 1-2 side by side, inputs per run, reference checks.

Cells of simulated columns: the mean over the seeds that did not fail, ``± sd`` when there
are several seeds, ``[f/K x]`` when f of K seeds failed, and ``x`` with the divergence time
(one seed) or the failed fraction (several seeds) when the column failed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from capri_gym.reproduce.config import FAILED
from capri_gym.reproduce.findings import fmt, fmt_range
from capri_gym.reproduce.runner import Outcome, Results
from capri_gym.reproduce.summary import Stats, paper_value, reference, stats

__all__ = ["markdown_table", "sim_cell", "paper_tables", "inputs_table", "reference_rows",
           "reference_table", "case_label", "CASE_LABELS"]

CASE_LABELS = {"ideal": "ideal sensors (case a)", "paper": "default artefacts (case c)",
               "realistic": "artefacts + friction + mismatch (case d)"}
_SHORT = {"ideal": "ideal", "paper": "artefacts"}
INPUT_METRICS = ("ic_peak1", "ic_peak2", "ic_rms1", "ic_rms2", "chattering1", "chattering2",
                 "sat_frac1", "sat_frac2")


def case_label(case: str, short: bool = False) -> str:
    """Display name of an artefact profile."""
    return _SHORT.get(case, case) if short else CASE_LABELS.get(case, f"profile {case}")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(str(h) for h in header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def sim_cell(s: Stats | None, metric: str) -> str:
    """One simulated value as printed in the report's tables."""
    if s is None:
        return "-"
    if s.n_failed == s.n:
        if s.n == 1:
            return f"x ({fmt(s.t_div[0], 2)} s)" if s.t_div else f"x (err2 {'>'} 1e4)"
        when = f", diverged {fmt_range(s.t_div)} s" if s.t_div else ""
        return f"x ({s.n_failed}/{s.n}{when})"
    text = fmt(s.mean[metric])
    if s.n > 1 and np.isfinite(s.sd[metric]):
        text += f" ± {fmt(s.sd[metric], 2)}"
    if s.n_failed:
        text += f" [{s.n_failed}/{s.n} x]"
    return text


def _paper_cell(value: Any) -> str:
    if value is None:
        return "-"
    return FAILED if value == FAILED else f"{value:g}"


def _stats(results: Results, case: str, controller: str, column: str) -> Stats | None:
    o = results.get(case, controller, column)
    return None if o is None else stats(o, results.cfg.fail_fraction)


def _cell(results: Results, controller: str, metric: str, traj: int) -> str:
    cols = [f"{traj}/{traj}"] + ([f"{traj}/1"] if traj != 1 else [])
    paper = [_paper_cell(paper_value(results.cfg, controller, metric, c)) for c in cols]
    lines = ["**" + paper[0] + "**" + (f" (**{paper[1]}**)" if len(paper) > 1 else "")]
    for case in results.cases:
        sims = [sim_cell(_stats(results, case, controller, c), metric) for c in cols]
        lines.append(f"{case_label(case, True)} {sims[0]}" + (f" ({sims[1]})" if len(sims) > 1 else ""))
    return "<br>".join(lines)


def paper_tables(results: Results) -> tuple[str, str]:
    """Tables 1 (trajectories 1, 2) and 2 (trajectory 3) with the simulated values beside."""
    cfg = results.cfg
    names = [c for c in cfg.controllers if c in cfg.paper]
    label = {c: cfg.paper[c].get("label", c) for c in names}
    t1 = markdown_table(["controller", "err1 (traj.1)", "err2 (traj.1)", "err1 (traj.2)", "err2 (traj.2)"],
                        [[label[c]] + [_cell(results, c, m, t) for t in (1, 2) for m in ("err1", "err2")]
                         for c in names])
    t2 = markdown_table(["controller", "err1 (traj.3)", "err2 (traj.3)"],
                        [[label[c]] + [_cell(results, c, m, 3) for m in ("err1", "err2")] for c in names])
    return t1, t2


def _run_name(o: Outcome, results: Results) -> str:
    r = o.run
    name = f"{r.controller.upper()} t{r.traj} g{r.gains}"
    if r.x0 != "zero":
        name += f" {r.x0}"
    if r.extra is not None:
        name += f" ({results.cfg.extra[r.extra][1]})"
    return name


def inputs_table(results: Results, case: str) -> str:
    """Per run of one case: err1, err2, peak and RMS of Ic1/Ic2, chattering, saturation."""
    header = ["run", "err1", "err2", "Ic1 peak (A)", "Ic2 peak", "Ic1 RMS", "Ic2 RMS",
              "chattering Ic1 (A/sample)", "chattering Ic2", "sat. Ic1", "sat. Ic2", "failed"]
    rows = []
    for o in (o for (c, _), o in results.outcomes.items() if c == case):
        s = stats(o, results.cfg.fail_fraction)
        none_left = s.n_failed == s.n
        vals = [sim_cell(s, m) if m in ("err1", "err2") else ("x" if none_left else fmt(s.mean[m]))
                for m in ("err1", "err2", *INPUT_METRICS)]
        rows.append([_run_name(o, results), *vals, f"{s.n_failed}/{s.n}"])
    return markdown_table(header, rows)


def _dev(sim: float | None, ref: float | None) -> float | None:
    if sim is None or ref is None or not np.isfinite(sim) or ref == 0:
        return None
    return 100.0 * (sim / ref - 1.0)


def _mean(s: Stats, metric: str) -> float | None:
    """Mean over the seeds that did not fail, ``None`` when every seed failed."""
    return None if s.n_failed == s.n else s.mean[metric]


def _ref_row(controller: str, column: str, metric: str, ref: float | None, sim: float | None,
             ref_failed: Any, s: Stats) -> dict[str, Any]:
    return {"controller": controller, "column": column, "metric": metric, "reference": ref,
            "simulated": sim, "deviation_pct": _dev(sim, ref), "ref_failed": ref_failed,
            "sim_failed": f"{s.n_failed}/{s.n}"}


def reference_rows(results: Results, case: str) -> list[dict[str, Any]]:
    """Simulated columns against the specification's reference values of this case.

    Returns
    -------
    list of dict
        ``controller, column, metric, reference, simulated, deviation_pct, ref_failed, sim_failed``.
    """
    cfg, rows = results.cfg, []
    refs = cfg.references.get(case) or {}
    for controller, cols in (refs.get("err") or {}).items():
        for column in cols:
            ref, s = reference(cfg, case, controller, column), _stats(results, case, controller, column)
            if s is None:
                continue
            for metric in ("err1", "err2"):
                rows.append(_ref_row(controller, column, metric, ref[metric], _mean(s, metric),
                                     ref["failed"], s))
    for controller, cols in (refs.get("chattering2") or {}).items():
        for column, value in cols.items():
            s = _stats(results, case, controller, column)
            if s is not None:
                rows.append(_ref_row(controller, column, "chattering2", value, _mean(s, "chattering2"), 0, s))
    for i, ref in enumerate(refs.get("extra") or []):
        o = results.extra(case, i)
        if o is None:
            continue
        s = stats(o, cfg.fail_fraction)
        for metric, value in zip(("err1", "err2"), ref):
            rows.append(_ref_row(o.run.controller, f"{o.run.column} ({cfg.extra[i][1]})", metric, value,
                                 _mean(s, metric), 0, s))
    return rows


def reference_table(rows: list[dict[str, Any]]) -> str:
    """The reference rows as markdown."""
    def ref_text(r: dict[str, Any]) -> str:
        if r["ref_failed"] == "all":
            return "x"
        return fmt(r["reference"]) + (f" [{r['ref_failed']}/8 x]" if r["ref_failed"] else "")

    body = [[r["controller"].upper(), r["column"], r["metric"], ref_text(r), fmt(r["simulated"]),
             "-" if r["deviation_pct"] is None else f"{r['deviation_pct']:+.1f} %", r["sim_failed"]]
            for r in rows]
    return markdown_table(["controller", "column", "metric", "reference", "simulated", "deviation",
                           "failed seeds"], body)
