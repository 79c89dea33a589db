# Artefact profile 'identify-joint-fit': the best point of `capri study identify`
# (joint fit to Tables 1-2, paper gains). A study result, never a default: use it with --artefacts FILE.
# capri-gym 0.1.0, git commit 9889010eb939a64df604637c99847bf0740cd134, fit seeds [0], loss 0.4662, 2026-12-25T13:36:42+00:00.
# The true-versus-belief plant errors and the registers are in joint_fit.json.
base: paper
friction:
  Fc: 0.31733272738881113
  b: 0.0011560310503401468
saturation:
- 7.5
- 7.5
tachometers:
  range_v: 19.117959621650407
potentiometer:
  sigma: 0.00016064726228021657
velocity:
  cutoff_hz: 130.73042275663715
delay_s: 0.00025
