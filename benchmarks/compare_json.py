"""Compare two folders of recorded JSON documents (``benchmarks/record_json.py``), timing fields ignored.

``python benchmarks/compare_json.py BEFORE_DIR AFTER_DIR [--rtol R]`` prints every difference (path in
the document, before, after) and exits 0 when the documents are equal, 1 otherwise. Ignored: keys that
are wall-clock measurements (:data:`TIMING_KEYS`, and any key ending in ``seconds``). A run that hit a
wall-time budget (IPOPT ``Maximum_WallTime_Exceeded``, a polish budget) may differ for timing reasons
alone: such differences show up here and must be judged. Numbers are equal within ``--rtol``
(default 0: exact).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: keys whose values are wall-clock times (or derived from them)
TIMING_KEYS = {"seconds", "build_seconds", "wall_seconds", "elapsed", "time_s", "duration", "budget_seconds",
               "ipopt_seconds", "rate"}


def _timing(key: str) -> bool:
    k = key.lower()
    return k in TIMING_KEYS or k.endswith("seconds") or k.endswith("(s)")       # not "_s": E_s, w_s are values


def diff(a, b, path: str, rtol: float, out: list[str]) -> None:
    """Append ``path: before -> after`` for every difference of ``a`` and ``b`` to ``out``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if _timing(str(k)):
                continue
            if k not in a:
                out.append(f"{path}.{k}: (absent) -> {json.dumps(b[k])[:120]}")
            elif k not in b:
                out.append(f"{path}.{k}: {json.dumps(a[k])[:120]} -> (absent)")
            else:
                diff(a[k], b[k], f"{path}.{k}", rtol, out)
        return
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: list of {len(a)} -> list of {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            diff(x, y, f"{path}[{i}]", rtol, out)
        return
    if isinstance(a, bool) or isinstance(b, bool) or not (
            isinstance(a, int | float) and isinstance(b, int | float)):
        if a != b:
            out.append(f"{path}: {json.dumps(a)[:200]} -> {json.dumps(b)[:200]}")
        return
    fa, fb = float(a), float(b)
    if math.isnan(fa) and math.isnan(fb):
        return
    if fa != fb and not (math.isfinite(fa) and abs(fa - fb) <= rtol * max(abs(fa), abs(fb))):
        out.append(f"{path}: {a!r} -> {b!r}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--rtol", type=float, default=0.0)
    args = ap.parse_args(argv)
    before, after = Path(args.before), Path(args.after)
    names = sorted({p.name for p in before.glob("*.json")} | {p.name for p in after.glob("*.json")})
    bad = 0
    for name in names:
        if not (before / name).exists() or not (after / name).exists():
            print(f"{name}: only in {'after' if not (before / name).exists() else 'before'}")
            bad += 1
            continue
        out: list[str] = []
        diff(json.loads((before / name).read_text()), json.loads((after / name).read_text()), "", args.rtol, out)
        if out:
            bad += 1
            print(f"{name}: {len(out)} difference(s)")
            for line in out[:40]:
                print(f"  {line}")
        else:
            print(f"{name}: equal")
    print(f"{len(names) - bad} of {len(names)} documents equal (timing fields ignored)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
