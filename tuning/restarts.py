"""The restarts of a study: each one's best, the winner, and their spread.

A tuned figure is one draw of a random process (the sampler's seed). With ``restarts`` R the
engine runs R independent searches of the same problem; this module picks each restart's
best trial (by the rule of the caller), the winner (the lowest search value), and states the
spread that ``best.json``, ``summary.md`` and ``restarts.png`` report: the objective of
every restart's best gains on held-out noise seeds (min, median, max and max/min), each
gain's range over the restarts, and which restarts ended at a search bound.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import optuna

from tuning.space import SearchSpace

__all__ = ["restart_bests", "spread", "restart_spread", "plot_restarts"]

Select = Callable[[Sequence[optuna.trial.FrozenTrial]], tuple[optuna.trial.FrozenTrial, str]]
"""(the completed trials of one restart) -> (its best trial, the rule that chose it)."""


def restart_bests(studies: Sequence[optuna.Study], select: Select
                  ) -> list[tuple[optuna.trial.FrozenTrial, str] | None]:
    """Each restart's best trial and rule (``None`` for a restart with no completed trial)."""
    out: list[tuple[optuna.trial.FrozenTrial, str] | None] = []
    for study in studies:
        done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        out.append(select(done) if done else None)
    return out


def spread(space: SearchSpace, gains: np.ndarray, search: Sequence[float], held_out: Sequence[float],
           winner: int) -> dict[str, Any]:
    """The spread of R restarts' best gains.

    Parameters
    ----------
    space
        The search space (names, bounds).
    gains
        (R, G) each restart's best gains (table units).
    search
        (R,) their values in the search (the study's own seeds and core).
    held_out
        (R,) their objective on held-out noise seeds (the reporting core).
    winner
        Index of the restart whose gains are reported.

    Returns
    -------
    dict
        JSON-ready: ``restarts``, ``winner``, ``held_out`` and ``search`` ({values, min,
        median, max, max_over_min}), ``gains`` ({name: {min, max, max_over_min}}),
        ``best_gains`` (each restart's best gains by name) and ``at_bounds`` (per restart, the
        gains at a bound).
    """
    def stats(v: Sequence[float]) -> dict[str, Any]:
        a = np.asarray(v, dtype=float)
        return {"values": [float(x) for x in a], "min": float(a.min()), "median": float(np.median(a)),
                "max": float(a.max()), "max_over_min": float(a.max() / a.min()) if a.min() > 0 else None}

    g = np.atleast_2d(np.asarray(gains, dtype=float))
    return {
        "restarts": int(g.shape[0]), "winner": int(winner),
        "held_out": stats(held_out), "search": stats(search),
        "gains": {n: {"min": float(g[:, j].min()), "max": float(g[:, j].max()),
                      "max_over_min": float(g[:, j].max() / g[:, j].min())}
                  for j, n in enumerate(space.names)},
        "best_gains": [space.params(row) for row in g],
        "at_bounds": [[b["gain"] for b in space.at_bounds(row)] for row in g],
    }


Evaluate = Callable[[dict[str, np.ndarray]], dict[str, dict[str, Any]]]
"""{label: gains} -> {label: {"objective": value, ...}} in one batched call (held-out seeds)."""


def restart_spread(space: SearchSpace, bests: Sequence[tuple[optuna.trial.FrozenTrial, str] | None],
                   winner: int, evaluate: Evaluate, extra: dict[str, np.ndarray]
                   ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Every restart's best, and the ``extra`` gain sets, through ``evaluate`` in one call:
    the :func:`spread` block of ``best.json`` (with ``winner`` and the restarts that ``ran``)
    and the evaluations by label (``restart <r>`` and the labels of ``extra``)."""
    ran = [r for r, b in enumerate(bests) if b is not None]
    each = {f"restart {r}": space.vector(bests[r][0].params) for r in ran}
    evaluated = evaluate({**each, **extra})
    block = spread(space, np.array(list(each.values())), [bests[r][0].values[0] for r in ran],
                   [evaluated[k]["objective"] for k in each], ran.index(winner) if winner in ran else 0)
    block.update(winner=winner, ran=ran)
    return block, evaluated


def plot_restarts(studies: Sequence[optuna.Study], paper_objective: float | None, path: Any,
                  title: str) -> Any:
    """Best so far against trials, one line per restart (the spread of the search)."""
    from tuning.report import finish_objective_plot, pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for r, study in enumerate(studies):
        done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        v = np.array([t.value for t in done if t.values is not None and len(t.values) == 1])
        if len(v):
            ax.step(np.arange(1, len(v) + 1), np.minimum.accumulate(v), where="post", lw=1.2,
                    label=f"restart {r}")
    return finish_objective_plot(fig, ax, path, title, "trials of the restart",
                                 "best objective so far (search seeds)", paper_objective, "k",
                                 fontsize=7, ncol=2)
