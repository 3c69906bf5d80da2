"""Cost of a robust design against the nominal one (issue 15), paper tolerance example.

Prints wall times of ``min_z`` nominal vs ``design.robust: true`` (worst-case search and the
Monte Carlo certificates included) with the simplified verification model, and the rate of the
worst-case search's exact evaluations. Small sizes: the two-DG paper microgrid.
"""

from __future__ import annotations

import time
from pathlib import Path

from lvmg_design.design import min_z
from lvmg_design.spec import load_spec

SPEC = Path(__file__).resolve().parents[1] / "problems" / "paper_tolerance_robust.yaml"


def main() -> None:
    base = load_spec(SPEC)
    for vm, samples in (("simplified", 10000), ("network-dynamic", 2000)):
        design = base.design.model_copy(update={"verify_model": vm, "certificate_samples": samples})
        robust = base.model_copy(update={"design": design})
        nominal = robust.model_copy(update={"design": design.model_copy(update={"robust": False})})
        t0 = time.perf_counter()
        r0 = min_z(nominal, sdp=False)
        t1 = time.perf_counter()
        r1 = min_z(robust, sdp=False)
        t2 = time.perf_counter()
        rb = r1.robust
        print(f"{vm}: nominal {t1 - t0:.2f} s ({r0.status}), robust {t2 - t1:.2f} s ({r1.status}), "
              f"ratio {(t2 - t1) / (t1 - t0):.1f}x; {rb['evaluations']} exact evaluations at "
              f"{rb['rate']:.0f} samples/s; certificate {rb['certificate']['samples']} samples, "
              f"probability {rb['certificate']['probability']:.4f} (nominal "
              f"{rb['nominal']['probability']:.4f}); cost x{rb['cost']:.4f}")


if __name__ == "__main__":
    main()
