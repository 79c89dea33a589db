"""The committed transfer answer (``results/tuning/transfer/``): how gains tuned on one
trajectory, on a set or on a family carry over to the others.

- :mod:`tuning.experiments.transfer_answer.compute`: the tuning runs and the evaluation matrix,
  ``answer.json``;
- :mod:`tuning.experiments.transfer_answer.report`: tables, figures and README from it.

``python -m tuning.experiments.transfer_answer [--quick]`` computes ``answer.json``;
``python -m tuning.experiments.transfer_answer.report [DIR]`` then writes the tables and README.
"""
