# min-Z on the published test microgrid (METHOD.md A6) with a damping floor.
# With the simplified model the oscillatory mode -14.1 ± j79.6 (zeta = 0.174) keeps Re(lambda)
# near -12..-15 1/s however small the couplings get, but its damping falls with Z: the smallest
# couplings are set by the damping floor, not by a crossing of the imaginary axis.
name: paper-min-z
system:
  phases: 3
  nominal_voltage: 130          # V, peak phase-neutral
  nominal_frequency: 377        # rad/s (60 Hz)
  voltage_setpoint: 132         # V (E_s)
  frequency_setpoint: 380       # rad/s (w_s)
  power_filter_cutoff: 31.85    # rad/s (w_f)
dgs:
  - {name: DG1, node: bus1, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77 mH}}
  - {name: DG2, node: bus2, m: 0.0025, n: 0.005, coupling: {R: 0.19, L: 1.57 mH}}
loads:
  - {name: load1, node: bus1, R: 47, X: 56.5}
  - {name: load2, node: bus2, R: 47}
lines:
  - {name: line12, from: bus1, to: bus2, R: 81.5 mohm, X: 68 mohm}
scenarios:
  - {name: light, load_scale: 0.25}
  - {name: full, load_scale: 1.0}
constraints:
  min_decay_rate: 5.0           # 1/s: every mode decays at least as fast as exp(-5 t)
  min_damping_ratio: 0.1        # zeta_min
design:
  min_Z:
    keep: angle                 # X/R of each coupling kept
    common_scale: false         # one Z per DG
    bounds: {Z: [0.01, 10.0]}   # ohm
