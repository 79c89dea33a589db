# Study `stiffness_models` (capri study stiffness_models): the stiffness question under three
# rig models, with intervals. The same grid, controllers and trajectories as `stiffness`, on
# the default rig profile (`paper`), the bound the identification study leaves open
# (`all_nosat`: tachometers without clipping) and the identification study's fitted profile
# (sensors, friction and delay; a study result, never a default). Re-tuned cells run two
# restarts of the first studies' budget (16 trials each, TPE), so every re-tuned err2 has an
# interval over restarts and seeds. Schema: tuning/experiments/studies/spec.py.
title: Joint stiffness under three rig models
question: |
  "(3) However, when the joint stiffness is sufficiently large, the controllers that do not
  take into account the joint flexibility in the design can, in certain cases, behave as well
  as those that incorporate it. Thus, future experimental work with a smaller joint stiffness
  is needed." (abstract)
  Below which stiffness do the flexible-joint designs (SPB, C1, C3, C4) beat SLI by 2x in err2
  with re-tuned gains, and does the answer depend on the rig model?
axes:
  plant.k: {log: [5.0, 500.0], points: 13, label: "k (N m/rad)"}
nominal: {plant.k: 50.0}
controllers: [pd, sli, spb, c1, c2, c3, c4]
trajectories: [1, 2, 3]
artefacts: [paper, all_nosat, results/studies/identify/fitted_profile.yaml]
seeds: 4
report: {kind: stiffness}
gains:
  frozen: "paper:1"
  retune: {trials: 16, batch_size: 8, seeds: 1, sampler: tpe, restarts: 2}
quick:
  axes: {plant.k: [20.0, 50.0]}
  controllers: [sli, c4]
  trajectories: [1]
  seeds: 2
  scenario: {sim.T: 2.0}
  gains: {retune: {trials: 4, batch_size: 4, seeds: 1, restarts: 2}}
