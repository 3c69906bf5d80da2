# The CIGRE LV residential feeder (CIGRE TF C6.04.02, Strunz et al. 2014; the loads and lines of
# problems/cigre_lv_residential.yaml, imported from pandapower's create_cigre_network_lv) as an island:
# one grid-forming battery at the transformer bus R1 (500 kVA; droops 1 % and 5 %, coupling 0.02 + j0.1 pu
# on its rating) and ten rooftop-PV aggregates of 20 kW each (grid-following, SRF-PLL, the psid preset;
# unity power factor) along the feeder. The PV placement and sizes are this example's choice, not the
# benchmark's. docs/gfl_anchor.md runs check, min-Z, max-droop and the PV-share sweep on it.
name: cigre-lv-pv
system:
  phases: 3
  nominal_voltage: 326.59863237109045
  nominal_frequency: 314.1592653589793
  voltage_setpoint: 334.7635981803677
  frequency_setpoint: 315.7300616857742
  power_filter_cutoff: 31.41592653589793
dgs:
- name: BAT
  node: Bus R1
  rating: 500 kVA
  m_pu: 0.01
  n_pu: 0.05
  coupling:
    R_pu: 0.02
    X_pu: 0.1
gfls:
- name: PV1
  node: Bus R3
  P: 20 kW
  Q: 0
- name: PV2
  node: Bus R6
  P: 20 kW
  Q: 0
- name: PV3
  node: Bus R9
  P: 20 kW
  Q: 0
- name: PV4
  node: Bus R10
  P: 20 kW
  Q: 0
- name: PV5
  node: Bus R11
  P: 20 kW
  Q: 0
- name: PV6
  node: Bus R12
  P: 20 kW
  Q: 0
- name: PV7
  node: Bus R15
  P: 20 kW
  Q: 0
- name: PV8
  node: Bus R16
  P: 20 kW
  Q: 0
- name: PV9
  node: Bus R17
  P: 20 kW
  Q: 0
- name: PV10
  node: Bus R18
  P: 20 kW
  Q: 0
loads:
- name: Load R1
  node: Bus R1
  P: 190000.0
  Q: 62449.98
- name: Load R11
  node: Bus R11
  P: 14250.0
  Q: 4683.748
- name: Load R15
  node: Bus R15
  P: 49400.0
  Q: 16236.995
- name: Load R16
  node: Bus R16
  P: 52250.0
  Q: 17173.744000000002
- name: Load R17
  node: Bus R17
  P: 33250.0
  Q: 10928.746
- name: Load R18
  node: Bus R18
  P: 44650.0
  Q: 14675.745
lines:
- name: Line R1-R2
  from: Bus R1
  to: Bus R2
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R2-R3
  from: Bus R2
  to: Bus R3
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R3-R4
  from: Bus R3
  to: Bus R4
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R4-R5
  from: Bus R4
  to: Bus R5
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R5-R6
  from: Bus R5
  to: Bus R6
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R6-R7
  from: Bus R6
  to: Bus R7
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R7-R8
  from: Bus R7
  to: Bus R8
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R8-R9
  from: Bus R8
  to: Bus R9
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R9-R10
  from: Bus R9
  to: Bus R10
  R: 0.0056700000000000006
  X: 0.002912
- name: Line R3-R11
  from: Bus R3
  to: Bus R11
  R: 0.024659999999999998
  X: 0.002541
- name: Line R4-R12
  from: Bus R4
  to: Bus R12
  R: 0.02877
  X: 0.0029645
- name: Line R12-R13
  from: Bus R12
  to: Bus R13
  R: 0.02877
  X: 0.0029645
- name: Line R13-R14
  from: Bus R13
  to: Bus R14
  R: 0.02877
  X: 0.0029645
- name: Line R14-R15
  from: Bus R14
  to: Bus R15
  R: 0.024659999999999998
  X: 0.002541
- name: Line R6-R16
  from: Bus R6
  to: Bus R16
  R: 0.024659999999999998
  X: 0.002541
- name: Line R9-R17
  from: Bus R9
  to: Bus R17
  R: 0.024659999999999998
  X: 0.002541
- name: Line R10-R18
  from: Bus R10
  to: Bus R18
  R: 0.024659999999999998
  X: 0.002541
scenarios:
- name: light
  load_scale: 0.25
- name: full
  load_scale: 1.0
analysis:
  model: network-dynamic
constraints:
  min_damping_ratio: 0.05
  min_decay_rate: 1.0
