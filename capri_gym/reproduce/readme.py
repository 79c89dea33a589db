"""The report's ``README.md``: scorecard, Tables 1-2, transients, figures, inputs, checks, provenance."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.reproduce.findings import FINDINGS, LABEL, NOT, PARTLY, fmt
from capri_gym.reproduce.report import PAPER_SOURCE, Report, figure_name, suspect, transient_figure_name
from capri_gym.reproduce.tables import (
    case_label,
    inputs_table,
    markdown_table,
    paper_tables,
    reference_table,
)

__all__ = ["write_readme", "render_readme"]


def write_readme(report: Report, out: Path) -> Path:
    """Write ``out/README.md`` from a report."""
    path = Path(out) / "README.md"
    path.write_text(render_readme(report))
    return path


def render_readme(report: Report) -> str:
    """The README text."""
    parts = [_head(report), _scorecard(report), _tables(report), _transients(report), _figures(report),
             _inputs(report), _references(report), _provenance(report)]
    return "\n\n".join(p.strip() for p in parts) + "\n"


def _status(text: str) -> str:
    return f"**{text}**" if text == "reproduced" else text


def _head(report: Report) -> str:
    r, prov = report.results, report.provenance
    tm = r.timing
    git = prov.get("git") or {}
    commit = (git.get("commit") or "unknown")[:12]
    commit += " (work tree with uncommitted changes)" if git.get("dirty") else ""
    seeds = prov.get("seeds", {})
    cases = ", ".join(f"{case_label(c)} ({len(seeds.get(c, []))} seed(s))" for c in r.cases)
    load = prov.get("load_average")
    return f"""
# The paper in simulation: Tables 1-2, Figures 3-32 and the findings

Brogliato, Rey, Pastore and Barnier (1998), reproduced on the simulated Capri arm by
`capri reproduce` (issue 6). **This file is regenerated: do not edit it by hand.**

- Command: `{prov.get('command')}`; commit `{commit}`; {prov.get('time_utc')}.
- Cases: {cases}. All runs {fmt(r.cfg.T)} s from rest (the transients from p12(0) = p22(0) = 0.4 rad),
  saturation {r.cfg.saturation} N m, the paper's gains (Tables 3-8; C2 with C3's gains).
- **Wall time of the whole run: {tm.get('total', float('nan')):.1f} s**, from the start of the process
  to the writing of this file (start-up and imports
  {tm.get('startup', 0.0):.1f} s, simulation {tm.get('simulation', float('nan')):.1f} s with the figures
  drawn alongside in a worker thread, {tm.get('figures_wait_after_simulation', 0.0):.1f} s waiting for the
  last figures, the rest judging and writing); CPU time {tm.get('cpu', float('nan')):.1f} s (all threads),
  on {prov.get('cpu_count')} cores, load average {load} at the end (other processes share the cores).

How to read: err1, err2 are in the paper's unit 1e-4 rad^2 s (integrals of e11^2, e12^2 over
10-20 s). Paper values are **bold**; bracketed values use the trajectory-1 gains. Simulated
cells give the mean over the seeds that did not fail, `± sd` over seeds, `[f/K x]` when f of K
seeds failed; `x (t s)` is a single run that diverged at t, `x (K/K, ...)` a column whose seeds
all failed (failed = diverged, or err2 > 1e4). The scorecard counts a column as failed when at
least half of its seeds failed. Inputs are the calculated currents
Ic1, Ic2 before saturation (A); chattering = mean |Ic(k) - Ic(k-1)| over 10-20 s, the metric the
tuner uses. `M#` is an item of the ambiguity register (capri-model.md section 13), `A#` of the
artefact choice register (capri-artefacts.md section 10). The data behind every number:
[results.json](results.json), [runs.csv](runs.csv), [seeds.csv](seeds.csv),
[scorecard.csv](scorecard.csv).
"""


def _scorecard(report: Report) -> str:
    r, cards = report.results, report.scorecards
    sources = [PAPER_SOURCE, *r.cases]
    header = ["finding (paper section)", "rule on the paper's Tables 1-2"] + [case_label(c) for c in r.cases]
    rows = []
    for i, f in enumerate(FINDINGS):
        verdicts = [_status(dict(cards[s])[f].status) for s in sources]
        rows.append([f"{i + 1}. {f.claim} ({f.source})", *verdicts])
    lines = ["## Findings scorecard", "",
             "Each conclusion of the paper, judged by a rule written as code "
             "(`capri_gym/reproduce/findings.py`, thresholds in `configs/reproduce.yaml`). The first "
             "column applies the same rule to the paper's own numbers (n/a: the paper shows it in "
             "figures only).", "", markdown_table(header, rows), ""]
    for i, f in enumerate(FINDINGS):
        lines += [f"**{i + 1}. {f.claim}.** Rule: {f.rule}.", ""]
        for s in sources:
            v = dict(cards[s])[f]
            name = "paper's tables" if s == PAPER_SOURCE else case_label(s)
            line = f"- {name}: {_status(v.status)}. {v.numbers}."
            if s != PAPER_SOURCE and v.status in (NOT, PARTLY):
                hint = suspect(r.cfg, f, s)
                if hint:
                    line += f" First suspect: {hint}."
            lines.append(line)
        lines.append("")
    return "\n".join(lines)


def _tables(report: Report) -> str:
    t1, t2 = paper_tables(report.results)
    cases = "; ".join(f"`{case_label(c, True)}` = {case_label(c)}" for c in report.results.cases)
    return f"""
## Tables 1 and 2 side by side

Each cell: the paper's value (bracketed: trajectory-1 gains), then the simulated values ({cases}).

### Table 1 (trajectories 1 and 2)

{t1}

### Table 2 (trajectory 3)

{t2}
"""


def _transients(report: Report) -> str:
    r = report.results
    t = r.cfg.transient
    ref = (r.cfg.references.get("ideal") or {}).get("transient") or {}
    header = ["controller", "paper Figs"] + [f"{case_label(c)}: transient (s), err2 rest -> offset"
                                             for c in r.cases] + ["capri-model.md 11 (ideal)"]
    rows = []
    for c in t.controllers:
        figs = (r.cfg.figures.get("transients") or {}).get(c, ["-", "-"])
        cells = []
        for case in r.cases:
            tr = report.transients.get(case, {}).get(c)
            if tr is None:
                cells.append("-")
                continue
            fin = tr.times[np.isfinite(tr.times)]
            spread = f" [{fmt(fin.min(), 2)}, {fmt(fin.max(), 2)}]" if fin.size > 1 else ""
            time = "x" if tr.failed else f"{fmt(tr.time, 2)}{spread}"
            cells.append(f"{time}; {fmt(tr.err2_zero)} -> {fmt(tr.err2_offset)}")
        rows.append([LABEL[c], f"{figs[0]}-{figs[1]}", *cells, fmt(ref.get(c), 2)])
    return f"""
## Transients (Figs 21-32)

Trajectory {t.trajectory} from p12(0) = p22(0) = 0.4 rad against the same run from rest (same
seeds). Transient = the time after which |e12(offset) - e12(rest)| stays below {fmt(t.tolerance)} rad
(mean [min, max] over the seeds).

{markdown_table(header, rows)}
"""


def _figures(report: Report) -> str:
    r = report.results
    written = set(report.figures)
    runs = r.cfg.figures.get("runs") or {}
    rows = []
    for c in r.cfg.controllers:
        cells = []
        for traj in r.cfg.trajectories:
            name = figure_name(c, traj)
            num = runs.get(c)
            label = f"Fig. {num[traj - 1]}" if num else f"traj {traj}"
            cells.append(f"[{label}]({name})" if name in written else "-")
        trans = [f"[{case_label(case, True)}]({transient_figure_name(c, case)})" for case in r.cases
                 if transient_figure_name(c, case) in written]
        rows.append([LABEL[c], *cells, ", ".join(trans) or "-"])
    example = figure_name("c4", 1) if figure_name("c4", 1) in written else next(iter(sorted(written)), None)
    shown = f"![{example}]({example})" if example else "(figures were not drawn in this run)"
    header = ["controller"] + [f"trajectory {t}" for t in r.cfg.trajectories] + ["transient (Figs 21-32)"]
    return f"""
## Figures

The paper's layout: tracking errors p11~, p12~ (top) and calculated inputs Ic1, Ic2 (bottom)
against time, re-tuned gains; ideal sensors in black over the default artefacts (seed 0). The
transient figures overlay the run from rest (grey) and from the offset state (red) over the
first {fmt(r.cfg.transient.figure_T)} s. Controller 2 has no figure in the paper (it was never
stabilised); its runs are drawn anyway.

{markdown_table(header, rows)}

{shown}
"""


def _inputs(report: Report) -> str:
    r = report.results
    parts = ["## Inputs per run", "",
             "Means over the seeds that did not fail (sd, min and max in runs.csv). Peak |Ic| and the "
             "saturation fraction (|Ic| > 2.4 A) cover the whole run, the rest 10-20 s. Columns with "
             "identical gain vectors ran once (" + ", ".join(
                 f"{c.upper()} {col} = {t}" for (c, col), t in r.plan.aliases.items()) + ")."]
    for case in r.cases:
        parts += ["", f"### {case_label(case)}", "", inputs_table(r, case)]
    return "\n".join(parts)


def _references(report: Report) -> str:
    r = report.results
    parts = ["## Check against the specifications' reference values", "",
             "The values an implementation of the specifications must reproduce, against this run."]
    for case in r.cases:
        rows = report.references.get(case) or []
        if not rows:
            continue
        src = (r.cfg.references.get(case) or {}).get("source", "")
        parts += ["", f"### {case_label(case)}: {src}", "", _reference_summary(rows), "",
                  reference_table(rows)]
    return "\n".join(parts)


def _reference_summary(rows: list[dict[str, Any]]) -> str:
    def worst(sel: list[dict[str, Any]]) -> str:
        devs = [abs(x["deviation_pct"]) for x in sel if x["deviation_pct"] is not None]
        return f"{max(devs):.1f} %" if devs else "-"

    errs = [x for x in rows if x["metric"] in ("err1", "err2")]
    rigid = [x for x in errs if x["controller"] in ("pd", "sli", "spb")]
    flex = [x for x in errs if x["controller"] not in ("pd", "sli", "spb")]
    chat = [x for x in rows if x["metric"] == "chattering2"]
    fails = sum(_status_differs(x) for x in errs if x["metric"] == "err2")
    text = (f"Largest deviation of err1/err2: PD, SLI, SPB {worst(rigid)}; C1-C4 {worst(flex)}"
            + (f"; chattering of Ic2 {worst(chat)}" if chat else "")
            + f". Columns whose failure status differs from the reference: {fails}.")
    return text


def _status_differs(row: dict[str, Any]) -> bool:
    """Failure counts against capri-artefacts.md 7.5: x (all) -> at least 7/8 fail, 0 -> at most
    1/8, partial (bistable) -> the fraction within 3/8."""
    f, k = (int(v) for v in row["sim_failed"].split("/"))
    ref = row["ref_failed"]
    if ref == "all":
        return f < max(1, int(np.ceil(7 * k / 8)))
    if ref == 0:
        return f > k // 8
    return abs(f / k - ref / 8) > 3 / 8


def _provenance(report: Report) -> str:
    prov, r = report.provenance, report.results
    versions = ", ".join(f"{k} {v}" for k, v in (prov.get("versions") or {}).items() if v)
    git = prov.get("git") or {}
    seeds = "; ".join(f"{case_label(c)}: {v[0]}-{v[-1]}" if len(v) > 1 else f"{case_label(c)}: {v[0]}"
                      for c, v in (prov.get("seeds") or {}).items())
    rows = [[x["register"], x["topic"], _value(x["value"]), x["source"]]
            for group in ("model", "controllers", "run", "artefacts") for x in prov["choices"][group]]
    return f"""
## Provenance

- Command: `{prov.get('command')}` (argv `{' '.join(prov.get('argv') or [])}`), config `{prov.get('config')}`.
- Commit: `{git.get('commit')}`, uncommitted changes in tracked files: {git.get('dirty')}.
- capri-gym {prov.get('version')}, Python {prov.get('python')}; {versions}.
- Seeds: {seeds}. Host `{prov.get('host')}`, {prov.get('time_utc')}.
- Timing (s): {", ".join(f"{k} {v:.1f}" for k, v in r.timing.items())}.

Every [CHOICE] in force, read from the objects and configs that ran:

{markdown_table(["register", "choice", "value in force", "read from"], rows)}
"""


def _value(v: Any) -> str:
    if isinstance(v, float):
        return fmt(v, 4)
    return str(v).replace("|", "/")
