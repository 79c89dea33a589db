# Study `sensors` (capri study sensors): better p12 and p12' measurements against the rig's
# chain (the `paper` profile: potentiometer 1.5 mrad RMS, 50 Hz p12' estimate, clipping
# tachometers). One change at a time, then all three together, on the three trajectories; the
# re-tuned cells run two restarts (16 trials each) for intervals over restarts and seeds. The
# sensor changes are made on the default rig model only: on another base profile the sweep's
# "rig" point would not be that model's chain.
title: Sensors
question: |
  "The main limitation of the nonlinear controllers 1, 2, 3, 4, and SPB is due to the input
  magnitude and/or chattering. Although chattering may be reduced by better measurement of
  p12 and p12' (for instance, replacing the potentiometer by an incremental encoder), the size
  of the input is a more serious problem." (section 5)
  By what factor does each controller's chattering drop, and do C1 and C3 become competitive?
sweeps:
  - name: rig
    axes:
      artefacts.potentiometer.sigma: {values: [0.0015], label: "potentiometer sigma (rad)"}
  - name: encoder
    axes:
      sensors.p12_encoder_lines: {values: [250, 500, 1000, 2500, 5000, 10000], label: "p12 encoder lines/rev"}
  - name: cutoff
    axes:
      artefacts.velocity.cutoff_hz: {values: [10.0, 25.0, 50.0, 100.0, 200.0, 1000.0], label: "p12' cut-off (Hz)"}
  - name: clipping
    axes:
      artefacts.tachometers.clip: {values: [true, false], label: "tachometer clipping"}
  - name: combined
    axes:
      sensors.p12_encoder_lines: {values: [5000], label: "p12 encoder lines/rev"}
      artefacts.velocity.cutoff_hz: {values: [100.0], label: "p12' cut-off (Hz)"}
      artefacts.tachometers.clip: {values: [false], label: "tachometer clipping"}
nominal: {artefacts.potentiometer.sigma: 0.0015, artefacts.velocity.cutoff_hz: 50.0,
          artefacts.tachometers.clip: true}
controllers: [pd, sli, spb, c1, c3, c4]
trajectories: [1, 2, 3]   # the paper measured the chattering on trajectory 1; 2 and 3 for coverage
artefacts: [paper]
seeds: 4
gains:
  frozen: "paper:1"
  retune: {trials: 16, batch_size: 8, seeds: 1, sampler: tpe, restarts: 2}   # restarts: the intervals
quick:
  sweeps:
    - name: rig
      axes: {artefacts.potentiometer.sigma: [0.0015]}
    - name: combined
      axes:
        sensors.p12_encoder_lines: [5000]
        artefacts.velocity.cutoff_hz: [100.0]
        artefacts.tachometers.clip: [false]
  controllers: [sli, c3]
  trajectories: [1]
  seeds: 2
  scenario: {sim.T: 2.0}
  gains: {retune: {trials: 4, batch_size: 4, seeds: 1}}
