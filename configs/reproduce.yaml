# The paper reproduction (`capri reproduce`, capri_gym/reproduce/): the experiment matrix,
# the paper's published numbers, the specification's reference values and the decision
# thresholds of the findings scorecard. Unknown keys are errors. Values of err1/err2 are in
# the paper's unit 1e-4 rad^2 s (capri-model.md section 10).

experiment:
  controllers: [pd, sli, spb, c1, c2, c3, c4]
  trajectories: [1, 2, 3]
  # "own": the paper's column of the trajectory run (re-tuned gains); 1: trajectory-1 gains
  # (the bracketed values of Tables 1-2). Columns whose gain vectors are identical run once.
  gains: [own, 1]
  T: 20.0
  saturation: [7.5, 7.5]      # link-side N m (2.4 A), capri-model.md section 5 [CHOICE]
  artefacts: [ideal, paper]   # (a) exact state; (c) the default artefacts
  seeds: 8                    # seeds 0..K-1 for random profiles; deterministic ones run seed 0
  # A column counts as failed in the scorecard when at least this fraction of its seeds failed.
  fail_fraction: 0.5
  transient:                  # Figs 21-32: trajectory 1, p12(0) = p22(0) = 0.4 rad
    controllers: [pd, sli, spb, c1, c3, c4]
    trajectory: 1
    tolerance: 0.02           # rad: |e12(offset) - e12(zero)| stays below it after the transient
    figure_T: 2.0             # s shown in the transient figures
  # Runs outside the paper's matrix that the specification tabulates.
  extra:
    - {controller: pd, trajectory: 2, gains: 1, saturation: null, artefacts: [ideal],
       note: "no saturation: capri-model.md section 11 reference row"}

# Tables 1-2 as printed: per controller and metric, trajectory 1 holds one value, trajectories
# 2 and 3 hold [re-tuned gains, trajectory-1 gains (bracketed)]; x = not stabilised, null = not
# printed (C3's bracketed err1 on trajectory 2 is missing in the source).
paper:
  pd:  {label: PD,
        err1: {"1": 0.346, "2": [1.4, 1.6], "3": [0.3, 0.3]},
        err2: {"1": 84.5, "2": [360, 1000], "3": [50, 50]}}
  sli: {label: SLI,
        err1: {"1": 0.11, "2": [0.02, 0.034], "3": [0.055, 0.055]},
        err2: {"1": 37.9, "2": [40, 51], "3": [30, 30]}}
  spb: {label: SFB,          # printed "SFB"; the singular-perturbation controller SPB
        err1: {"1": 0.23, "2": [0.3, 0.3], "3": [0.04, 0.04]},
        err2: {"1": 12, "2": [1300, 1300], "3": [12.5, 12.5]}}
  c1:  {label: Controller 1,
        err1: {"1": 0.6, "2": [0.5, 0.5], "3": [0.19, x]},
        err2: {"1": 9, "2": [160, 160], "3": [93, x]}}
  c2:  {label: Controller 2,
        err1: {"1": x, "2": [x, x], "3": [x, x]},
        err2: {"1": x, "2": [x, x], "3": [x, x]}}
  c3:  {label: Controller 3,
        err1: {"1": 0.34, "2": [0.3, null], "3": [0.135, 0.135]},
        err2: {"1": 12, "2": [75, 173], "3": [30, 30]}}
  c4:  {label: Controller 4,
        err1: {"1": 0.64, "2": [0.224, 0.6], "3": [0.19, 0.19]},
        err2: {"1": 9, "2": [70, 150], "3": [15, 15]}}

# The paper's figure numbers: [trajectory 1, 2, 3] (Figs 3-20) and [zero, offset initial
# state] on trajectory 1 (Figs 21-32). Controller 2 has no figure.
figures:
  runs: {pd: [3, 4, 5], sli: [6, 7, 8], spb: [9, 10, 11], c1: [12, 13, 14], c3: [15, 16, 17],
         c4: [18, 19, 20]}
  transients: {pd: [21, 22], sli: [23, 24], spb: [25, 26], c1: [27, 28], c3: [29, 30],
               c4: [31, 32]}

# What an implementation of the specifications must give. Keys "traj/gains column";
# values [err1, err2] or [err1, err2, failed seeds of 8]; x = failed in every seed.
references:
  ideal:    # capri-model.md section 11 (case (a), zero initial state, saturation 7.5/7.5)
    source: "capri-model.md section 11"
    err:
      pd:  {"1/1": [1.384, 219.5], "2/2": [3.582, 5284], "3/3": [0.297, 54.4]}
      sli: {"1/1": [0.00234, 36.6], "2/2": [0.0632, 232], "2/1": [0.0190, 252], "3/3": [0.00908, 17.8]}
      spb: {"1/1": [0.0371, 17.8], "2/2": [0.178, 125], "3/3": [0.242, 88.0]}
      c1:  {"1/1": [1.8e-4, 0.0039], "2/2": [9.5e-4, 1.11], "3/3": [8.9e-5, 0.021]}
      c2:  {"1/1": x, "2/2": x, "3/3": x}
      c3:  {"1/1": [1.2e-4, 0.0011], "2/2": [1.9e-4, 0.081], "3/3": [8.4e-5, 0.0013]}
      c4:  {"1/1": [2.7e-4, 0.0031], "2/2": [7.6e-4, 0.0039], "3/3": [1.9e-4, 0.0007]}
    extra:  # same order as experiment.extra
      - [4.688, 1486]
    transient: {pd: 0.67, sli: 0.27, spb: 1.01, c1: 0.21, c3: 0.21, c4: 0.23}   # s
  paper:    # capri-artefacts.md section 7.4, case (c), means over seeds 0-7
    source: "capri-artefacts.md section 7.4, case (c)"
    err:
      pd:  {"1/1": [1.67, 226], "2/2": [3.55, 5280], "2/1": [6.11, 2140, 4], "3/3": [22.5, 99.2]}
      sli: {"1/1": [0.442, 34.8], "2/2": [0.783, 257, 7], "2/1": [0.485, 299], "3/3": [13.7, 81.6]}
      spb: {"1/1": [1.28, 22.7], "2/2": [1.05, 137], "3/3": [24.5, 81.0]}
      c1:  {"1/1": x, "2/2": [25.2, 939], "3/3": [221, 390], "3/1": [225, 271]}
      c2:  {"1/1": x, "2/2": x, "2/1": x, "3/3": x}
      c3:  {"1/1": [12.7, 188], "2/2": [1.50, 13.7], "2/1": [2.16, 66.2], "3/3": [45.1, 142]}
      c4:  {"1/1": [2.22, 9.30], "2/2": [1.43, 5.59], "2/1": [1.37, 2.88], "3/3": [40.7, 65.4]}
    chattering2:   # A per sample, Ic2
      pd:  {"1/1": 0.0138, "2/2": 0.0164, "2/1": 0.0372, "3/3": 0.0073}
      sli: {"1/1": 0.0336, "2/2": 0.099, "2/1": 0.0446, "3/3": 0.0125}
      spb: {"1/1": 0.0425, "2/2": 0.0442, "3/3": 0.0343}
      c1:  {"2/2": 1.03, "3/3": 0.345}
      c3:  {"1/1": 0.243, "2/2": 0.278, "2/1": 0.493, "3/3": 0.109}
      c4:  {"1/1": 0.104, "2/2": 0.492, "2/1": 0.118, "3/3": 0.0884}

# Decision rules of the findings scorecard (capri_gym/reproduce/findings.py): thresholds.
scorecard:
  err_floor: 1.0          # err2 values both below this are indistinguishable at the paper's resolution
  similar_factor: 2.0     # "similar" err2: within this factor (or both below err_floor)
  similar_transient_s: 0.1
  similar_input: 0.2      # relative difference of the Ic2 RMS
  less_margin: 0.02       # "A chatters less than B": A < (1 - margin) B
  gain_invariance: 1.5    # SLI's err2 with re-tuned and trajectory-1 gains within this factor
  c1_worse_factor: 2.0    # "partly": trajectory-1 gains on trajectory 3 at least this much worse
  poor_factor: 2.0        # PD "poor": err2 above this times the median of the other controllers
  spb_ratio: 10.0         # SPB poor on trajectory 2: err2(t2) / err2(t1) at least this (paper: 108)
  spb_ratio_partly: 3.0
  transient_s: 0.5        # "about 0.5 s": within a factor transient_factor of it
  transient_factor: 3.0
  transient_err2: 0.1     # err2 after the transient equal to the zero-state run within 10 %

# First suspect when a finding is not (fully) reproduced, per case: an item of the ambiguity
# register (capri-model.md section 13, "M#") or of the artefact choice register
# (capri-artefacts.md section 10, "A#"), with the reason. Used as text only, never to tune.
suspects:
  c2_c3:
    ideal: "M6 (kc = k / gain_scale = 200): with kc = k = 50 C2 converges at 1 ms"
    artefacts: "M6 (kc = k / gain_scale = 200), as on the nominal model"
  sli_invariant:
    ideal: "M21 (trajectory 2 as printed): SLI's err2 on it is 6x the paper's already on the nominal model"
    artefacts: "A5 (tachometer clipping at 6.98 rad/s): SLI with its trajectory-2 gains falls into a saturated oscillation; then M21"
  c1_traj3:
    ideal: "M11 (traj-3 filter (b/(s+b))^5): the printed first-order filter gives velocity steps of 48 rad/s that the smooth filter removes"
    artefacts: "M11 (traj-3 filter), then A5 (clipping during the steps, peak speed 9.4 rad/s)"
  pd_poor:
    ideal: "M5 (gain units x 0.25): PD's errors on trajectory 1 are 2.6-4x the paper's; an effective gain of 0.5 comes close"
    artefacts: "M5 (gain units x 0.25)"
  spb_traj2:
    ideal: "M12 (SPB correction kp (p12' - p22') instead of the printed kp (p12 - p22)), then M13 (rigid joint-2 inertia)"
    artefacts: "M12 (SPB correction form), then M13"
  c3_c4:
    ideal: "A3/A4 (potentiometer noise and p12' estimate): with exact measurements neither input chatters"
    artefacts: "A5 (tachometer clipping): it multiplies C3's err2 by about 700 and C4's by 12 (capri-artefacts.md 8, item 7)"
  inputs:
    ideal: "A3/A4 (potentiometer noise and p12' estimate): the chattering of C1, C3, C4 comes from the potentiometer chain"
    artefacts: "A4 (cut-off of the p12' estimate, 50 Hz) and A3 (sigma_pot 1.5 mrad)"
  transients:
    ideal: "M18 (nonzero initial condition read as p12(0) = p22(0) = 0.4 rad, zero velocities)"
    artefacts: "A5 (tachometer clipping): C1 already fails on trajectory 1 from rest, and C3's clipping-triggered spikes keep the two runs of a seed apart; then M18"
