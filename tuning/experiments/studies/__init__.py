"""Studies of the questions the paper left open: a study file varies Scenario fields by their
dotted names, and every point is evaluated with the paper's gains frozen and re-tuned there.

- :mod:`tuning.experiments.studies.spec`: the study file, strict validation, the points;
- :mod:`tuning.experiments.studies.cells`: cells, waves, the content-hash cache, local pool
  and Dask;
- :mod:`tuning.experiments.studies.table`: the table of cells (one row per cell and gain set),
  its data files;
- :mod:`tuning.experiments.studies.answers`: each study's answer from its table, the rules
  (``numbers``) apart from the Markdown (``lines``);
- :mod:`tuning.experiments.studies.figures`: every figure, from the rows and the numbers;
- :mod:`tuning.experiments.studies.run`: ``capri study NAME`` end to end.
"""
