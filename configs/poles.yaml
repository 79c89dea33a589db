# Stage 1 of `tune` (issue 7): targets and settings of the structured pole placement,
# tuning/poles.py. Gain bounds and the paper's gains come from configs/controllers.yaml.
#
# Target poles (all real): joint 2 (link 1 fixed, 4th order) at -speed * r_i with r_i
# geometric over [1/spread, spread]; joint 1 (rigid, 2nd order) the same at
# joint1_speed_ratio * speed.
speed: 30.0               # rad/s, joint-2 target speed (the paper's C1 gains put joint 2 near -30)
spread: 1.5               # >= 1; 1 gives repeated poles at -speed
joint1_speed_ratio: 3.0   # joint-1 speed / joint-2 speed (the paper's PD joint 1: -89, -114 1/s)
scan_points: 97           # log grid over lam2 for the bilinear loops (SLI, SPB)
solver: CLARABEL          # cvxpy solver of the QPs (interior point: accurate enough for exact recovery)
