"""The paper microgrid against the constant-power share of its loads, with and without secondary control.

For each fidelity and each constant-power share p (the rest constant impedance, ``loads.*.model.p``):
the critical mode of the published test microgrid (problems/paper_test_microgrid.yaml; the
detailed model: problems/paper_detailed.yaml, Pogaku 2007 inner loops) and the min-Z answer of
problems/paper_min_z.yaml designed and verified in that fidelity (``design.verify_model`` set to it;
detailed designs are verified in network-dynamic, the default, as verify_model has no detailed),
without and with secondary control ({frequency: {ki: 20}, voltage: {ki: 10}, delay: 10 ms}); and the
critical mode and reference-node voltage at ten times the paper's load (one scenario, load_scale 10).

Run: ``.venv/bin/python benchmarks/loads_table.py [--quick] [--models=simplified,detailed]``
(``--quick``: critical modes only).
Prints a Markdown table (docs/loads.md holds its last output) and the wall time of each part.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from lvmg_design.analysis import analyze_scenario
from lvmg_design.design import min_z
from lvmg_design.models import build_model
from lvmg_design.spec import parse_spec

ROOT = Path(__file__).resolve().parents[1] / "problems"
MODELS = ("simplified", "network-static", "network-dynamic", "detailed")
SHARES = (0.0, 0.25, 0.5, 0.75)
SECONDARY = {"frequency": {"ki": 20.0}, "voltage": {"ki": 10.0}, "delay": 0.01}


def variant(path: Path, share: float, secondary: bool, model: str, inner: bool = False, scale: float = 1.0):
    d = yaml.safe_load(path.read_text())
    if scale != 1.0:
        d["scenarios"] = [{"name": f"x{scale:g}", "load_scale": scale}]
    for ld in d["loads"]:
        ld["model"] = {"z": 1.0 - share, "p": share}
    if secondary:
        d["secondary"] = SECONDARY
    if inner:
        for dg in d["dgs"]:
            dg["inner"] = "pogaku2007"
    if "design" in d and model != "detailed":     # detailed designs verify in network-dynamic (the default)
        d["design"]["verify_model"] = model
    return parse_spec(yaml.safe_dump(d))


def fmt(lam: complex) -> str:
    return f"{lam.real:.2f} ± j{abs(lam.imag):.1f}" if abs(lam.imag) > 1e-9 else f"{lam.real:.2f}"


def main() -> None:
    quick = "--quick" in sys.argv
    models = next((a.split("=", 1)[1].split(",") for a in sys.argv if a.startswith("--models=")), MODELS)
    rows = []
    t0 = time.perf_counter()
    for model in models:
        for sec in (False, True):
            for share in SHARES:
                paper = ROOT / ("paper_detailed.yaml" if model == "detailed" else "paper_test_microgrid.yaml")
                crit_spec = variant(paper, share, sec, model)
                res = analyze_scenario(build_model(crit_spec, model), crit_spec.scenarios[0], participation=False)
                crit = res.modal.critical.eigenvalue
                heavy = variant(paper, share, sec, model, scale=10.0)
                res10 = analyze_scenario(build_model(heavy, model), heavy.scenarios[0], participation=False)
                mz = "-"
                if not quick:
                    spec = variant(ROOT / "paper_min_z.yaml", share, sec, model, inner=model == "detailed")
                    out = min_z(spec, model=model)
                    mz = (f"{out.status}: " + ", ".join(f"{d['name']} {d['Z']:.4f}" for d in out.to_dict()["dgs"])
                          if out.status in ("solved", "feasible") else f"{out.status}")
                rows.append((model, "yes" if sec else "no", f"{share:.0%}", fmt(crit),
                             f"{res.modal.critical.damping_ratio:.4f}", fmt(res10.modal.critical.eigenvalue),
                             f"{res10.op.V_L:.1f}", mz))
                print(f"  {model} secondary={sec} p={share:.2f}: {fmt(crit)}  {mz}"
                      f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    print("| model | secondary | constant power | critical mode | ζ | critical mode, 10× load | V, 10× load (V) "
          "| min-Z (ohm) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print(f"\nwall time {time.perf_counter() - t0:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
