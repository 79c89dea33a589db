# Example user trajectory (format: capri_gym/trajectories/user.py).
# Use it with capri_gym.trajectories.make_reference("configs/trajectory_example.yaml").
# Each joint is offset + sum of amplitude sin(omega t + phase): rad, rad/s, rad.
# Cosine-phased pairs with opposite amplitudes make both angles start at 0; the
# velocities do not start at 0, so a controller started at rest sees a small transient.
type: sines
name: two_tone_example
p11d:
  - {amplitude: 0.5, omega: 3.0, phase: 0.0}
  - {amplitude: -0.1, omega: 9.0, phase: 0.0}
p12d:
  - {amplitude: 0.3, omega: 2.0, phase: 1.5707963267948966}
  - {amplitude: -0.3, omega: 6.0, phase: 1.5707963267948966}
offset: [0.0, 0.0]
