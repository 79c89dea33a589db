# Study `period` (capri study period): the control period from 0.2 to 5 ms (values that
# divide the 20 s episode), RK4 substeps of at most 0.5 ms (axis sim.period), on ideal sensors
# and two rig models; the re-tuned cells run two restarts (16 trials each) for intervals.
title: Sampling period
question: |
  "Some measurements have shown that the sampling period (1 ms) could have been decreased to
  0.5 ms." (section 4.8) Controller 2 could not be stabilised at 1 ms; the specification's
  reference finds that it converges at 0.2 ms (capri-model.md, checks).
  Which controllers survive a slower loop, and which need a faster one? The largest period at
  which each controller keeps err2 within 2x of its 1 ms value (re-tuned), and whether C2 is
  stabilisable at 0.2 ms with the artefacts on.
axes:
  sim.period: {values: [0.0002, 0.00025, 0.0004, 0.0005, 0.0008, 0.001, 0.00125, 0.002, 0.0025, 0.004, 0.005],
               label: "Ts (s)"}
nominal: {sim.period: 0.001}
controllers: [pd, sli, spb, c1, c2, c3, c4]
trajectories: [1, 2, 3]
artefacts: [ideal, paper, all_nosat]   # all_nosat: the rig without tachometer clipping (a second rig model)
seeds: 4
gains:
  frozen: "paper:1"
  retune: {trials: 16, batch_size: 8, seeds: 1, sampler: tpe, restarts: 2}   # restarts: the intervals
quick:
  axes: {sim.period: [0.0005, 0.001]}
  controllers: [sli, c2]
  seeds: 2
  artefacts: [paper]
  scenario: {sim.T: 2.0}
  gains: {retune: {trials: 4, batch_size: 4, seeds: 1}}
