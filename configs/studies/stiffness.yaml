# Study `stiffness` (capri study stiffness): the joint stiffness k from 5 to 500 N m/rad.
# The controllers know the plant at every point (belief = plant); the paper's trajectory-1
# gains are evaluated frozen and re-tuned at every k. Schema: tuning/experiments/studies/spec.py.
title: Joint stiffness
question: |
  "(3) However, when the joint stiffness is sufficiently large, the controllers that do not
  take into account the joint flexibility in the design can, in certain cases, behave as well
  as those that incorporate it. Thus, future experimental work with a smaller joint stiffness
  is needed." (abstract)
  Below which stiffness do the flexible-joint designs (SPB, C1, C3, C4) beat SLI by 2x in err2
  with re-tuned gains, and where does SLI fail?
axes:
  plant.k: {log: [5.0, 500.0], points: 13, label: "k (N m/rad)"}
nominal: {plant.k: 50.0}
controllers: [pd, sli, spb, c1, c2, c3, c4]
trajectories: [1, 2, 3]
artefacts: [ideal, paper]
seeds: 4
gains:
  frozen: "paper:1"
  retune: {trials: 16, batch_size: 8, seeds: 1, sampler: tpe, restarts: 2}   # restarts: the intervals
quick:
  axes: {plant.k: [20.0, 50.0]}
  controllers: [sli, c4]
  trajectories: [1]
  seeds: 2
  scenario: {sim.T: 2.0}
  gains: {retune: {trials: 4, batch_size: 4, seeds: 1}}
