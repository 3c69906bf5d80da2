# imported from pandapower by: lvmg-design import-pandapower networks:create_cigre_network_lv --dg 'Bus R1:200 kVA' --dg 'Bus R11:50 kVA' --dg 'Bus R15:100 kVA' --dg 'Bus R18:100 kVA' --name cigre-lv-residential --m-pu 0.01 --n-pu 0.05 --coupling-pu 0.02,0.1 --scenario light=0.25 --scenario full=1.0
# note: loads modelled as constant impedance drawing their P, Q at nominal voltage
name: cigre-lv-residential
system:
  phases: 3
  nominal_voltage: 326.59863237109045
  nominal_frequency: 314.1592653589793
  voltage_setpoint: 334.7635981803677
  frequency_setpoint: 315.7300616857742
  power_filter_cutoff: 31.41592653589793
dgs:
- name: DG1
  node: Bus R1
  rating: 200000.0
  m: 1.5707963267948964e-05
  n: 8.164965809277261e-05
  coupling:
    R: 0.016000000000000004
    X: 0.08000000000000002
- name: DG2
  node: Bus R11
  rating: 50000.0
  m: 6.283185307179586e-05
  n: 0.00032659863237109043
  coupling:
    R: 0.06400000000000002
    X: 0.32000000000000006
- name: DG3
  node: Bus R15
  rating: 100000.0
  m: 3.141592653589793e-05
  n: 0.00016329931618554522
  coupling:
    R: 0.03200000000000001
    X: 0.16000000000000003
- name: DG4
  node: Bus R18
  rating: 100000.0
  m: 3.141592653589793e-05
  n: 0.00016329931618554522
  coupling:
    R: 0.03200000000000001
    X: 0.16000000000000003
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
analysis:
  model: network-dynamic
scenarios:
- name: light
  load_scale: 0.25
- name: full
  load_scale: 1.0
# added by hand for `lvmg-design study`: relative ± half-widths of uniform draws; a name with a
# space is quoted in a path (loads["Load R18"].P)
tolerances:
  dgs.*.coupling.Z: 0.3
  dgs.*.m: 0.2
  'loads["Load R18"].P': 0.3
