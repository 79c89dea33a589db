"""``capri study identify``: which rig model explains the paper's Tables 1-2.

``study`` (the study file, the knobs and registers, the batched cell evaluator, the loss),
``pipeline`` (the whole identification in order),
``search`` (a point of the model as the tuning engine's vector and objective), ``fit`` (the
joint fit, its analysis and the cross-validation folds), ``power`` (the power test on synthetic
tables) and ``report`` (README, figures, data files, the fitted profile).
"""
