# Trajectory families (capri_gym/trajectories/families.py): seeded random references to
# train on without seeing the paper's trajectories 1-3. Every member is checked against the
# actuators as `capri info --traj` does (exact inverse dynamics of the nominal plant, peak
# feed-forward torque <= torque_margin x saturation over `duration`); infeasible draws are
# redrawn. All keys must be present, unknown keys are errors; make_family(name, **options)
# overrides them.
#
# The envelope is that of the paper's trajectories over 10-20 s (measured with
# make_reference(k)(t), k = 1, 2, 3): |angle| <= 0.8 rad per joint, |velocity| <= 9.4 rad/s,
# |acceleration| <= 130 rad/s^2 (129.6 traj 2's p12d, 129.9 traj 3), frequencies 1.26 rad/s
# (traj 3's square-wave fundamental) to 18 rad/s (traj 2's p12d).

sines:   # per joint: window(t) sum_i A_i sin(omega_i t + phase_i), window = (1 - e^{-ramp t})^4
  terms: [1, 3]             # number of terms per joint, drawn uniformly in [low, high]
  omega: [1.0, 18.0]        # term frequencies (rad/s), uniform
  amplitude: [0.3, 0.8]     # sum_i |A_i| per joint (rad), uniform, then scaled into the envelope
  max_velocity: 9.4         # sum_i |A_i| omega_i per joint <= this (rad/s)
  max_acceleration: 130.0   # sum_i |A_i| omega_i^2 per joint <= this (rad/s^2)
  ramp: 2.0                 # window rate (1/s): starts at rest (C^3 at t = 0), 99 % by 3.3 s
  duration: 20.0            # feasibility horizon (s)
  torque_margin: 0.8        # feed-forward peak <= margin x limit (leaves room for feedback)
  saturation: [7.5, 7.5]    # torque limits (N m, link side), as `capri info`
  variant: chain25          # plant variant of the feasibility check
  check_Ts: 1.0e-3          # sample period of the feasibility check (s)
  max_tries: 200            # draws per member before giving up

steps:   # per joint: (b/(s+b))^n applied to piecewise-constant random levels, like traj 3
  levels: [-0.8, 0.8]       # level of each joint after every switch (rad), uniform
  dwell: [1.0, 5.0]         # time between switches (s), uniform; traj 3 holds 2.5 s
  coupled: false            # true: p11d = -p12d as in traj 3; false: independent levels
  n: 5                      # filter order (traj 3's default)
  b: 30.0                   # filter pole (1/s) (traj 3's default)
  duration: 20.0            # switches are drawn up to this time (s); the last level holds after
  torque_margin: 0.8
  saturation: [7.5, 7.5]
  variant: chain25
  check_Ts: 1.0e-3
  max_tries: 200
