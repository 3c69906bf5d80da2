"""Power-flow and analysis times of the network models on radial feeders of 2, 10 and 50 DGs.

Each feeder: one DG (10 kVA, 1 % / 5 % droops, coupling 0.02 + j0.1 pu) and one 7 kW + 2 kvar load at
every node, nodes joined by 35 m of cable (0.162 + j0.0832 ohm/km, the CIGRE LV UG1 type). Times
include building the CasADi functions (a fresh model each run: what one `analyze` pays). The ratio
column divides by the simplified model's analysis of the same feeder, measured in the same run.

    .venv/bin/python benchmarks/bench_network.py
"""

from __future__ import annotations

import os

# one BLAS thread: on the shared 2-core machine OpenBLAS threads contend and make a 150 x 150
# eigenvalue problem ten times slower (measured); set before numpy is imported
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math  # noqa: E402
import time  # noqa: E402

from lvmg_design.analysis import analyze  # noqa: E402
from lvmg_design.models.network import NetworkModel  # noqa: E402
from lvmg_design.spec import parse_spec  # noqa: E402


def feeder(n: int) -> str:
    import yaml

    V_n = 400 * math.sqrt(2) / math.sqrt(3)
    w_n = 2 * math.pi * 50
    S = 10e3
    Zb = 1.5 * V_n**2 / S
    data = {
        "name": f"feeder-{n}",
        "system": {"phases": 3, "nominal_voltage": V_n, "nominal_frequency": w_n, "voltage_setpoint": V_n * 1.025,
                   "frequency_setpoint": w_n * 1.005, "power_filter_cutoff": 31.4},
        "dgs": [{"name": f"DG{k}", "node": f"n{k}", "m": 0.01 * w_n / S, "n": 0.05 * V_n / S,
                 "coupling": {"R": 0.02 * Zb, "X": 0.1 * Zb}} for k in range(n)],
        "loads": [{"name": f"L{k}", "node": f"n{k}", "P": 7e3, "Q": 2e3} for k in range(n)],
        "lines": [{"name": f"l{k}", "from": f"n{k}", "to": f"n{k + 1}", "R": 0.162 * 0.035, "X": 0.0832 * 0.035}
                  for k in range(n - 1)],
    }
    return yaml.safe_dump(data)


def timed(fn, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    print(f"{'DGs':>4} {'states dyn':>10} {'simplified (s)':>15} {'power flow (s)':>15} {'static (s)':>11} "
          f"{'dynamic (s)':>12} {'static/simpl':>13} {'dynamic/simpl':>14}")
    for n in (2, 10, 50):
        spec = parse_spec(feeder(n))
        sc = spec.scenarios[0]
        repeat = 3 if n < 50 else 1
        t_simpl = timed(lambda spec=spec: analyze(spec, "simplified", participation=False), repeat)
        t_pf = timed(lambda spec=spec, sc=sc: NetworkModel(spec, False).power_flow(sc), repeat)
        t_st = timed(lambda spec=spec: analyze(spec, "network-static", participation=False), repeat)
        t_dy = timed(lambda spec=spec: analyze(spec, "network-dynamic", participation=False), repeat)
        res = analyze(spec, "network-dynamic", participation=False)
        nx = res.scenarios[0].state_matrix.n
        print(f"{n:>4} {nx:>10} {t_simpl:>15.4f} {t_pf:>15.4f} {t_st:>11.4f} {t_dy:>12.4f} "
              f"{t_st / t_simpl:>13.1f} {t_dy / t_simpl:>14.1f}")


if __name__ == "__main__":
    main()
