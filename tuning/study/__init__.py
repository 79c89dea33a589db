"""Optimisation loops on one Optuna study: batch ask/tell, scipy DE + local polish, workers.

Every sampler records its evaluations as trials of the same study (so resume, workers,
``trials.csv`` and the history plot work the same for all of them):

- Optuna TPE, CMA-ES and random: ask ``batch_size`` trials, evaluate their gain vectors in
  ONE call of the objective (one batched-evaluator call of batch x seeds lanes), tell them;
- scipy: ``differential_evolution(vectorized=True)`` on the unit cube of the search space
  (each generation one call), then Nelder-Mead or Powell from the best point; each
  evaluation is added to the study with ``add_trials``.

Enqueued trials (stage-1 and paper gains) are evaluated first by every sampler. A trial's
criteria are stored as its user attribute ``criteria`` (one write per trial). With
``workers`` > 1 the budget is split between processes that share the storage.

Modules: :mod:`~tuning.study.setup` (budget, samplers, creating the study),
:mod:`~tuning.study.loops` (the batch ask/tell loop and scipy DE) and
:mod:`~tuning.study.workers` (a worker's job, worker processes, progress bar).
"""

from tuning.study.loops import optimize, optimize_de
from tuning.study.setup import Budget, derived_seed, make_sampler, prepare_study, trial_constraints
from tuning.study.workers import Job, run_job, run_study

__all__ = ["Budget", "Job", "make_sampler", "derived_seed", "prepare_study", "run_job", "run_study",
           "optimize", "optimize_de", "trial_constraints"]
