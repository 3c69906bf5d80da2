# The published test microgrid (METHOD.md A6) with two grid-following PV units (docs/gfl.md):
# the two droop units form the voltage, PV1 and PV2 follow it through their PLLs and inject
# their set-points (PV2 with a P-f / Q-V support droop). Analyse it in a network model: the
# simplified model takes the PV units as constant P/Q injections at the common bus.
name: paper-gfl
system:
  phases: 3
  nominal_voltage: 130          # V, peak phase-neutral
  nominal_frequency: 377        # rad/s (60 Hz)
  voltage_setpoint: 132
  frequency_setpoint: 380
  power_filter_cutoff: 31.85
dgs:
  - {name: DG1, node: bus1, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77 mH}}
  - {name: DG2, node: bus2, m: 0.0025, n: 0.005, coupling: {R: 0.19, L: 1.57 mH}}
gfls:
  - {name: PV1, node: bus2, P: 300 W, Q: 40 var}           # PLL: the psid preset (the default)
  - name: PV2
    node: bus1
    P: 150 W
    Q: -20 var
    pll: srf-20hz                                          # 20 Hz, zeta 0.707
    support: {m: 0.01, n: 0.05}                            # rad/s per W, V per var
loads:
  - {name: load1, node: bus1, R: 47, X: 56.5}
  - {name: load2, node: bus2, R: 47}
lines:
  - {name: line12, from: bus1, to: bus2, R: 81.5 mohm, X: 68 mohm}
analysis:
  model: network-dynamic
