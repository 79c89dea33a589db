# Capri robot plant parameters (link side, SI), capri-model.md sections 3-4.
# Each entry: value, unit, provenance. The inertia variants only change the actuator chain;
# J11 and J22 are derived from the chain unless given explicitly.
parameters:
  m2:   {value: 0.732,    unit: kg,       provenance: "given (OCR wrote the symbol as p3)"}
  l1:   {value: 0.16,     unit: m,        provenance: "given (link lengths 0.16 and 0.27 m)"}
  a2:   {value: 0.15,     unit: m,        provenance: "given"}
  I1:   {value: 3.443e-3, unit: kg m^2,   provenance: "given (link 1 incl. pulley A8, about O1)"}
  I2:   {value: 4.366e-3, unit: kg m^2,   provenance: "given (link 2 incl. pulley B11, about G2)"}
  k:    {value: 50.0,     unit: N m/rad,  provenance: "given in the text (50 Nm/rad)"}
  I_M1: {value: 21.0e-6,  unit: kg m^2,   provenance: "given: rotor inertia I_M of motor 1 (A1)"}
  I_M2: {value: 21.0e-6,  unit: kg m^2,   provenance: "given: rotor inertia I_M of motor 2 (B1)"}
  I_R:  {value: 7.0e-6,   unit: kg m^2,   provenance: "[CHOICE] second 'I_M = 7e-6' read as intermediate-shaft inertia"}
  I_P2: {value: 1.0e-6,   unit: kg m^2,   provenance: "given: pulleys A2, B2"}
  I_P4: {value: 1.77e-6,  unit: kg m^2,   provenance: "given: pulleys A4, B4"}
  I_P6: {value: 1.36e-6,  unit: kg m^2,   provenance: "given: pulleys A6, B6"}
  I_B9: {value: 2.0e-6,   unit: kg m^2,   provenance: "given: pulleys B8, B9 (chain 2 only)"}
  rho1: {value: 0.4,      unit: "-",      provenance: "given: speed ratio motor -> intermediate shaft (1/2.5)"}
  rho2: {value: 0.1,      unit: "-",      provenance: "given: speed ratio intermediate shaft -> joint (1/10)"}
  Kt:   {value: 0.125,    unit: N m/A,    provenance: "[CHOICE] torque constant of both motors (2.4 A = 7.5 N m link side)"}

default_variant: chain25

variants:
  chain25:
    description: "identical chains, I_R = 7e-6 on the intermediate shaft, 1:25 (default)"
    overrides: {}
  two_rotors:
    description: "7e-6 = rotor of motor 2, no I_R, 1:25"
    overrides: {I_R: 0.0, I_M2: 7.0e-6}
  chain50a:
    description: "as default but rho1 = 1/5 (1:50)"
    overrides: {rho1: 0.2}
  chain50b:
    description: "as default but rho2 = 1/20 (1:50)"
    overrides: {rho2: 0.05}
