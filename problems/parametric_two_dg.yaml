# Parametric study (README "Parametric study"): two identical DGs share a 10 kW / 6 kvar load.
# Sweep the coupling impedance, the droop gain or the nominal voltage over it:
#   lvmg-design sweep problems/parametric_two_dg.yaml --param dgs.*.coupling.Z --from 0.05 --to 1 --steps 40 --log
name: parametric-two-dg
system:
  phases: 3                     # p = 3/2
  nominal_voltage: 180          # V, peak phase-neutral
  nominal_frequency: 60 Hz      # -> 2π·60 rad/s
  power_filter_cutoff: 31.85    # rad/s (w_f)
dgs:
  - {name: DG1, m: 0.001, n: 0.001, coupling: {Z: 0.5, theta: 22.5 deg}}
  - {name: DG2, m: 0.001, n: 0.001, coupling: {Z: 0.5, theta: 22.5 deg}}
loads:
  - {name: load, P: 10 kW, Q: 6 kvar}   # constant impedance drawing 10 kW / 6 kvar at 180 V
