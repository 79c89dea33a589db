# Artefact profile 'identify-fitted': the best point of `capri study identify` (fitted on trajectory 1 of the paper's
# Table 1, paper gains). A study result, never a default: use it with --artefacts FILE.
# capri-gym 0.1.0, git commit 40df94484ee930a51304d9480025d690ffad0466, seeds [0, 1, 2], loss 0.07204, 2026-12-17T10:41:54+00:00.
# The true-versus-belief plant errors of the fit are in fitted.json (scenario overrides).
base: paper
friction:
  Fc: 0.34424118126859227
  b: 0.0011562348004056418
tachometers:
  range_v: 13.774250585572704
potentiometer:
  sigma: 0.004062126942798649
velocity:
  cutoff_hz: 189.4995137856564
delay_s: 0.001
