# Artefact profiles (capri-artefacts.md section 6). A profile lists only what differs from
# the defaults of capri_gym/artefacts/config.py (every stage off, 7.5 N m limit); a stage
# named with `{}` is enabled at its document defaults, `null` switches it off. `base`
# inherits another profile (stage mappings are merged key by key).
profiles:
  # (a) exact state, ideal actuator: only the 2.4 A (7.5 N m) limit.
  ideal: {}
  none: {base: ideal}
  # (c) all sensor stages and the DAC at the defaults; no delay, friction or mismatch.
  paper:
    encoders: {}
    potentiometer: {}
    velocity: {}
    tachometers: {}
    dac: {}
  all: {base: paper}
  # (c') variants of the tachometer stage.
  all_noburst:
    base: paper
    tachometers: {burst_v: 0.0}
  all_nosat:
    base: paper
    tachometers: {clip: false}
  # (d) the default artefacts plus unmodelled friction and plant/belief mismatch.
  realistic:
    base: paper
    friction: {}
    mismatch: {}
  all_mm_fr: {base: realistic}
  # (d') case (d) without tachometer clipping.
  all_nosat_mm_fr:
    base: realistic
    tachometers: {clip: false}
  # (b) one stage alone.
  enc:
    encoders: {}
  pot:  # potentiometer with the exact p12'
    potentiometer: {}
  vel:  # the p12' estimator on the exact p12
    velocity: {}
  potvel:
    potentiometer: {}
    velocity: {}
  tach:
    tachometers: {}
  tach_sat:  # clipping and burst only: no ripple, no additive noise
    tachometers: {ripple: 0.0, noise_v: 0.0}
  dac:
    dac: {}
  delay05:
    delay_s: 0.5e-3
  delay1:
    delay_s: 1.0e-3
  friction:
    friction: {}
  mismatch:
    mismatch: {}
