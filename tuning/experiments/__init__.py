"""Experiments built on the tuning library: the layer above :mod:`tuning`.

The library (:mod:`tuning` without this sub-package) tunes gains; the experiments ask questions
with it and write the committed reports. Imports go one way: these modules import the library,
the library never imports them (``tests/test_architecture.py`` checks it).

- :mod:`tuning.experiments.studies`: ``capri study NAME``, the paper's open questions
  (stiffness, period, sensors, uncertainty) over dotted Scenario axes;
- :mod:`tuning.experiments.identify`: ``capri study identify``, which rig model explains
  Tables 1-2;
- :mod:`tuning.experiments.transfer_answer`: ``python -m tuning.experiments.transfer_answer``,
  how tuned gains transfer to other trajectories (``results/tuning/transfer/``);
- :mod:`tuning.experiments.convergence` and :mod:`tuning.experiments.repeat`: the tuner
  itself measured, best-so-far against trials and reruns with other sampler seeds
  (``results/tuning/convergence/``).
"""
