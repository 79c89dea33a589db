# Study `identify` (capri study identify): which model explains the experiment?
# The knobs and their ranges were fixed before any fit, each from the specifications'
# registers (capri-artefacts.md section 10, capri-model.md section 13) and the rig's physics.
# One joint fit of the knobs and of the registers (as categorical knobs) to every column of
# Tables 1-2 (paper gains; a column whose gains equal another's is dropped), validated by
# leaving one controller out and one trajectory out; a power test runs the same pipeline on
# synthetic tables at known truths first.
# Format: tuning/experiments/identify/study.py. The default profiles stay as they are: the fitted
# point is written as a named profile under results/studies/identify/, never as a default.
identify:
  title: Which model explains the experiment?
  question: |
    With exact sensors the model-based controllers are 10^3-10^4 times better than the real rig;
    with the default artefacts C4 lands on the paper's 9 while C1 diverges and C3 is 15x off.
    Which of the unknowns the paper leaves open do its published tables pin down, which can they
    not, and could this method have found a rig model from tables like these at all?
  controllers: [pd, sli, spb, c1, c2, c3, c4]
  # The model that is fitted: the default artefacts plus motor friction (its levels are knobs).
  base: {artefacts: paper, artefacts.friction: {}}
  # Baseline rows of every validation table (their own scenario, no knobs).
  rows:
    ideal: {artefacts: ideal}
    default: {artefacts: paper}
  seeds: [0]                  # noise seed of the fit (every search)
  check_seeds: [10, 11, 12]   # the report's seeds: validation rows and held-out folds
  noise_sets: 8               # seed sets (20, 21, ...) of the loss noise at the best point
  # 240 trials per restart: TPE over 9 knobs and 11 registers (16 random start-up trials).
  # The convergence curves (results/studies/identify/convergence) give CMA-ES at 384 trials
  # per restart (TPE does not converge within 768); the committed results predate them, and
  # this budget changes with their rerun.
  fit: {trajectories: [1, 2, 3], trials: 240, restarts: 3, sampler: tpe, seed: 0, batch: 16}
  cv: {trials: 240, loco: true, loto: true}   # every fold gets a restart's budget
  # Mean squared log10(simulated / paper): err2 weight 1, err1 0.25; a cell the paper prints
  # as x (C1 3/1, C2) must fail (weight 1); a failure where the paper is finite counts as 3 decades.
  loss: {err2: 1.0, err1: 0.25, fail: 1.0, cap_decades: 3.0}
  ensemble: {tolerance: 0.05, noise_factor: 2.0}
  slices: {points: 9}
  # Synthetic truths (the joint fit's best point on the paper's tables is added as a fourth):
  # the default profile, a point drawn from the knobs' box, and a rig off the defaults in
  # knobs and registers. Target seeds 100, 101; scatter at two levels, the paper fit's residual
  # (upper bound) and the printed precision (lower bound): tuning/experiments/identify/power.py.
  power:
    seeds: [100, 101]
    scatter: [residual, rounding]
    truths:
      default: {}
      drawn: {draw: 1}
      off-default:
        knobs: {k_true: 0.85, J22_true: 1.2, coulomb: 0.25, clip: 9.5, pot_sigma: 0.003, delay: 0.0005}
        registers: {M3_M4_variant: two_rotors, M8_phase: integral}
  knobs:
    clip:
      field: tachometers.clip_speed
      range: [5.0, 14.0]
      default: 6.981
      unit: rad/s (link)
      why: >-
        A5: 6 V/krpm into +-10 V clips at 6.98 rad/s link side; a 6.5-8.5 rad/s reading of the
        scaling is plausible, and 14 rad/s (twice the nominal) is beyond trajectory 1's peak
        joint speeds (7.2 rad/s), i.e. no clipping.
    pot_sigma:
      field: artefacts.potentiometer.sigma
      range: [0.0, 5.0e-3]
      default: 1.5e-3
      unit: rad RMS
      why: >-
        A3: 5 mV of white noise on a 10 V / 340 deg potentiometer is 1.5 mrad; capri-artefacts.md
        9.2 spans 0-5 mrad (a noisy wiper or ground loop gives a few mV more).
    cutoff:
      field: artefacts.velocity.cutoff_hz
      range: [12.5, 200.0]
      log: true
      default: 50.0
      unit: Hz
      why: >-
        A4: the p12' estimate is a backward difference with a first-order low-pass; 12.5 Hz (just
        above trajectory 1's 1.4 Hz and its harmonics) to 200 Hz (a fifth of the 1 kHz rate).
    coulomb:
      field: artefacts.friction.Fc
      range: [0.0, 0.5]
      default: 0.0
      unit: N m (link, both chains)
      why: >-
        A10: 0-0.02 N m Coulomb friction per motor (motor side, 9.4) is 0-0.5 N m at the link
        through the 1:25 reduction; small DC motors with brushes and a belt chain sit there.
    viscous:
      field: artefacts.friction.b
      range: [0.0, 0.025]
      default: 0.0
      unit: N m s/rad (link)
      why: >-
        A10: 1e-5 N m s/rad per motor (motor side) is 6.25e-3 at the link (x 625); up to 4x that
        covers bearing and belt damping of a chain of this size.
    k_true:
      field: true.k
      range: [0.7, 1.3]
      default: 1.0
      unit: true / belief
      why: >-
        The joint stiffness is given as 50 N m/rad in the text, without a measurement: a spring
        of a belt-and-cable chain is known to +-30 % at best (A11 uses +-10 % per seed).
    a2_true:
      field: true.a2
      range: [0.85, 1.15]
      default: 1.0
      unit: true / belief
      why: >-
        a2 is the centre-of-mass distance of link 2 (0.15 m, given): a computed, not measured,
        value; +-15 % is 2 cm, the size of the motor and pulley offsets on the link.
    J22_true:
      field: true.J22
      range: [0.7, 1.3]
      default: 1.0
      unit: true / belief
      why: >-
        J22 is derived from the rotor, shaft and pulley inertias (M3: the second 'I_M = 7e-6' is
        itself a reading); +-30 % covers the alternative readings of the chain.
    delay:
      field: artefacts.delay_s
      range: [0.0, 1.0e-3]
      step: 2.5e-4
      default: 0.0
      unit: s
      why: >-
        A9: the paper says the period could have been 0.5 ms, so a computation delay of up to one
        1 ms period is possible; sampled on a 0.25 ms grid (the RK4 substep must divide it).
  registers:
    M3_M4_variant:
      field: plant
      values: [chain25, two_rotors, chain50a, chain50b]
      why: "inertia variant (true plant and belief): identical chains 1:25 (default), 7e-6 as rotor 2, 1:50 as rho1 = 1/5 or rho2 = 1/20"
    M7_saturation:
      field: artefacts.saturation
      values: [[7.5, 7.5], null, [15.0, 15.0], [7.5, 4.75]]
      why: "link-side torque limits (N m): 2.4 A x Kt (default), none, 15/15, 7.5/4.75"
    M5_gain_scale:
      field: controller.gain_scale
      values: [0.25, 1.0, 0.5]
      why: "torque-type gains as motor-side N cm (x0.25, default), link-side N m (x1), or x0.5"
    M6_kc:
      field: controller.kc
      values: [null, 50.0]
      why: "C2's inner stiffness kc = k / gain_scale = 200 (default) or kc = k = 50"
    M8_phase:
      field: trajectory.phase
      values: [literal, integral]
      why: "sin(f t) as printed, theta = f(t) t (default), or theta = integral of f"
    M9_a:
      field: trajectory.a
      values: [14.0, 1.4]
      why: "ramp rate a = 14 1/s as printed (default) or 1.4"
    M10_square:
      field: trajectory.square
      values: [symmetric, offset]
      why: "trajectory 3's square wave +-0.8 rad (default) or 0..0.8 rad (trajectory 3 only)"
    M11_traj3_filter:
      field: trajectory.n
      values: [5, 1]
      why: "trajectory 3's filter (b/(s+b))^5 (default) or b/(s+b) as printed (trajectory 3 only)"
    M12_spb_correction:
      field: controller.spb_correction
      values: [velocity, position]
      why: "SPB correction kp (p12' - p22') (default) or kp (p12 - p22) as printed"
    M13_rigid_joint2:
      field: controller.rigid_joint2
      values: [d22+J22, d22]
      why: "SLI/SPB rigid joint-2 inertia d22 + J22 (default) or d22"
    M14_c4_base:
      field: controller.c4_base
      values: [p12d, p12]
      why: "C4's base of p22d: p12d (default, eq 5) or p12"
  quick:
    controllers: [sli, c2, c4]
    seeds: [0]
    check_seeds: [5]
    noise_sets: 2
    sim: {T: 4.0}
    fit: {trajectories: [1, 2, 3], trials: 8, restarts: 2, sampler: tpe, seed: 0, batch: 4}
    cv: {trials: 4, loco: true, loto: true}
    slices: {points: 3}
    ensemble: {tolerance: 0.05, noise_factor: 2.0}
    power: {seeds: [100], scatter: [residual], truths: {default: {}}}
    registers:
      M5_gain_scale: {field: controller.gain_scale, values: [0.25, 1.0, 0.5]}
      M9_a: {field: trajectory.a, values: [14.0, 1.4]}
      M14_c4_base: {field: controller.c4_base, values: [p12d, p12]}
      M11_traj3_filter: {field: trajectory.n, values: [5, 1]}
