"""``capri study identify``: which rig model explains the paper's Tables 1-2.

- :mod:`tuning.experiments.identify.study`: the study file, its knobs and registers, the loss;
- :mod:`tuning.experiments.identify.fit`: the fit, ensemble, slices, verdicts, validation and
  leave-one-trajectory-out folds;
- :mod:`tuning.experiments.identify.report`: README, figures, data files, the fitted profile.
"""
