"""Run the reproduction and write its report into a folder (``capri reproduce``).

:func:`reproduce` simulates the matrix (:func:`capri_gym.reproduce.runner.run_matrix`) while
a :class:`~capri_gym.reproduce.report.FigureWorker` draws each group's figures, judges the
findings, writes the data files (:func:`~capri_gym.reproduce.report.write_data`) and then
``README.md`` (:mod:`capri_gym.reproduce.readme`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

from capri_gym.provenance import provenance
from capri_gym.reproduce.choices import choices_in_force
from capri_gym.reproduce.config import ReproConfig
from capri_gym.reproduce.readme import write_readme
from capri_gym.reproduce.report import FigureWorker, Report, judge, write_data
from capri_gym.reproduce.runner import is_random, run_matrix
from capri_gym.reproduce.tables import reference_rows

__all__ = ["reproduce"]


def reproduce(cfg: ReproConfig, out: str | Path = "results/paper", command: str = "capri reproduce",
              figures: bool = True, progress: Callable[[str], None] | None = None,
              started: float | None = None) -> Report:
    """Run the reproduction and write the report into ``out``.

    Parameters
    ----------
    cfg
        The configuration (cases, seeds, matrix).
    out
        Output folder (created); ``README.md`` is regenerated there.
    command
        The command line to record.
    figures
        Draw the figures.
    progress
        Called with one line per batched call.
    started
        ``time.perf_counter()`` value at which the run started (default: now), for the
        reported wall time.

    Returns
    -------
    Report
    """
    entered = time.perf_counter()
    started = entered if started is None else started
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    worker = FigureWorker(out, figures)
    results = run_matrix(cfg, progress, worker.on_group)
    results.timing["startup"] = entered - started
    t0 = time.perf_counter()
    names = worker.finish()
    results.timing["figures_busy"] = worker.busy
    results.timing["figures_wait_after_simulation"] = time.perf_counter() - t0
    cards, trans = judge(results)
    refs = {case: reference_rows(results, case) for case in results.cases}
    report = Report(results, cards, trans, refs, names)
    report.provenance = provenance(
        command=command, config=cfg.source, cases=list(results.cases), T=cfg.T,
        seeds={case: cfg.seeds_for(is_random(p)).tolist() for case, p in results.profiles.items()},
        choices=choices_in_force(results), cpu_count=os.cpu_count(), load_average=_load(),
        controllers=results.run_provenance,
    )
    report.files = write_data(report, out)
    results.timing["total"] = time.perf_counter() - started
    results.timing["cpu"] = time.process_time()  # the whole process, every thread
    report.files.append(write_readme(report, out))
    return report


def _load() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None
