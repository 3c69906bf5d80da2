# The three-inverter test microgrid of Pogaku, Prodanovic, Green, "Modeling, analysis and testing
# of autonomous operation of an inverter-based microgrid", IEEE Trans. Power Electron. 22(2),
# 613-625, 2007 (Tables I-II): three 10 kVA inverters, two lines, two resistive loads, 50 Hz.
# Inverter 1 and load 1 at bus1, inverter 2 at bus2, inverter 3 and load 2 at bus3.
# Sources of the numbers: the inverter values (Lf, rLf, Cf, Lc, rLc, m_p, n_q) agree with an
# independent reproduction script (github.com/VoBerlin/MPC_Microgrid, MPC_MG_script.m); the line
# values (0.23 + j0.1, 0.35 + j0.58 ohm) agree with ORNL GridKit's examples/Microgrid/Microgrid.cpp,
# modelled after the same paper; the load values are Table II as recalled (GridKit's 4-inverter
# variant uses other loads), not confirmed by a second source.
# Droop as in the paper: w = w_n - m_p P, v_od* = V_n - n_q Q (set-points = nominal values).
# Voltage basis: this tool's voltages are peak phase-neutral with p = 3/2 (docs/trust.md). The paper's
# dq frame is power-invariant (P = v_d i_d + v_q i_q, |v| = line-line rms), so its n_q = 1.3e-3 V/var
# becomes n = 1.3e-3 * sqrt(2/3) = 1.0614e-3 V/var here; m_p (rad/s per W) is basis-free.
# The LC filter, coupling inductor and loop gains are the paper's (inner: pogaku2007, the
# defaults of the inner: block). The network models add a large shunt at bus2 (all its branches
# are inductive), as the paper adds its virtual resistor r_N at every node.
# Run: lvmg-design analyze problems/pogaku2007_microgrid.yaml   (analysis.model: detailed)
name: pogaku2007-microgrid
system:
  phases: 3
  nominal_voltage: 310.27       # V, peak phase-neutral (380 V line-line rms)
  nominal_frequency: 50 Hz      # w_n = 314.16 rad/s
  voltage_setpoint: 310.27      # V (V_n of the paper's voltage droop)
  frequency_setpoint: 50 Hz     # w_n (the paper's frequency droop has no offset)
  power_filter_cutoff: 31.41    # rad/s (w_c)
dgs:
  - name: DG1
    node: bus1
    m: 9.4e-5                   # rad/s per W (m_p)
    n: 1.0614e-3                # V per var (n_q = 1.3e-3 on the paper's power-invariant basis, x sqrt(2/3))
    rating: 10 kVA
    coupling: {R: 0.03, L: 0.35 mH}   # r_Lc, L_c: the physical coupling inductor
    inner: pogaku2007           # Lf 1.35 mH, rLf 0.1 ohm, Cf 50 uF, Kpv 0.05, Kiv 390, Kpc 10.5, Kic 16000, F 0.75
  - name: DG2
    node: bus2
    m: 9.4e-5
    n: 1.0614e-3
    rating: 10 kVA
    coupling: {R: 0.03, L: 0.35 mH}
    inner: pogaku2007
  - name: DG3
    node: bus3
    m: 9.4e-5
    n: 1.0614e-3
    rating: 10 kVA
    coupling: {R: 0.03, L: 0.35 mH}
    inner: pogaku2007
loads:
  - {name: load1, node: bus1, R: 25}      # ohm per phase
  - {name: load2, node: bus3, R: 20}
lines:
  - {name: line1, from: bus1, to: bus2, R: 0.23, X: 0.1}     # ohm, reactance at 50 Hz
  - {name: line2, from: bus2, to: bus3, R: 0.35, X: 0.58}
analysis:
  model: detailed
