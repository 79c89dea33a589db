# Settings of `tune` (tuning/config.py holds the defaults and documents every key; this file
# lists the ones a user is most likely to change, at their default values). Unknown keys are
# errors. Command-line options override this file.

# Budget: each restart's target total of trials (a rerun completes what is missing; --more N
# adds N). null: the controller's entry of budgets. The budgets are the convergence rule's
# answer for CMA-ES (results/tuning/convergence: the smallest n from which doubling lowers the
# median best over 5 restarts by < 2 %); c1 and c2 did not converge within the 768 trials
# measured, so they get the largest budget measured.
sampler: cma            # cma | tpe | cmaes | random | de (the curves favour cma from 384 trials)
trials: null
budgets: {pd: 192, sli: 384, spb: 384, c1: 768, c2: 768, c3: 384, c4: 384}
restarts: 4             # independent searches, run together; the best is reported with the spread
restarts_for: {c3: 8}   # c3's restarts miss its best basin 3 times in 4 (results/tuning/convergence/repeat_c3.md)
cma_startup: 16         # cma: uniform random points per restart before CMA-ES starts at the best
batch_size: 16          # trials asked at once per restart (cma: one generation), evaluated in one call

# The search runs on the fast lane core (statistically equal to exact: results/core); the best
# gains and every reported number are re-evaluated on the exact core (the spec's bits).
core: fast              # scalar | exact | fast

# Common random numbers: every trial runs on noise seeds seed_base .. seed_base + seeds - 1.
seeds: 4
seed_base: 0

# The paper's gains were tuned on the rig: sensor and actuator artefacts on (case (c)).
artefacts: paper
T: 20.0
substeps: null          # RK4 substeps per 1 ms: null = the simulator's choice (2; 6 with friction), 10 = the spec's reference

# The objective (tuning/objective.py): per seed
#   err1 * err1 + err2 * err2                     (1e-4 rad^2 s over 10-20 s)
#   + input * (Ic1 RMS + Ic2 RMS)                 (A)
#   + chattering * (chattering1 + chattering2)    (A per sample)
#   + saturation * (sat_frac1 + sat_frac2)
# a diverged lane costs divergence * (2 - t_end / T); mean or CVaR over the seeds.
objective:
  err1: 1.0
  err2: 1.0
  input: 1.0
  chattering: 100.0
  saturation: 100.0
  divergence: 1.0e+6
  aggregation: mean     # mean | cvar
  cvar_alpha: 0.25

# Per-controller bounds replacing those of configs/controllers.yaml (table units), e.g.
#   bounds: {sli: {kd22: [0.5, 60]}}
bounds: {}

# Stage 1 (cvxpy pole placement, tuning/poles.py) gains enqueued with the paper's.
stage1: true

# Stage 3: the frozen best gains on these trajectories (1, 2, 3 or user trajectory files).
transfer_trajectories: [1, 2, 3]

# Transfer studies (tuning/trainset.py, `tune --train ... --robust --objectives ...`).
# Several training trajectories: each trajectory's objective is divided by the paper's
# trajectory-1 gains' value on it, then aggregated: mean | max | cvar (level train_alpha).
train_aggregation: mean
train_alpha: 0.25
members: 4              # members of each family:NAME training item (configs/families.yaml)
family_seed: 0          # the same members for every trial
# --robust: true plants drawn around the belief, factors 1 + e u, u ~ U[-1, 1) per parameter;
# the same draws for every trial; aggregated over the draws by mean | max (worst) | cvar.
robust_config:
  errors: {m2: 0.1, a2: 0.1, I1: 0.1, I2: 0.1, k: 0.1, J11: 0.1, J22: 0.1, Kt: 0.1}
  draws: 8
  seed: 0
  aggregation: mean
  alpha: 0.25
