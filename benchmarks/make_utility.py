"""Build a synthetic utility for ``lvmg-design screen``: many LV feeders with random DG connection requests.

Every feeder is a variant of one of pandapower's published LV networks: the CIGRE LV benchmark's
residential and commercial feeders (``create_cigre_network_lv``, Strunz et al., CIGRE TF C6.04.02,
2014) and Kerber's German reference networks (``create_kerber_landnetz_freileitung_1/2``,
``create_kerber_landnetz_kabel_1/2``, ``create_kerber_dorfnetz``). A variant draws

- 5 to 20 DGs (``--min-dgs``, ``--max-dgs``), each at a random LV bus of the feeder (several may share a bus), with
  ratings summing to 1.2-2.5 times the feeder's load (a Dirichlet split);
- the droops ``m_pu`` (0.5-15 %, log-uniform) and ``n_pu`` (2-8 %), the coupling ``r`` (0.2-3 %)
  and ``x`` (0.5-15 %, both log-uniform, per unit of each DG's base) of the whole fleet, and a
  load scale of 0.6-1.4 on every load (about one fleet in six fails the default constraints);

and goes through the library's own ``import-pandapower`` path
(:func:`lvmg_design.importers.pandapower.spec_from_pandapower`), with two scenarios (light 0.3,
full 1.0), written as ``<out>/<network>/<feeder>_<k>.yaml``. A manifest ``<out>/manifest.yaml``
lists a few of them with overrides and a few ``source: networks:...`` rows (imported by the
screen itself). The draw is seeded: the same arguments, the same files.

``python benchmarks/make_utility.py OUT [--specs 1000] [--seed 1] [--networks small|all]``
(``small``: the feeders of at most 30 buses, for network-dynamic benchmarks).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import yaml

from lvmg_design.importers.pandapower import DGPlacement, spec_from_pandapower

#: (label, pandapower.networks function, bus name prefix of the feeder's DG buses or None: every LV bus)
FEEDERS = [
    ("cigre_residential", "create_cigre_network_lv", "Bus R"),
    ("cigre_commercial", "create_cigre_network_lv", "Bus C"),
    ("kerber_landnetz_freileitung_1", "create_kerber_landnetz_freileitung_1", None),
    ("kerber_landnetz_freileitung_2", "create_kerber_landnetz_freileitung_2", None),
    ("kerber_landnetz_kabel_1", "create_kerber_landnetz_kabel_1", None),
    ("kerber_landnetz_kabel_2", "create_kerber_landnetz_kabel_2", None),
    ("kerber_dorfnetz", "create_kerber_dorfnetz", None),
]
SMALL = {"cigre_residential", "kerber_landnetz_freileitung_1", "kerber_landnetz_freileitung_2",
         "kerber_landnetz_kabel_1", "kerber_landnetz_kabel_2"}
SCENARIOS = [{"name": "light", "load_scale": 0.3}, {"name": "full", "load_scale": 1.0}]


def _net(function: str):
    import pandapower.networks as pn

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return getattr(pn, function)()


def feeder_buses(net, prefix: str | None) -> list[str]:
    """Names of the LV buses a DG may connect to (the feeder's, the transformer's LV bus excluded)."""
    lv = net.bus[net.bus.vn_kv < 1.0]
    names = [str(n) for n in lv.name]
    if prefix is not None:
        names = [n for n in names if n.startswith(prefix) and n != f"{prefix}0"]
    return names


def feeder_load(net, buses: list[str]) -> float:
    """Apparent power (VA) of the feeder's loads at nominal voltage (as the importer sees them)."""
    first = spec_from_pandapower(net, [DGPlacement(bus=buses[0], rating=1e4)], name="probe")[0]
    return math.hypot(sum(ld["P"] for ld in first["loads"]), sum(ld["Q"] for ld in first["loads"]))


def variant(net, label: str, buses: list[str], load: float, k: int, rng: np.random.Generator,
            dgs: tuple[int, int]) -> dict:
    """One feeder variant as spec data (through the importer)."""
    n = int(rng.integers(dgs[0], dgs[1] + 1))
    at = [buses[i] for i in rng.integers(0, len(buses), size=n)]
    load_scale = float(rng.uniform(0.6, 1.4))
    total = max(load * load_scale, 5e3) * float(rng.uniform(1.2, 2.5))
    ratings = rng.dirichlet(np.full(n, 2.0)) * total
    placements = [DGPlacement(bus=b, rating=float(max(r, 1e3)), name=f"DG{i + 1}")
                  for i, (b, r) in enumerate(zip(at, ratings, strict=True))]
    data, _ = spec_from_pandapower(
        net, placements, name=f"{label}-{k}", m_pu=float(np.exp(rng.uniform(np.log(0.005), np.log(0.15)))),
        n_pu=float(rng.uniform(0.02, 0.08)),
        coupling_pu=(float(np.exp(rng.uniform(np.log(0.002), np.log(0.03)))),
                     float(np.exp(rng.uniform(np.log(0.005), np.log(0.15))))))
    for ld in data["loads"]:
        ld["P"] *= load_scale
        ld["Q"] *= load_scale
    data["scenarios"] = SCENARIOS
    return data


def build(out: Path, specs: int, seed: int = 1, networks: str = "all", dgs: tuple[int, int] = (5, 20)) -> list[Path]:
    """Write ``specs`` spec files under ``out`` and ``out/manifest.yaml``; return the spec paths."""
    rng = np.random.default_rng(seed)
    feeders = [f for f in FEEDERS if networks == "all" or f[0] in SMALL]
    nets: dict[str, object] = {}
    feeders_of: dict[str, tuple[list[str], float]] = {}
    written: list[Path] = []
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    for k in range(specs):
        label, function, prefix = feeders[k % len(feeders)]
        if function not in nets:
            nets[function] = _net(function)
        net = nets[function]
        if label not in feeders_of:
            buses = feeder_buses(net, prefix)
            feeders_of[label] = (buses, feeder_load(net, buses))
        buses, load = feeders_of[label]
        data = variant(net, label, buses, load, k, rng, dgs)
        path = out / label / f"{label}_{k:05d}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = "# synthetic utility feeder (benchmarks/make_utility.py)\n" + yaml.dump(
            data, Dumper=dumper, sort_keys=False, width=100)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    manifest = {"specs": [
        *[{"spec": str(p.relative_to(out))} for p in written[:3]],
        *[{"spec": str(p.relative_to(out)), "load_scale": 1.3, "constraints": {"min_damping_ratio": 0.05}}
          for p in written[3:5]],
        {"source": "networks:create_kerber_landnetz_kabel_1", "name": "kabel1-requests",
         "dgs": ["loadbus_1_1:20 kVA", "loadbus_1_3:15 kVA", "loadbus_1_5:15 kVA", "loadbus_2_1:20 kVA",
                 "loadbus_2_2:10 kVA"], "m_pu": 0.01, "n_pu": 0.05},
        {"source": "networks:create_kerber_landnetz_freileitung_1", "name": "freileitung1-requests",
         "dgs": ["bus_1_2:10 kVA", "bus_1_4:10 kVA", "bus_1_6:10 kVA", "bus_1_8:10 kVA", "bus_1_10:10 kVA"],
         "scenarios": ["light=0.3", "full=1.0"], "constraints": {"min_damping_ratio": 0.02}},
    ]}
    (out / "manifest.yaml").write_text("# manifest of a synthetic utility (benchmarks/make_utility.py)\n"
                                       + yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--specs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--networks", choices=["small", "all"], default="all")
    ap.add_argument("--min-dgs", type=int, default=5)
    ap.add_argument("--max-dgs", type=int, default=20)
    a = ap.parse_args(argv)
    paths = build(a.out, a.specs, a.seed, a.networks, (a.min_dgs, a.max_dgs))
    print(f"wrote {len(paths)} specs and {a.out / 'manifest.yaml'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
