"""Studies of the questions the paper left open: a study file varies Scenario fields by their
dotted names, and every point is evaluated with the paper's gains frozen and re-tuned there.

- :mod:`tuning.studies.spec`: the study file, strict validation, the points;
- :mod:`tuning.studies.engine`: cells, waves, the content-hash cache, local pool and Dask;
- :mod:`tuning.studies.report` and :mod:`tuning.studies.answers`: table, figures, the answers;
- :mod:`tuning.studies.run`: ``capri study NAME`` end to end.
"""
