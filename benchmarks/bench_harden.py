"""Cost of the hardening (issue 12): the strict YAML loader and the validation against the plain ones.

Prints, for specs of 100, 1000 and 5000 DGs written in plain SI numbers: the best of 5 wall times of
plain libyaml (``yaml.load`` with ``CSafeLoader``, what the loader was before) and of
:func:`lvmg_design.yamlload.load_yaml` (duplicate keys refused, aliases measured before they are
expanded), their ratio measured in the same run, and the time of the whole ``parse_spec``
(loader + validation). Then the time to refuse a 0.6 kB alias bomb of 1e9 leaves (the plain loader
is not run on it: it would expand to gigabytes). Run: .venv/bin/python benchmarks/bench_harden.py
"""

from __future__ import annotations

import time

import yaml

from lvmg_design.errors import SpecError
from lvmg_design.spec import parse_spec
from lvmg_design.yamlload import load_yaml


def spec_text(N: int) -> str:
    dgs = "\n".join(f"  - {{name: DG{i}, m: 0.001, n: 0.001, coupling: {{R: 0.1, L: 0.001}}}}" for i in range(N))
    return ("name: bench\nsystem: {phases: 3, nominal_voltage: 180, nominal_frequency: 377, "
            "power_filter_cutoff: 31.4}\ndgs:\n" + dgs + "\nloads:\n  - {name: l, R: 10, X: 5}\n")


def best(fn, repeat: int = 5) -> float:
    out = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def main() -> None:
    print(f"{'DGs':>6}{'plain libyaml (ms)':>20}{'load_yaml (ms)':>16}{'ratio':>8}{'parse_spec (ms)':>17}")
    for N in (100, 1000, 5000):
        text = spec_text(N)
        plain = best(lambda text=text: yaml.load(text, Loader=yaml.CSafeLoader))
        strict = best(lambda text=text: load_yaml(text))
        full = best(lambda text=text: parse_spec(text), repeat=3)
        print(f"{N:>6}{plain * 1e3:>20.1f}{strict * 1e3:>16.1f}{strict / plain:>8.2f}{full * 1e3:>17.1f}")
    levels = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    levels += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    bomb = "\n".join(levels) + "\n"

    def refuse() -> None:
        try:
            load_yaml(bomb)
        except SpecError:
            return
        raise AssertionError("the alias bomb was accepted")

    print(f"alias bomb ({len(bomb)} bytes, 1e9 leaves expanded): refused in {best(refuse) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
