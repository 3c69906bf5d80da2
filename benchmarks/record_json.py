"""Record the JSON documents of the examples in ``problems/`` (issue 20: "no behaviour change").

``python benchmarks/record_json.py OUT_DIR [--only NAME ...]`` runs every job of :data:`JOBS` with
``--json`` and writes one file per job (``<job>.json``: the exit code and the document) into OUT_DIR.
Record once before a refactoring and once after, then compare with
``python benchmarks/compare_json.py BEFORE_DIR AFTER_DIR`` (timing fields ignored).

``--text`` also writes ``<job>.txt``: the text of the job's design result (``DesignResult.text()``, what
the command prints without ``--json``), taken in the same run by wrapping ``DesignResult.to_dict``; compare
two folders with ``diff`` (the wall times in it differ from run to run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
P = ROOT / "problems"
#: the design floors of issue 25's case (the spec files set none)
FLOORS = ["--min-damping", "0.1", "--min-decay", "5"]

#: job name -> lvmg-design arguments (``--json`` is added)
JOBS: dict[str, list[str]] = {}
for spec in sorted(P.glob("*.yaml")):
    JOBS[f"analyze-{spec.stem}"] = ["analyze", str(spec)]
    JOBS[f"check-{spec.stem}"] = ["check", str(spec)]
JOBS.update({
    "minz-paper_min_z": ["min-Z", str(P / "paper_min_z.yaml")],
    "maxdroop-paper_min_z": ["max-droop", str(P / "paper_min_z.yaml")],
    "minz-paper_test_microgrid": ["min-Z", str(P / "paper_test_microgrid.yaml"), *FLOORS],
    "maxdroop-paper_test_microgrid": ["max-droop", str(P / "paper_test_microgrid.yaml"), *FLOORS],
    "minz-paper_detailed": ["min-Z", str(P / "paper_detailed.yaml"), "--model", "simplified", *FLOORS],
    "maxdroop-paper_detailed": ["max-droop", str(P / "paper_detailed.yaml"), "--model", "simplified", *FLOORS],
    "minz-paper_tolerance_robust": ["min-Z", str(P / "paper_tolerance_robust.yaml")],
    "minz-fleet_1000_classes": ["min-Z", str(P / "fleet_1000_classes.yaml")],
})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir")
    ap.add_argument("--only", nargs="*", default=None, help="job names (default: every job)")
    ap.add_argument("--source", default=None, help="import lvmg_design from this folder (an exported older "
                    "commit, e.g. git archive) instead of the installed one")
    ap.add_argument("--text", action="store_true", help="also write <job>.txt, the text of a design result")
    args = ap.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    exe_cmd = _command(args.source, args.text)
    for name, cmd in JOBS.items():
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        env = {**os.environ, "RECORD_TEXT": str((out / f"{name}.txt").resolve())}
        proc = subprocess.run([*exe_cmd, *cmd, "--json"], capture_output=True, text=True, cwd=ROOT, env=env)
        try:
            doc = json.loads(proc.stdout)
        except json.JSONDecodeError:
            doc = {"unparsed_stdout": proc.stdout, "stderr": proc.stderr[-2000:]}
        tmp = out / f".{name}.json.tmp"
        tmp.write_text(json.dumps({"exit": proc.returncode, "document": doc}, indent=1, sort_keys=True))
        tmp.replace(out / f"{name}.json")
        print(f"{name}: exit {proc.returncode}, {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


#: with ``--text``: ``DesignResult.to_dict`` also writes the result's text to ``$RECORD_TEXT``
_TEXT_HOOK = ("import os, lvmg_design.design.result as _r\n_to_dict = _r.DesignResult.to_dict\n"
              "def _recorded(self):\n"
              "    with open(os.environ['RECORD_TEXT'], 'w', encoding='utf-8') as f:\n"
              "        f.write(self.text())\n"
              "    return _to_dict(self)\n"
              "_r.DesignResult.to_dict = _recorded\n")


def _command(source: str | None, text: bool) -> list[str]:
    """The command that runs ``lvmg-design``: the installed one, or one importing ``source`` / with the text hook."""
    if not source and not text:
        return [str(Path(sys.executable).with_name("lvmg-design"))]
    boot = "import sys\n"
    if source:
        # the editable install's import hook would win over sys.path: drop it, then import from the folder
        boot += ("sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in getattr(f, '__module__', '')]\n"
                 f"sys.path.insert(0, {str(Path(source).resolve())!r})\n")
    if text:
        boot += _TEXT_HOOK
    boot += "sys.argv[0] = 'lvmg-design'\nfrom lvmg_design.cli import main\nsys.exit(main())\n"
    return [sys.executable, "-c", boot]


if __name__ == "__main__":
    raise SystemExit(main())
