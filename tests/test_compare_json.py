"""benchmarks/compare_json.py finds every difference except timing fields (the no-behaviour-change check)."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _compare():
    spec = importlib.util.spec_from_file_location("compare_json", ROOT / "benchmarks" / "compare_json.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_differences_are_found_and_timing_is_ignored(tmp_path):
    cmp_ = _compare()
    doc = {"exit": 0, "document": {"status": "solved", "solver": {"seconds": 1.0, "wall_seconds": 2.0,
                                                                   "iterations": 12},
                                   "dgs": [{"Z": 0.25}], "continuation": [{"seconds": 3.0, "x": [1.0]}]}}
    timing_only = json.loads(json.dumps(doc))
    timing_only["document"]["solver"].update(seconds=9.0, wall_seconds=8.0)
    timing_only["document"]["continuation"][0]["seconds"] = 7.0
    out: list[str] = []
    cmp_.diff(doc, timing_only, "", 0.0, out)
    assert out == []
    changed = json.loads(json.dumps(doc))
    changed["document"]["dgs"][0]["Z"] = 0.2500001
    changed["document"]["status"] = "feasible"
    changed["document"]["solver"]["iterations"] = 13
    out = []
    cmp_.diff(doc, changed, "", 0.0, out)
    assert sorted(line.split(":")[0] for line in out) == [
        ".document.dgs[0].Z", ".document.solver.iterations", ".document.status"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "x.json").write_text(json.dumps(doc))
    (tmp_path / "b" / "x.json").write_text(json.dumps(timing_only))
    assert cmp_.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    (tmp_path / "b" / "x.json").write_text(json.dumps(changed))
    assert cmp_.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1
