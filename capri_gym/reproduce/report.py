"""The reproduction's report: judged findings, figures drawn by a worker thread, data files.

:class:`Report` holds a judged run; :class:`FigureWorker` draws each group's figures while
the matrix simulates (the compiled core releases the GIL); :func:`write_data` writes
``results.json`` (everything, per seed, with provenance), ``runs.csv``, ``seeds.csv`` and
``scorecard.csv``. :func:`capri_gym.reproduce.pipeline.reproduce` runs the whole thing.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.metrics import METRIC_NAMES
from capri_gym.provenance import to_jsonable, write_json
from capri_gym.reproduce.config import ReproConfig, Run
from capri_gym.reproduce.figures import PaperFigure, Trace
from capri_gym.reproduce.findings import LABEL, NOT, PARTLY, Finding, Verdict, fmt, scorecard
from capri_gym.reproduce.runner import Results
from capri_gym.reproduce.summary import Transient, case_view, paper_view, stats, transients
from capri_gym.reproduce.tables import case_label

__all__ = ["Report", "FigureWorker", "write_data", "judge", "figure_name", "transient_figure_name", "suspect",
           "PAPER_SOURCE"]

PAPER_SOURCE = "paper_tables"
"""Key of the scorecard column computed from the paper's own Tables 1-2."""


@dataclass
class Report:
    """What :func:`reproduce` produced.

    Attributes
    ----------
    results
        The simulations.
    scorecards
        Data source (``"paper"`` or a case) -> [(finding, verdict)].
    transients
        Case -> controller -> :class:`Transient`.
    references
        Case -> reference comparison rows.
    figures
        Written figure paths, relative to the output folder.
    files
        Every file written.
    provenance
        The provenance record.
    """

    results: Results
    scorecards: dict[str, list[tuple[Finding, Verdict]]]
    transients: dict[str, dict[str, Transient]]
    references: dict[str, list[dict[str, Any]]]
    figures: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)


def figure_name(controller: str, traj: int) -> str:
    """File name (under ``figures/``) of a controller's run on a trajectory."""
    return f"figures/{controller}_traj{traj}.png"


def transient_figure_name(controller: str, case: str) -> str:
    """File name (under ``figures/``) of a controller's transient comparison in one case."""
    return f"figures/{controller}_transient_{case}.png"


def suspect(cfg: ReproConfig, finding: Finding, case: str) -> str | None:
    """The first suspect modelling choice of a finding in a case (from the config)."""
    entry = cfg.suspects.get(finding.key) or {}
    return entry.get("ideal" if case == "ideal" else "artefacts")


Cards = dict[str, list[tuple[Finding, Verdict]]]


def judge(results: Results) -> tuple[Cards, dict[str, dict[str, Transient]]]:
    """Scorecards for the paper's tables and every case, and the transients per case."""
    th = results.cfg.scorecard
    cards = {PAPER_SOURCE: scorecard(paper_view(results.cfg), {}, th)}
    trans = {}
    for case in results.cases:
        trans[case] = transients(results, case)
        cards[case] = scorecard(case_view(results, case), trans[case], th)
    return cards, trans


# ---- figures ------------------------------------------------------------------------------------
class FigureWorker:
    """Draws figures in one background thread as groups of runs finish."""

    def __init__(self, out: Path, enabled: bool) -> None:
        self.out, self.enabled = out, enabled
        self.pool = ThreadPoolExecutor(max_workers=1) if enabled else None
        self.jobs: list[Future] = []
        self.busy = 0.0
        self.figure: PaperFigure | None = None

    def on_group(self, results: Results, runs: list[Run]) -> None:
        if self.pool is None:
            return
        cfg, first = results.cfg, runs[0]
        own = next((r for r in runs if r.gains == r.traj and r.x0 == "zero" and r.extra is None), None)
        if own is not None and first.traj in cfg.trajectories:
            self.jobs.append(self.pool.submit(self._timed, _run_figure, results, own, self.out))
        if first.controller in cfg.transient.controllers and first.traj == cfg.transient.trajectory:
            for case in results.cases:
                self.jobs.append(self.pool.submit(self._timed, _transient_figure, results, first.controller,
                                                  case, self.out))

    def _timed(self, fn: Callable[..., str], *args: Any) -> str:
        t0 = time.perf_counter()
        if self.figure is None:  # created in the worker thread, used only there
            self.figure = PaperFigure()
        try:
            return fn(self.figure, *args)
        finally:
            self.busy += time.perf_counter() - t0

    def finish(self) -> list[str]:
        if self.pool is None:
            return []
        names = [job.result() for job in self.jobs]
        self.pool.shutdown()
        return names


def _time_axis(n: int, Ts: float) -> np.ndarray:
    return np.arange(n) * Ts


def _run_figure(figure: PaperFigure, results: Results, run: Run, out: Path) -> str:
    cfg, traces, parts = results.cfg, [], []
    for i, case in enumerate(sorted(results.cases, key=lambda c: c == "ideal")):
        o = results.get(case, run.controller, run.column)
        if o is None:
            continue
        ideal = case == "ideal"
        traces.append(Trace(_time_axis(o.err.shape[0], results.Ts), o.err, o.cmd,
                            f"{case_label(case)}" + ("" if ideal else ", seed 0"),
                            "k" if ideal else f"C{i}", 0.7 if ideal else 0.8))
        s = stats(o, cfg.fail_fraction)
        parts.append(f"{case_label(case, True)} {'x' if s.failed else fmt(s.mean['err2'])}")
    fig = (cfg.figures.get("runs") or {}).get(run.controller)
    ref = f" (paper Fig. {fig[run.traj - 1]})" if fig else ""
    title = (f"{LABEL[run.controller]}, trajectory {run.traj}, re-tuned gains{ref}: err2 "
             f"{', '.join(parts)} (1e-4 rad^2 s)")
    name = figure_name(run.controller, run.traj)
    figure.draw(out / name, traces, title)
    return name


def _transient_figure(figure: PaperFigure, results: Results, controller: str, case: str, out: Path) -> str:
    cfg = results.cfg
    col = f"{cfg.transient.trajectory}/{cfg.transient.trajectory}"
    traces = []
    for x0, color, label in (("zero", "0.5", "from rest"), ("offset", "C3", "p12(0) = p22(0) = 0.4 rad")):
        o = results.get(case, controller, col, x0=x0)
        traces.append(Trace(_time_axis(o.err.shape[0], results.Ts), o.err, o.cmd, label, color))
    tr = transients(results, case).get(controller)
    figs = (cfg.figures.get("transients") or {}).get(controller)
    ref = f" (paper Figs {figs[0]}-{figs[1]})" if figs else ""
    when = "" if tr is None else f": transient {fmt(tr.time, 2)} s"
    title = f"{LABEL[controller]}, trajectory {cfg.transient.trajectory}, {case_label(case)}{ref}{when}"
    name = transient_figure_name(controller, case)
    figure.draw(out / name, traces, title, t_max=cfg.transient.figure_T)
    return name


# ---- data files ---------------------------------------------------------------------------------
def _run_records(results: Results) -> list[dict[str, Any]]:
    records = []
    for (case, label), o in results.outcomes.items():
        s = stats(o, results.cfg.fail_fraction)
        records.append({
            "case": case, "run": label, "controller": o.run.controller, "trajectory": o.run.traj,
            "gains": o.run.gains, "x0": o.run.x0, "saturation": o.run.saturation,
            "extra": None if o.run.extra is None else results.cfg.extra[o.run.extra][1],
            "seeds": o.seeds, "n_failed": s.n_failed, "failed": s.failed, "t_diverged": list(s.t_div),
            "mean": s.mean, "sd": s.sd, "min": s.lo, "max": s.hi,
            "per_seed": {k: np.asarray(v) for k, v in o.metrics.items()},
        })
    return records


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow(["" if v is None or (isinstance(v, float) and not np.isfinite(v)) else v for v in row])
    return path


def write_data(report: Report, out: Path) -> list[Path]:
    results = report.results
    records = _run_records(results)
    metrics = [m for m in METRIC_NAMES if m not in ("diverged", "failed")]
    key = ["case", "run", "controller", "trajectory", "gains", "x0"]
    runs = [[r[k] for k in key] + [len(r["seeds"]), r["n_failed"], r["failed"]]
            + [r[s][m] for m in metrics for s in ("mean", "sd", "min", "max")] for r in records]
    seeds = [[r[k] for k in key] + [int(s)] + [r["per_seed"][m][i].item() for m in METRIC_NAMES]
             for r in records for i, s in enumerate(r["seeds"])]
    card = [[src, f.key, f.claim, v.status, v.numbers,
             suspect(results.cfg, f, src) if src != PAPER_SOURCE and v.status in (NOT, PARTLY) else ""]
            for src, items in report.scorecards.items() for f, v in items]
    files = [
        _write_csv(out / "runs.csv", key + ["seeds", "n_failed", "failed"]
                   + [f"{m}_{s}" for m in metrics for s in ("mean", "sd", "min", "max")], runs),
        _write_csv(out / "seeds.csv", key + ["seed", *METRIC_NAMES], seeds),
        _write_csv(out / "scorecard.csv",
                   ["source", "finding", "claim", "status", "numbers", "first_suspect"], card),
    ]
    data = {
        "provenance": report.provenance,
        "timing_s": results.timing,
        "aliases": {f"{c} {col}": target for (c, col), target in results.plan.aliases.items()},
        "runs": records,
        "transients": {case: {c: {"times": t.times, "time": t.time, "err2_zero": t.err2_zero,
                                  "err2_offset": t.err2_offset, "failed": t.failed} for c, t in tr.items()}
                       for case, tr in report.transients.items()},
        "scorecard": {src: [{"finding": f.key, "claim": f.claim, "rule": f.rule, "status": v.status,
                             "numbers": v.numbers, "checks": v.checks} for f, v in items]
                      for src, items in report.scorecards.items()},
        "references": report.references,
    }
    files.append(write_json(out / "results.json", to_jsonable(data)))
    return files
