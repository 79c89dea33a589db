# Study `uncertainty` (capri study uncertainty): the true plant's physical parameters perturbed
# while the controller keeps its belief of the nominal plant (belief: chain25), one at a time
# and jointly (a Sobol design of SALib: N = 64 base samples x (7 + 2) = 576 draws of the stated
# uniform distribution, for first and total indices with their 95 % intervals and for the
# quantiles; the report shows the intervals at N/4, N/2 and N and the N a ranking needs; an
# earlier run used a Morris grid, whose quantiles were over grid points), and the 1:50 reading
# of J22 (register M3/M4, capri-model.md section 13) as a scenario of its own: J22 about 4x.
title: Parameter uncertainty
question: |
  "Compared to the SLI scheme, controllers 1, 3, and 4 also suffer from a much higher
  sensitivity with respect to parameter uncertainties. Indeed, as noted above, they contain
  some acceleration and jerk estimation that rely on a good knowledge of the physical
  parameters (recall that the SPB controller does not rely on such estimation)." (section 5)
  Per controller: failure rate, median and 90th-percentile err2 degradation, the parameter it
  is most sensitive to, and whether C1, C3, C4 are indeed more sensitive than SLI and SPB.
scenario: {belief: chain25}
sweeps:
  - name: nominal
    axes:
      plant.k: {values: [1.0], relative: true}
  - name: oat
    design: oat
    axes:
      plant.m2: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.a2: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.I1: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.I2: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.k: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.J11: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
      plant.J22: {values: [0.7, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 1.3], relative: true}
  - name: joint
    design: sobol
    draws: 64
    seed: 0
    axes:
      plant.m2: {range: [0.7, 1.3], relative: true}
      plant.a2: {range: [0.7, 1.3], relative: true}
      plant.I1: {range: [0.7, 1.3], relative: true}
      plant.I2: {range: [0.7, 1.3], relative: true}
      plant.k: {range: [0.7, 1.3], relative: true}
      plant.J11: {range: [0.7, 1.3], relative: true}
      plant.J22: {range: [0.7, 1.3], relative: true}
  # J22 of the 1:50 readings, all else nominal (PlantParams.variant("chain50a").J22 and
  # variant("chain50b").J22, kg m^2; nominal 0.014765): far outside the +-30 % of the draws.
  - name: j22_1to50
    axes:
      plant.J22: {values: [0.05601, 0.05905]}
nominal: {plant.k: 1.0}
controllers: [pd, sli, spb, c1, c2, c3, c4]
trajectories: [1, 2, 3]
artefacts: [ideal, paper]
seeds: 4
gains:
  frozen: "paper:1"
  retune: null
quick:
  sweeps:
    - name: nominal
      axes: {plant.k: {values: [1.0], relative: true}}
    - name: joint
      design: morris
      draws: 2
      axes:
        plant.k: {range: [0.8, 1.2], relative: true}
        plant.J22: {range: [0.8, 1.2], relative: true}
  controllers: [sli, c4]
  artefacts: [paper]
  seeds: 2
  scenario: {belief: chain25, sim.T: 2.0}
