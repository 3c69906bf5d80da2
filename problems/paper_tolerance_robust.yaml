# The tolerance example designed robustly (README "Robust design"):
#   lvmg-design min-Z problems/paper_tolerance_robust.yaml        # robust: meets the box, certified
#   lvmg-design max-droop problems/paper_tolerance_robust.yaml
#   lvmg-design tradeoff problems/paper_tolerance_robust.yaml --from 0.25 --to 2 --steps 8 \
#       --min-damping 0.1 --min-damping 0.15 --min-damping 0.2 --report default
# The same fleet, constraints and tolerances as paper_tolerance_study.yaml; the design must meet
# ζ >= 0.15 and Re λ <= -10 1/s at every point of the box (couplings and droops ±30 %, load1 ±20 %).
name: paper-tolerance-robust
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
design: {robust: true, min_Z: {common_scale: true}}
