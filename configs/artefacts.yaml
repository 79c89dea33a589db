# Artefact profiles (capri-artefacts.md section 6). A profile lists only what differs from
# the defaults of capri_gym/artefacts/config.py (every stage off, 7.5 N m limit); a stage
# named with `{}` is enabled at its document defaults. `base` inherits another profile.
profiles:
  ideal: {}
  paper:
    encoders: {}
    potentiometer: {}
    velocity: {}
    tachometers: {}
    dac: {}
