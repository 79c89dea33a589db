"""Automatic gain tuning of the paper's controllers, and gain transfer across trajectories.

Data flow of ``tune``: config (:mod:`tuning.config`) -> objective (:mod:`tuning.objective`,
gains (N, G) -> costs (N,)) -> batched evaluator (:mod:`tuning.evaluator`, one
``capri_gym.rollout_batch`` call per batch) -> Optuna/scipy (:mod:`tuning.engine`, storages
in :mod:`tuning.storage`) -> run directory (:mod:`tuning.run`, :mod:`tuning.report`) ->
transfer matrix (:mod:`tuning.transfer`). Stage 1, the cvxpy pole placement, is
:mod:`tuning.poles`.
"""
