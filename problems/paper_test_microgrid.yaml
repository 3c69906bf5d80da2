# The published test microgrid (METHOD.md A6): two DGs, two loads, one short line.
# The simplified method merges both loads onto one common bus and neglects the line;
# the network models (analysis.model: network-static | network-dynamic) use it.
name: paper-test-microgrid
system:
  phases: 3                     # p = 3/2
  nominal_voltage: 130          # V, peak phase-neutral (V_Le)
  nominal_frequency: 377        # rad/s (w_n, 60 Hz)
  voltage_setpoint: 132         # V (E_s)
  frequency_setpoint: 380       # rad/s (w_s)
  power_filter_cutoff: 31.85    # rad/s (w_f)
dgs:
  - name: DG1
    node: bus1
    m: 0.005                    # rad/s per W
    n: 0.01                     # V per var
    coupling: {R: 0.11, L: 0.77 mH}
  - name: DG2
    node: bus2
    m: 0.0025
    n: 0.005
    coupling: {R: 0.19, L: 1.57 mH}
loads:
  - {name: load1, node: bus1, R: 47, X: 56.5}   # ohm, reactance at 60 Hz
  - {name: load2, node: bus2, R: 47}
lines:
  - {name: line12, from: bus1, to: bus2, R: 81.5 mohm, X: 68 mohm}
analysis:
  model: simplified
  equilibrium: auto
