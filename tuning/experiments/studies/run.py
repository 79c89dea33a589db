"""``capri study NAME``: validate, run every cell (cached), write the report.

The report folder (default ``results/studies/<name>/``, ``<name>-quick`` with ``--quick``):

=====================  =======================================================================
``README.md``          the question quoted from the paper, the answer in numbers, the figures,
                       the fixed-gains answer, wall time, provenance and the rerun command
``data.csv``           one row per cell and gain set (seed statistics of the metrics)
``results.json``       the same rows, the answer's numbers and the study file as run
``provenance.json``    package version, git commit, libraries, seeds, the command line
``figures/*.png``      err2 (log) against each axis per controller, and the study's own figures
=====================  =======================================================================

The cell cache lives in ``<out>/.cache/`` (not committed): delete it to recompute everything.
"""

from __future__ import annotations

import json
import shlex
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capri_gym.config import load_config
from capri_gym.provenance import provenance, to_jsonable, write_json
from tuning.experiments.identify.study import is_identify
from tuning.experiments.studies import answers
from tuning.experiments.studies.by_hand import by_hand_lines
from tuning.experiments.studies.cells import RunStats, plan_cells, run_log, run_study_cells
from tuning.experiments.studies.figures import FIGURES
from tuning.experiments.studies.spec import StudySpec, load_study, study_path
from tuning.experiments.studies.table import read_rows, table, write_data

__all__ = ["StudyRun", "run_named_study", "default_out", "rewrite_report"]


@dataclass
class StudyRun:
    """What a study run produced."""

    spec: StudySpec
    out: Path
    rows: list[dict[str, Any]]
    answer: dict[str, Any]
    stats: RunStats


def default_out(name: str, quick: bool) -> Path:
    """``results/studies/<name>`` (``<name>-quick`` for ``--quick``)."""
    return Path("results") / "studies" / (f"{Path(name).stem}-quick" if quick else Path(name).stem)


def run_named_study(
    name: str,
    quick: bool = False,
    out: Path | None = None,
    cache: Path | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    command: Sequence[str] = ("capri", "study"),
    report: bool = True,
) -> StudyRun:
    """Validate the study file, run its cells and write its report.

    Parameters
    ----------
    name
        Study name (``configs/studies/<name>.yaml``) or a study file.
    quick
        Apply the file's ``quick:`` keys (few points, small budgets).
    out
        Report folder (default :func:`default_out`).
    cache
        Cell cache folder (default ``<out>/.cache``).
    workers, scheduler
        Local processes, or the address of a Dask scheduler.
    progress
        Show the progress bar.
    command
        The command line as typed (provenance, README).
    report
        Write the report (False: only fill the cache).

    Raises
    ------
    ValueError
        A bad study file or option (one line), before anything runs.
    """
    data = load_config(study_path(name))
    if is_identify(data):  # capri study identify: its own engine on the same evaluator
        from tuning.experiments.identify.report import run_identify

        stem = Path(study_path(name)).stem
        return run_identify(data, stem, quick, Path(out) if out is not None else default_out(stem, quick),
                            progress, command)  # type: ignore[return-value]
    spec = load_study(name, quick, check=lambda s, _points: plan_cells(s))
    if spec.name not in answers.REPORTS and spec.report.get("kind") not in answers.REPORTS:
        kinds = ", ".join(answers.REPORTS)
        raise ValueError(f"study {spec.name!r} has no report kind; allowed: report: {{kind: {kinds}}}")
    out = Path(out) if out is not None else default_out(name, quick)
    cache = Path(cache) if cache is not None else out / ".cache"
    t0 = time.perf_counter()
    cells, stats = run_study_cells(spec, cache, workers, scheduler, progress)
    rows = table(spec, cells)
    result = StudyRun(spec, out, rows, {}, stats)
    if report:
        result.answer = write_report(
            spec, rows, out, stats, time.perf_counter() - t0, list(command), run_log(cache)
        )
    return result


def rewrite_report(name: str, quick: bool = False, out: Path | None = None,
                   command: Sequence[str] = ("capri", "study", "--report-only")) -> StudyRun:
    """The report of a study rewritten from its committed table, no cell recomputed.

    For a change to the answer rules, the figures or the README (not to what a cell computes):
    ``results.json``'s rows and ``provenance.json``'s record of the run that computed them are
    kept; the answer, figures, README and data files are written anew, and ``provenance.json``
    gains a ``report`` record (this commit, time, command).

    Raises
    ------
    ValueError
        No committed table in ``out``, or a study file that differs from the one the table was
        computed with (then the cells must be rerun: ``capri study NAME``).
    """
    spec = load_study(name, quick)
    out = Path(out) if out is not None else default_out(name, quick)
    if not (out / "results.json").is_file() or not (out / "provenance.json").is_file():
        raise ValueError(f"--report-only: no results.json and provenance.json in {str(out)!r}; "
                         f"allowed: a folder written by `capri study {name}`")
    stored = json.loads((out / "results.json").read_text())
    if stored.get("study_file") != to_jsonable(spec.source):
        raise ValueError(f"--report-only: the study file differs from the one {str(out / 'results.json')!r} "
                         f"was computed with; rerun the cells: capri study {name}")
    run_prov = json.loads((out / "provenance.json").read_text())
    run_prov.pop("report", None)
    rows = read_rows(out / "results.json")
    stats = RunStats(total=run_prov.get("cells", 0), cached=run_prov.get("cells_cached", 0),
                     computed=run_prov.get("cells_computed", 0), wall_s=stored.get("wall_s", 0.0))
    answer = write_report(spec, rows, out, stats, stored.get("wall_s", 0.0), list(command),
                          run_provenance=run_prov)
    return StudyRun(spec, out, rows, answer, stats)


def write_report(
    spec: StudySpec,
    rows: list[dict[str, Any]],
    out: Path,
    stats: RunStats,
    wall_s: float,
    command: list[str],
    log: Sequence[dict[str, Any]] = (),
    run_provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Figures, data files, provenance and README of a study; returns the answer's numbers.

    ``run_provenance``: the record of the run that computed the cells when this report is
    rewritten from them (:func:`rewrite_report`); it stays ``provenance.json``'s, with this
    report's own record under ``report``.
    """
    kind = spec.report.get("kind", spec.name)
    mine = provenance(  # before any file is rewritten: the work tree's state is the code's
        study=spec.name,
        quick=spec.quick,
        seeds=list(spec.seeds),
        command=command,
        study_file=spec.source,
        cells=stats.total,
        cells_cached=stats.cached,
        cells_computed=stats.computed,
        wall_s=wall_s,
    )
    prov = mine if run_provenance is None else {**run_provenance, "report": mine}
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("*.png"):
        old.unlink()
    section = answers.answer(kind, spec, rows)
    section.figures = FIGURES[kind](spec, rows, section.numbers, figures)
    fixed = answers.fixed_gains(spec, rows)
    write_json(out / "provenance.json", prov)
    write_data(
        out,
        rows,
        {
            "study": spec.name,
            "answer": section.numbers,
            "fixed_gains": fixed.numbers,
            "study_file": spec.source,
            "wall_s": wall_s,
        },
    )
    failures = answers.failure_summary(rows)
    rerun = shlex.join(["capri", "study", spec.name, *(["--quick"] if spec.quick else [])])
    git = prov["git"]
    wall = _wall(log, stats, wall_s, prov["host"]) if run_provenance is None else \
        _rewritten(out, run_provenance, mine)
    lines = [
        f"# Study: {spec.title}{' (quick variant)' if spec.quick else ''}",
        "",
        "## The question",
        "",
        *[f"> {ln}" if ln else ">" for ln in spec.question.splitlines()],
        "",
        "## The answer",
        "",
        *([] if any("err2_lo" in r for r in rows) else [
            "The cells of this table were computed before the studies had intervals: each number is a "
            "mean over its seeds from one tuner restart, with no interval, so every claim below is a "
            "point estimate (a rerun with `restarts` gives the intervals).", ""]),
        *section.lines,
        "",
        "## Fixed gains (question 5)",
        "",
        *fixed.lines,
        "",
        "## Failures",
        "",
        *failures,
        "",
        "## Figures",
        "",
        *[f"![{p.stem}](figures/{p.name})" for p in section.figures],
        "",
        "## What ran",
        "",
        *answers.what_ran(spec, stats),
        "",
        *wall,
        "",
        f"Provenance: capri-gym {prov['version']}, git commit {git.get('commit')}"
        f"{' (dirty work tree)' if git.get('dirty') else ''}; every library version, the study file "
        "as run and the seeds are in `provenance.json` and `results.json`.",
        "",
        "Data: `data.csv` (one row per cell and gain set), `results.json` (the same and the answer's "
        "numbers).",
        "",
        "## Rerun",
        "",
        "```bash",
        rerun,
        "```",
        "",
        "Cells are cached by the hash of their settings and of the code that computes them in `.cache/` "
        "beside this file (not committed): a rerun reads them back, an edited study file recomputes only "
        "the cells it changes, an edited simulator all of them.",
        "",
        "## Rerun one cell by hand",
        "",
        *by_hand_lines(spec, rows),
    ]
    (out / "README.md").write_text("\n".join(lines))
    return {"answer": section.numbers, "fixed_gains": fixed.numbers}


def _wall(log: Sequence[dict[str, Any]], stats: RunStats, wall_s: float, host: str) -> list[str]:
    """Wall times: the invocations that computed cells (from the cache's run log), and this one."""
    runs = [r for r in log if r.get("computed")]
    out = [f"Wall time on this machine ({host}, {_cpus()} CPUs shared with other jobs): "]
    if runs:
        total = sum(r["wall_s"] for r in runs)
        out[0] += (
            f"the {stats.total} cells were computed in {total:.0f} s ({total / 60:.1f} min) by "
            f"{len(runs)} invocation(s): "
            + "; ".join(
                f"{r['computed']} cells in {r['wall_s']:.0f} s at {r['time_utc']} "
                f"(commit {str((r.get('git') or {}).get('commit'))[:10]})"
                for r in runs
            )
            + f". This report was written by an invocation of {wall_s:.0f} s "
            f"({stats.computed} cells computed, {stats.cached} read from the cache)."
        )
    else:
        out[0] += f"{wall_s:.0f} s ({stats.computed} cells computed, {stats.cached} from the cache)."
    return out


def _rewritten(out: Path, run: dict[str, Any], report: dict[str, Any]) -> list[str]:
    """The wall-time lines of a report rewritten from its table: the first report's line (the
    cells' run log is not committed, that line is its record) and what this rewrite did."""
    readme = out / "README.md"
    old = [ln for ln in (readme.read_text().splitlines() if readme.is_file() else [])
           if ln.startswith(("Wall time", "The cells were computed"))][:1]
    commit = str((run.get("git") or {}).get("commit"))[:10]
    mine = str((report.get("git") or {}).get("commit"))[:10]
    first = f"The cells were computed by the run recorded in `provenance.json` (commit {commit})."
    return [*(old or [first]),
            "",
            f"This report was rewritten from the table in `results.json` at commit {mine} "
            f"(`capri study {run.get('study')} --report-only`: the answer rules, figures and text; no "
            "cell recomputed)."]


def _cpus() -> int:
    import os

    return os.cpu_count() or 1
