# Monte Carlo tolerance study of the published test microgrid (README "Monte Carlo studies"):
#   lvmg-design study problems/paper_tolerance_study.yaml --samples 10000 --seed 1
# Couplings and droop gains of the built inverters scatter by ±30 %, load1 by ±20 %; how likely
# is the fleet to keep every mode damped at ζ >= 0.15 with a decay rate of at least 10 1/s?
name: paper-tolerance-study
system:
  phases: 3
  nominal_voltage: 130          # V, peak phase-neutral
  nominal_frequency: 377        # rad/s
  voltage_setpoint: 132         # V
  frequency_setpoint: 380       # rad/s
  power_filter_cutoff: 31.85    # rad/s
dgs:
  - {name: DG1, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77 mH}}
  - {name: DG2, m: 0.0025, n: 0.005, coupling: {R: 0.19, L: 1.57 mH}}
loads:
  - {name: load1, R: 47, X: 56.5}
  - {name: load2, R: 47}
scenarios:
  - {name: light, load_scale: 0.5}
  - {name: full, load_scale: 1.0}
constraints:
  min_decay_rate: 10.0          # 1/s
  min_damping_ratio: 0.15
tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}
