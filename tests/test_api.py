"""The public Python API: the README's notebook example runs and uses only ``lvmg_design.*`` names;
results print short and convert to frames."""

from __future__ import annotations

import ast
import builtins
import re
from pathlib import Path

import pytest

import lvmg_design as lv

ROOT = Path(__file__).resolve().parents[1]


def _example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- api-example -->\s*```python\n(.*?)```", text, re.S)
    assert m, "README has no <!-- api-example --> python block"
    return m.group(1)


def test_the_readme_example_uses_only_lvmg_design_names():
    tree = ast.parse(_example())
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert [(a.name, a.asname) for n in imports for a in n.names] == [("lvmg_design", "lv")]
    used = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "lv"}
    assert used and used <= set(lv.__all__), used - set(lv.__all__)
    assigned = {t.id for n in ast.walk(tree) for t in ast.walk(n)
                if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)}
    assigned |= {n.name for n in ast.walk(tree) if isinstance(n, ast.ExceptHandler) and n.name}
    loaded = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
    # every free name is a builtin, the module alias or a variable of the example itself
    assert loaded <= assigned | {"lv"} | set(dir(builtins))


def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    code = _example().replace('"problems/', f'"{ROOT.as_posix()}/problems/')
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md example", "exec"), {})      # noqa: S102 - our own README
    out = capsys.readouterr().out
    assert "AnalysisResult(name='paper-test-microgrid'" in out
    assert "'multiplicity': 299" in out                      # DG1's differential modes, 300 - 1
    assert "stability: unstable -> stable" in out             # the located crossing
    assert "solved" in out
    assert "analysis.model: unknown model 'no-such-model'" in out
    assert (tmp_path / "paper.xlsx").stat().st_size > 0


@pytest.mark.parametrize("name", ["analyze", "check", "sweep", "simulate", "study", "min_z", "max_droop",
                                  "write_report"])
def test_the_package_exports_every_command(name):
    assert callable(getattr(lv, name)) and name in lv.__all__


def test_a_result_prints_short():
    spec = lv.load_spec(ROOT / "problems" / "paper_test_microgrid.yaml")
    result = lv.analyze(spec)
    # the dataclass repr of a 2-DG analysis was 5.3 kB of raw arrays
    assert len(repr(result)) < 300 and "array" not in repr(result)
    assert len(repr(result.scenarios[0])) < 300
    assert list(result.to_frame().columns)[:2] == ["scenario", "Re λ (1/s)"]
    chk = lv.check(spec, factors=False)
    assert "passed=True" in repr(chk) and "pass" in chk.to_frame().columns


def test_library_errors_name_parameters_and_the_cli_names_flags(run_cli):
    spec = lv.load_spec(ROOT / "problems" / "parametric_two_dg.yaml")
    with pytest.raises(lv.SpecError) as exc:
        lv.sweep(spec, "dgs.*.m", 1e-3, 1e-3, 3)
    assert exc.value.problems[0][0] == "stop" and "--" not in str(exc.value)
    code, _, err = run_cli("sweep", ROOT / "problems" / "parametric_two_dg.yaml", "--param", "dgs.*.m",
                           "--from", "1e-3", "--to", "1e-3")
    assert code == 2 and err.strip() == "lvmg-design: --to: equals --from (0.001); give a range"
    with pytest.raises(lv.SpecError, match=r"^t_end: must be a positive time"):
        lv.simulate(spec, t_end=-1.0)


def test_the_same_bad_override_reads_the_same_in_check_and_min_z(run_cli):
    path = ROOT / "problems" / "paper_min_z.yaml"
    errors = {run_cli(cmd, path, "--min-damping", "-1")[2] for cmd in ("check", "min-Z", "max-droop")}
    # one wording for all three commands, naming the flag and the spec field it overrides
    assert len(errors) == 1
    (line,) = errors
    assert line.startswith("lvmg-design: --min-damping:") and "constraints.min_damping_ratio" in line


def test_str_of_a_result_is_what_the_cli_prints(run_cli):
    path = ROOT / "problems" / "parametric_two_dg.yaml"
    spec = lv.load_spec(path)
    code, out, _ = run_cli("analyze", path)
    assert code == 0 and out == str(lv.analyze(spec)) + "\n"
    code, out, _ = run_cli("sweep", path, "--param", "dgs.*.coupling.Z", "--from", "0.05", "--to", "1",
                           "--steps", "5", "--log")
    assert code == 0 and out == str(lv.sweep(spec, "dgs.*.coupling.Z", 0.05, 1.0, 5, log=True)) + "\n"


def test_operating_point_arrays_are_read_only():
    spec = lv.load_spec(ROOT / "problems" / "paper_test_microgrid.yaml")
    op = lv.analyze(spec).scenarios[0].op
    assert isinstance(op, lv.OperatingPoint) and isinstance(op.w_e, float)
    with pytest.raises(ValueError, match="read-only"):
        op.P[0] = 0.0
