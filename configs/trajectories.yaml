# Defaults of the built-in reference trajectories (capri-model.md section 7, eqs 7-9).
# Every key is an option of capri_gym.trajectories.make_reference(spec, **options);
# all keys must be present, unknown keys are errors. [CHOICE]s are marked with their
# alternatives (capri-model.md section 13, items 8-11).

"1":   # p12d = amplitude sin(theta), p11d = -p12d
  phase: literal      # [CHOICE] theta = f(t) t ("sin(f t)" as printed); alternative: integral (theta = int_0^t f)
  a: 14.0             # [CHOICE] ramp rate of f = omega (1 - e^{-a t})^4 (1/s), as printed; alternative 1.4
  omega: 9.0          # final frequency (rad/s)
  amplitude: 0.8      # (rad)

"2":   # p12d = amplitude2 sin(2 theta), p11d = amplitude sin(theta)
  phase: literal      # [CHOICE] as trajectory 1
  a: 14.0             # [CHOICE] as trajectory 1 (1/s)
  omega: 9.0          # (rad/s)
  amplitude: 0.8      # p11d (rad)
  amplitude2: 0.4     # p12d (rad)

"3":   # p12d = (b/(s+b))^n [square wave], filter at rest at t = 0, p11d = -p12d
  square: symmetric   # [CHOICE] +0.8 on [0, 2.5), -0.8 on [2.5, 5) (steps 1.6 rad); alternative: offset (0..0.8)
  n: 5                # [CHOICE] filter order: 5 makes p12d C^4; 1 = the printed b/(s+b)
  b: 30.0             # filter pole (1/s)
  period: 5.0         # square-wave period (s)
  amplitude: 0.8      # square-wave amplitude (rad)
