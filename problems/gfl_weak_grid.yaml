# A grid-following unit on a weak grid (docs/gfl_anchor.md): a 10 kW PV inverter with a fast SRF-PLL
# behind the 5.28 ohm Thevenin reactance of a stiff source, short-circuit ratio SCR = S_sc/P = 3.
# The stiff source is a droop unit with vanishing droops (m, n = 1e-9), so its voltage and frequency
# hold; the 1 kOhm resistor is a small load at the point of common coupling (139 W).
# The PLL is stable in this spec; `lvmg-design sweep ... --param gfls.PV.pll.ki` finds its limit.
name: gfl-weak-grid
system:
  phases: 3
  nominal_voltage: 325              # V peak phase-neutral (230 V rms)
  nominal_frequency: 50 Hz
  voltage_setpoint: 325
  frequency_setpoint: 50 Hz
  power_filter_cutoff: 31.4
dgs:
  - name: GRID
    node: pcc
    m: 1.0e-9
    n: 1.0e-9
    coupling: {R: 0.0, L: 0.016810740864081443}   # X = 5.28125 ohm at 50 Hz: SCR 3 for 10 kW
gfls:
  - name: PV
    node: pcc
    P: 10 kW
    Q: 0
    pll: {kp: 162.5, ki: 130000}    # per unit of v_q/V_n: 0.5 rad/s per V and 400 rad/s^2 per V
loads:
  - {name: pcc-load, node: pcc, R: 1000}
analysis:
  model: network-dynamic
