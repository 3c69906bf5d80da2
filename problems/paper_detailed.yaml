# The published test microgrid (METHOD.md A6, problems/paper_test_microgrid.yaml) with each DG
# built as the inverter of Pogaku 2007: voltage and current PI loops, LC filter, the coupling as
# the physical inductor (inner: pogaku2007; inner.coupling: virtual would realise the coupling as
# Pogaku's 0.35 mH inductor plus a virtual impedance in the voltage reference instead).
# lvmg-design sweep problems/paper_detailed.yaml --param "dgs.*.inner.Kiv" --from 10 --to 10000 --steps 31 --log
name: paper-test-microgrid-detailed
system:
  phases: 3
  nominal_voltage: 130
  nominal_frequency: 377
  voltage_setpoint: 132
  frequency_setpoint: 380
  power_filter_cutoff: 31.85
dgs:
  - name: DG1
    node: bus1
    m: 0.005
    n: 0.01
    coupling: {R: 0.11, L: 0.77 mH}
    inner: pogaku2007
  - name: DG2
    node: bus2
    m: 0.0025
    n: 0.005
    coupling: {R: 0.19, L: 1.57 mH}
    inner: pogaku2007
loads:
  - {name: load1, node: bus1, R: 47, X: 56.5}
  - {name: load2, node: bus2, R: 47}
lines:
  - {name: line12, from: bus1, to: bus2, R: 81.5 mohm, X: 68 mohm}
analysis:
  model: detailed
