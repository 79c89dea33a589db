"""Automatic gain tuning of the paper's controllers, and gain transfer across trajectories.

The library: data flow of ``tune`` (:func:`tuning.tune.tune`): config (:mod:`tuning.config`)
-> objective (:mod:`tuning.objective`, gains (N, G) -> costs (N,)) -> batched evaluator
(:mod:`tuning.evaluator`, one :func:`capri_gym.rollout.run_scenario` call per batch, metrics
only) -> the engine (:mod:`tuning.engine`: restarts, Optuna samplers or its CMA-ES, batched
ask/tell; storages in :mod:`tuning.storage`) -> run directory (:mod:`tuning.tune`,
:mod:`tuning.restarts`, :mod:`tuning.report`) -> transfer matrix (:mod:`tuning.transfer`).
Stage 1, the cvxpy pole placement, is :mod:`tuning.poles`; a run on a training set (several
trajectories, a family, plant draws) is :mod:`tuning.tune_set`; the command lines'
options become runs in :mod:`tuning.launch`.

The experiments on top of it (studies, identification, the transfer answer, the tuner's own
convergence) are :mod:`tuning.experiments`; the library never imports them.

Example
-------
>>> from capri_gym.controllers import get_controller
>>> from tuning.space import SearchSpace
>>> SearchSpace.from_spec(get_controller("sli").spec).names
('lam1', 'lam2', 'kd11', 'kd22')
"""
