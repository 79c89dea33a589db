"""The one tuning engine: every study's ask/evaluate/tell loop, its restarts and workers.

A run is R restarts (independent studies of the same problem, each with its own sampler
seed; restart 0 is the study's own name, restart r ``<name>:r<r>``). Every sampler records
its evaluations as trials of its restart's study, so resume, workers, ``trials.csv`` and the
plots work the same for all of them:

- Optuna TPE, CMA-ES and random: each restart asks ``batch_size`` trials, and the round's
  trials of EVERY restart are evaluated in ONE call of the objective (restarts x batch x
  seeds lanes), then told;
- the engine's CMA-ES (``cma``, :mod:`~tuning.engine.cma`): one generation per restart and
  round, from the best enqueued gains, with IPOP restarts, its state stored in the study;
- scipy: ``differential_evolution(vectorized=True)`` on the unit cube of the search space
  (each generation one call), then Nelder-Mead or Powell from the best point, restart by
  restart; each evaluation is added to the study with ``add_trials``.

Enqueued trials (stage-1, paper and random start gains) are evaluated first. A trial's
criteria are stored as its user attribute ``criteria``; on a study one process owns, each
round's trials are written in a background thread while the next round is evaluated. With
``workers`` > 1 the budget is split between processes that share the storage (``cma``: each
worker runs whole restarts).

Modules: :mod:`~tuning.engine.setup` (budget, samplers, creating the studies),
:mod:`~tuning.engine.loops` (the rounds of batch ask/tell, the writer, scipy DE),
:mod:`~tuning.engine.cma` (the CMA-ES lane), :mod:`~tuning.engine.recover` (trials of dead
workers) and :mod:`~tuning.engine.workers` (a worker's job, worker processes, progress bar).
"""

from tuning.engine.loops import optimize, optimize_de
from tuning.engine.setup import (
    Budget,
    derived_seed,
    make_sampler,
    prepare_restarts,
    prepare_study,
    restart_names,
    startup_trials,
    trial_constraints,
)
from tuning.engine.workers import Job, best_value, run_job, run_study

__all__ = ["Budget", "Job", "make_sampler", "derived_seed", "prepare_study", "prepare_restarts",
           "restart_names", "startup_trials", "run_job", "run_study", "best_value", "optimize",
           "optimize_de", "trial_constraints"]
