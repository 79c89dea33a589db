# Gain specifications of the seven paper controllers (capri-model.md sections 8-9).
#
# Per controller: the paper's table, then each gain in the order of the compiled gain vector
# (capri_gym/controllers/laws.py) with
#   unit    its unit in link-side SI, i.e. after conversion
#   torque  true for torque-type gains: the table value times gain_scale (0.25 by default,
#           section 5: motor-side N cm) gives link-side SI; lambda-type gains (1/s) are used
#           as printed
#   paper   Tables 3-8, the gains used for trajectories 1 / 2 / 3 (table units)
#   bounds  search box for tuning, in table units (positive, a factor 10-20 around the paper)
#   log     sample on a log scale when tuning
# Controller 2 has no table in the paper: `paper_from` borrows controller 3's columns
# (Table 7), which section 8.6 prescribes for its tests.

controllers:
  pd:
    table: "Table 3"
    gains:
      kp1: {unit: "N m/rad", torque: true, paper: [1500, 1500, 1500], bounds: [100, 20000], log: true,
            doc: "motor-1 position gain"}
      kp2: {unit: "N m/rad", torque: true, paper: [250, 10, 250], bounds: [1, 4000], log: true,
            doc: "motor-2 position gain"}
      kd1: {unit: "N m s/rad", torque: true, paper: [30, 4, 30], bounds: [0.3, 500], log: true,
            doc: "motor-1 velocity gain (4 for trajectory 2 as printed)"}
      kd2: {unit: "N m s/rad", torque: true, paper: [5, 3.5, 5], bounds: [0.2, 80], log: true,
            doc: "motor-2 velocity gain"}
  sli:
    table: "Table 4"
    gains:
      lam1: {unit: "1/s", torque: false, paper: [50, 50, 50], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of joint 1"}
      lam2: {unit: "1/s", torque: false, paper: [50, 65, 50], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of the motor-2 variable"}
      kd11: {unit: "N m s/rad", torque: true, paper: [42, 24, 42], bounds: [1, 800], log: true,
             doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, paper: [6, 20, 6], bounds: [0.3, 400], log: true,
             doc: "damping of s22 (motor 2)"}
  spb:
    table: "Table 5"
    gains:
      lam1: {unit: "1/s", torque: false, paper: [48, 48, 48], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of link 1"}
      lam2: {unit: "1/s", torque: false, paper: [40, 40, 40], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of link 2"}
      kp: {unit: "N m s/rad", torque: true, paper: [10, 10, 10], bounds: [0.5, 200], log: true,
           doc: "fast correction kp (p12' - p22') (N m/rad with the printed position form)"}
      kd11: {unit: "N m s/rad", torque: true, paper: [24, 24, 24], bounds: [1, 500], log: true,
             doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, paper: [4.4, 4.4, 4.4], bounds: [0.2, 100], log: true,
             doc: "damping of s12"}
  c1:
    table: "Table 6"
    gains:
      lam1: {unit: "1/s", torque: false, paper: [25, 25, 25], bounds: [1, 1000], log: true,
             doc: "Slotine-Li lambda of link 1"}
      lam2: {unit: "1/s", torque: false, paper: [30, 30, 25], bounds: [1, 1000], log: true,
             doc: "Slotine-Li lambda of link 2"}
      k1: {unit: "N m/rad", torque: true, paper: [53, 53, 34], bounds: [2, 1000], log: true,
           doc: "motor-error position gain (J22 e'' + k2 e' + k1 e = 0)"}
      k2: {unit: "N m s/rad", torque: true, paper: [3.5, 3.5, 2.8], bounds: [0.1, 70], log: true,
           doc: "motor-error velocity gain"}
      kd11: {unit: "N m s/rad", torque: true, paper: [24, 24, 24], bounds: [1, 500], log: true,
             doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, paper: [14, 14, 10], bounds: [0.5, 300], log: true,
             doc: "damping of s12"}
  c2:
    table: "none (the paper never stabilised it); Table 7 gains of controller 3 are used"
    paper_from: c3
    gains:
      lam1: {unit: "1/s", torque: false, bounds: [2, 1000], log: true, doc: "Slotine-Li lambda of link 1"}
      lam2: {unit: "1/s", torque: false, bounds: [2, 1000], log: true, doc: "Slotine-Li lambda of link 2"}
      lb2: {unit: "1/s", torque: false, bounds: [1, 700], log: true, doc: "backstepping lambda_2"}
      lb3: {unit: "1/s", torque: false, bounds: [1, 700], log: true, doc: "backstepping lambda_3"}
      kd11: {unit: "N m s/rad", torque: true, bounds: [1, 400], log: true, doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, bounds: [0.3, 100], log: true, doc: "damping of s12"}
  c3:
    table: "Table 7"
    gains:
      lam1: {unit: "1/s", torque: false, paper: [44, 44, 44], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of link 1"}
      lam2: {unit: "1/s", torque: false, paper: [52, 52, 52], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of link 2"}
      lb2: {unit: "1/s", torque: false, paper: [18, 35, 18], bounds: [1, 700], log: true,
            doc: "backstepping lambda_2"}
      lb3: {unit: "1/s", torque: false, paper: [18, 35, 18], bounds: [1, 700], log: true,
            doc: "backstepping lambda_3"}
      kd11: {unit: "N m s/rad", torque: true, paper: [20, 20, 20], bounds: [1, 400], log: true,
             doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, paper: [5.5, 5.5, 5.5], bounds: [0.3, 100], log: true,
             doc: "damping of s12"}
  c4:
    table: "Table 8"
    gains:
      lam1: {unit: "1/s", torque: false, paper: [48, 48, 48], bounds: [2, 1000], log: true,
             doc: "Slotine-Li lambda of link 1"}
      lam2: {unit: "1/s", torque: false, paper: [14.6, 40, 14.6], bounds: [0.7, 800], log: true,
             doc: "Slotine-Li lambda of link 2 and of s22"}
      kd11: {unit: "N m s/rad", torque: true, paper: [12, 12, 12], bounds: [0.5, 250], log: true,
             doc: "damping of s11"}
      kd22: {unit: "N m s/rad", torque: true, paper: [1.2, 1.4, 1.2], bounds: [0.05, 30], log: true,
             doc: "damping of s12"}
      kd33: {unit: "N m s/rad", torque: true, paper: [6.6, 8, 6.6], bounds: [0.3, 150], log: true,
             doc: "damping of s22 (motor 2)"}
