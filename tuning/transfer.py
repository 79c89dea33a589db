"""Gain transfer: frozen gain sets evaluated on every trajectory (stage 3 of ``tune``).

``transfer_matrix(setting, gain_sets, trajectories, objective)`` runs, per trajectory, ONE
batched call with every gain set x every seed, and returns the objective and the paper's
criteria of each (gain set, trajectory) cell. The paper's brackets compare a trajectory's
own re-tuned gains against the trajectory-1 gains; here the rows are e.g. ``tuned`` (the
best gains of this run, frozen), ``paper:1`` (the paper's trajectory-1 gains, frozen),
``paper`` (the paper's gains for that trajectory) and ``retuned`` (``--retune``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.trajectories import paper_trajectory
from tuning.evaluator import Setting
from tuning.objective import Objective

__all__ = ["transfer_matrix", "traj_label", "paper_gain_sets", "CELL_KEYS"]

CELL_KEYS = ("objective", "err1", "err2", "chattering2", "sat_frac2", "n_diverged", "n_failed")
"""What each cell of the matrix holds (criteria are means over the seeds), beside ``n_seeds``
and ``gains``; ``n_failed`` counts the seeds that diverged or ended with err2 above 1e4."""


def traj_label(traj: Any) -> str:
    """``traj1`` for the paper's trajectories, ``traj-<name>`` for a user trajectory."""
    n = paper_trajectory(traj)
    return f"traj{n}" if n is not None else f"traj-{Path(str(traj)).stem}"


def paper_gain_sets(setting: Setting, traj: Any) -> dict[str, np.ndarray]:
    """The paper's gains usable on ``traj``: its own column (``paper``) when it is 1-3."""
    spec = setting.controller.spec
    n = paper_trajectory(traj)
    return {"paper": spec.paper_values(n)} if n is not None else {}


def transfer_matrix(
    setting: Setting,
    gain_sets: Mapping[str, np.ndarray],
    trajectories: Sequence[Any],
    objective: Objective,
    per_traj: Mapping[Any, Mapping[str, np.ndarray]] | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Evaluate frozen gain sets on trajectories.

    Parameters
    ----------
    setting
        Controller, artefacts and sampling (its trajectory is replaced by each of
        ``trajectories``).
    gain_sets
        {label: (G,) gains in table units} evaluated on every trajectory.
    trajectories
        Trajectory specs (1, 2, 3, user files).
    objective
        Objective whose seeds and weights score each cell (its evaluator is replaced).
    per_traj
        Extra gain sets for some trajectories only ({traj: {label: gains}}), e.g. the paper's
        own column or re-tuned gains.

    Returns
    -------
    dict
        {traj label: {gain-set label: {objective, err1, err2, ..., gains}}}.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for traj in trajectories:
        sets = dict(gain_sets)
        sets.update((per_traj or {}).get(traj, {}))
        labels = list(sets)
        local = replace(objective, evaluate=setting.with_traj(traj).evaluate)
        result = local(np.array([sets[k] for k in labels]))
        cells = {}
        for label, cost, crit in zip(labels, result.costs, result.criteria):
            cell: dict[str, Any] = {"objective": float(cost)}
            cell.update({k: crit[k] for k in CELL_KEYS[1:]})
            cell["n_seeds"] = len(objective.seeds)
            cell["gains"] = setting.controller.spec.as_dict(sets[label])
            cells[label] = cell
        out[traj_label(traj)] = cells
    return out
