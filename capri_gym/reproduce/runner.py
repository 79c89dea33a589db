"""Run the reproduction matrix through the batched evaluator.

Every run of one controller on one trajectory with one saturation (its gain columns, the
transient's offset initial state, every seed) goes into a single call of
:func:`capri_gym.rollout_batch`, so the compiled core spreads the lanes over the cores. Per
run the metrics of :func:`capri_gym.metrics.compute_metrics` are kept for every seed, the
traces of seed 0 for the figures, and e12 of every seed for the transient experiment.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig, get_profile
from capri_gym.controllers import get_controller
from capri_gym.reproduce.config import Plan, ReproConfig, Run, plan
from capri_gym.rollout import OFFSET_X0, keyword_scenario, run_scenario

__all__ = ["Outcome", "Results", "run_matrix", "is_random"]


@dataclass(frozen=True, eq=False)
class Outcome:
    """One run of one case, over its seeds.

    Attributes
    ----------
    case
        Artefact profile name.
    run
        What ran.
    seeds
        (K,) seeds.
    metrics
        ``compute_metrics`` output, arrays of shape (K,).
    err, cmd
        Seed 0: (n+1, 2) tracking errors e11, e12 (rad) and (n, 2) computed inputs Ic1, Ic2
        (A); nan after a divergence.
    e12
        (K, n+1) e12 of every seed for the transient experiment's runs, else ``None``.
    """

    case: str
    run: Run
    seeds: np.ndarray
    metrics: dict[str, np.ndarray]
    err: np.ndarray
    cmd: np.ndarray
    e12: np.ndarray | None = None


@dataclass
class Results:
    """Every outcome of a reproduction, with what is needed to report it.

    Attributes
    ----------
    cfg
        The configuration that ran.
    plan
        The runs and column aliases (the same for every case).
    outcomes
        ``(case, run label) -> Outcome``.
    profiles
        ``case -> ArtefactConfig`` in force.
    run_provenance
        ``controller -> rollout provenance`` (controller options, Ts, substeps, ...).
    timing
        Wall times (s) of the phases.
    """

    cfg: ReproConfig
    plan: Plan
    outcomes: dict[tuple[str, str], Outcome] = field(default_factory=dict)
    profiles: dict[str, ArtefactConfig] = field(default_factory=dict)
    run_provenance: dict[str, dict[str, Any]] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def cases(self) -> tuple[str, ...]:
        """The artefact profiles that ran."""
        return tuple(self.profiles)

    @property
    def Ts(self) -> float:
        """Control period (s) of the runs."""
        return float(next(iter(self.run_provenance.values()))["Ts"])

    def get(self, case: str, controller: str, column: str, x0: str = "zero") -> Outcome | None:
        """The outcome of a matrix column (aliases resolved), ``None`` if it did not run."""
        col = self.plan.resolve(controller, column)
        traj, gains = (int(v) for v in col.split("/"))
        return self.outcomes.get((case, Run(controller, traj, gains, x0, self.cfg.saturation).label))

    def extra(self, case: str, index: int) -> Outcome | None:
        """The outcome of ``experiment.extra[index]``."""
        if not 0 <= index < len(self.cfg.extra):
            return None
        run = self.cfg.extra[index][0]
        return self.outcomes.get((case, run.label))


def is_random(profile: ArtefactConfig) -> bool:
    """Whether a profile draws random numbers (noise stages or a mismatch draw)."""
    return any(profile.random_stages) or profile.mismatch is not None


def run_matrix(cfg: ReproConfig, progress: Callable[[str], None] | None = None,
               on_group: Callable[[Results, list[Run]], None] | None = None) -> Results:
    """Simulate every run of ``cfg`` for every case in ``cfg.artefacts``.

    Parameters
    ----------
    cfg
        The configuration (``cfg.T``, ``cfg.seeds``, ``cfg.artefacts`` as wanted).
    progress
        Called with one line per batched call (``None``: silent).
    on_group
        Called after each group of runs (one controller, trajectory and saturation) has run
        in every case, e.g. to draw its figures while the next group simulates (the compiled
        core releases the GIL).

    Returns
    -------
    Results
    """
    t0 = time.perf_counter()
    results = Results(cfg, plan(cfg))
    results.profiles = {case: get_profile(case) for case in cfg.artefacts}
    t = cfg.transient
    transient = {(c, t.trajectory, t.trajectory) for c in t.controllers}
    for runs in _groups(results.plan.runs):
        for case, profile in results.profiles.items():
            mine = [r for r in runs if cfg.runs_in(r, case)]
            if mine:
                seeds = cfg.seeds_for(is_random(profile))
                _run_group(results, case, profile, mine, seeds, transient, progress)
        if on_group is not None:
            on_group(results, runs)
    results.timing["simulation"] = time.perf_counter() - t0
    return results


def _groups(runs: tuple[Run, ...]) -> list[list[Run]]:
    """Runs sharing controller, trajectory and saturation, in first-appearance order."""
    groups: dict[tuple[Any, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault((run.controller, run.traj, run.saturation), []).append(run)
    return list(groups.values())


def _run_group(results: Results, case: str, profile: ArtefactConfig, runs: list[Run],
               seeds: np.ndarray, transient: set[tuple[str, int, int]],
               progress: Callable[[str], None] | None) -> None:
    t0 = time.perf_counter()
    first = runs[0]
    ctrl = get_controller(first.controller)
    k = seeds.shape[0]
    gains = np.repeat(np.stack([ctrl.gains(f"paper:{r.gains}") for r in runs]), k, axis=0)
    x0 = np.repeat(np.stack([OFFSET_X0 if r.x0 == "offset" else np.zeros(6) for r in runs]), k, axis=0)
    scenario = keyword_scenario(ctrl, first.traj, results.cfg.T, None, first.saturation, profile,
                                None, None)
    b = run_scenario(scenario, ctrl, gains, np.tile(seeds, len(runs)), x0=x0)
    results.run_provenance.setdefault(first.controller, {**b.provenance, "x0": None})
    for i, run in enumerate(runs):
        lanes = slice(i * k, (i + 1) * k)
        keep = (run.controller, run.traj, run.gains) in transient and run.extra is None
        results.outcomes[(case, run.label)] = Outcome(
            case, run, seeds.copy(), {m: np.asarray(v)[lanes].copy() for m, v in b.metrics.items()},
            b.result.err[i * k, :, :2].copy(), b.result.cmd[i * k].copy(),
            b.result.err[lanes, :, 1].copy() if keep else None)
    if progress is not None:
        progress(f"{case:>8} {first.controller:>3} traj {first.traj}: {len(runs)} run(s) x {k} seed(s) "
                 f"in {time.perf_counter() - t0:.2f} s")
