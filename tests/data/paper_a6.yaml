# Published results of the simplified analysis of the test microgrid (METHOD.md A6).
# Source: the published simplified small-signal method for LV inverter-based microgrids in
# island mode, worked example; figures are printed rounded to about three significant digits.
spec: problems/paper_test_microgrid.yaml
powers:
  P: {DG1: 253.3, DG2: 506.6}     # W; printed as 2*P_1 = P_2 = 506.6 W
  Q: {DG1: 130.0, DG2: 135.0}     # var; printed as "about 130 / 135 var"
eigenvalues:                      # 1/s
  - [0.0, 0.0]
  - [-31.85, 0.0]
  - [-32.3, 0.0]
  - [-130.7, 0.0]
  - [-14.2, 79.4]
  - [-14.2, -79.4]
