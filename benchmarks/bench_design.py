"""Cost of the design NLP: min-Z solve times for 2, 5, 10 and 20 DGs, both formulations, and bracketing.

Fleets of distinct DGs (no count aggregation, so 3N - 1 reduced states) on one bus, each DG a
perturbed copy of the published test microgrid's DGs, one scenario, damping floor 0.1 and decay
floor 5 1/s, common scale (so brentq bracketing applies) and per-DG couplings. Prints wall times
(total = start check + NLP build + IPOPT + verification) and ratios against the 2-DG solve
measured in the same run (no absolute thresholds), for the Lyapunov-certificate (lmi) and the
smoothed-spectral-abscissa (spectral) formulations; design.formulation: auto switches at
problems.LMI_MAX_STATES.

It also prints the time of the Clarabel SDP certificate against the Lyapunov-equation one (where
certify.SDP_MAX_STATES comes from). Run: .venv/bin/python benchmarks/bench_design.py [sdp|lmi|spectral] [N ...]
"""

from __future__ import annotations

import sys
import time

from lvmg_design.design import min_z
from lvmg_design.spec import _validate

#: IPOPT wall-time limit per solve (s), so that the largest fleets report instead of running for hours
WALL = 60.0


def fleet(N: int, common_scale: bool) -> object:
    dgs = []
    for i in range(N):
        f = 1.0 + 0.37 * ((i * 7) % 5) / 4          # deterministic spread of ratings
        dgs.append({"name": f"DG{i + 1}", "m": 0.005 / f, "n": 0.01 / f,
                    "coupling": {"R": 0.11 + 0.08 * (i % 3) / 2, "L": 0.77e-3 * (1 + 0.5 * (i % 4) / 3)}})
    data = {
        "name": f"fleet-{N}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs,
        "loads": [{"name": "load", "R": 47.0 / (N / 2), "X": 56.5 / (N / 2)}],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
        "design": {"min_Z": {"common_scale": common_scale}},
    }
    return _validate(data, None)


def sdp_times(sizes: list[int]) -> None:
    """Clarabel SDP certificate time vs the Lyapunov-equation certificate, balanced A_r of each fleet."""
    from lvmg_design import certify
    from lvmg_design.analysis import analyze

    print(f"{'N DGs':>6}{'matrix':>8}{'rows':>6}{'Lyapunov (s)':>14}{'SDP (s)':>10}{'ratio':>9}  SDP status")
    for N in sizes:
        A_r = analyze(fleet(N, True), participation=False).scenarios[0].state_matrix.A_r
        A_b, _t = certify.balance(A_r)
        for kind, M in (("decay", certify.decay_matrix(A_b, 5.0)), ("sector", certify.sector_matrix(A_b, 0.05))):
            t0 = time.perf_counter()
            lyap = certify.lyapunov_certificate(M)
            t_l = time.perf_counter() - t0
            sdp = certify.sdp_certificate(M, max_states=10**6)
            print(f"{N:>6}{kind:>8}{M.shape[0]:>6}{t_l:>14.4f}{sdp.seconds:>10.3f}{sdp.seconds / t_l:>9.0f}  "
                  f"{sdp.status} (passed: {sdp.passed}, Lyapunov: {lyap.passed})")
            sys.stdout.flush()


def main(sizes: list[int], formulations: tuple[str, ...] = ("lmi", "spectral")) -> None:
    print(f"{'N DGs':>6}{'states':>8}{'mode':>8}{'form':>10}{'status':>11}{'vars':>8}{'iter':>6}{'build (s)':>11}"
          f"{'IPOPT (s)':>11}{'total (s)':>11}{'ratio':>8}{'bracket (s)':>13}{'objective':>12}")
    base = None
    skip: set[tuple[str, bool]] = set()      # a formulation that hit the cap is not tried on larger fleets
    for N in sizes:
        for common in (True, False):
            spec = fleet(N, common)
            mode = "common" if common else "per-DG"
            for form in formulations:
                head = f"{N:>6}{3 * N - 1:>8}{mode:>8}{form:>10}"
                if (form, common) in skip:
                    print(f"{head}  skipped (cap hit on a smaller fleet)")
                    continue
                t0 = time.perf_counter()
                try:
                    r = min_z(spec, ipopt={"ipopt.max_wall_time": WALL}, formulation=form)
                except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
                    print(f"{head}  failed after {time.perf_counter() - t0:.1f} s: {str(exc)[:150]}")
                    skip.add((form, common))
                    continue
                total = time.perf_counter() - t0
                base = base or total
                s = r.solver
                br = r.verification.bracket if r.verification is not None else None
                b_s = f"{br.seconds:.3f}" if br is not None else "-"
                obj = sum(d["Z"] for d in r.dgs if d["varied"])
                print(f"{head}{r.status:>11}{s['variables']:>8}"
                      f"{s['iterations']:>6}{s['build_seconds']:>11.3f}{s['seconds']:>11.3f}{total:>11.3f}"
                      f"{total / base:>8.1f}{b_s:>13}{obj:>12.6g}")
                sys.stdout.flush()


if __name__ == "__main__":
    if sys.argv[1:2] == ["sdp"]:
        sdp_times([int(a) for a in sys.argv[2:]] or [2, 5, 10, 20])
    elif sys.argv[1:2] in (["lmi"], ["spectral"]):
        main([int(a) for a in sys.argv[2:]] or [2, 5, 10, 20], (sys.argv[1],))
    else:
        sizes = [int(a) for a in sys.argv[1:]] or [2, 5, 10, 20]
        sdp_times(sizes)
        main(sizes)
