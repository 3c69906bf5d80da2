"""Reports: every xlsx sheet read back with pandas, csv folder, md with PNGs, atomic writes."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.cli import run
from lvmg_design.report import resolve, write_report
from lvmg_design.report.tables import EXCEL_SHEET_MAX, sheet_name, spec_hash
from lvmg_design.spec import input_rows, load_spec
from tests.conftest import PAPER, TWO_DG


def read_all(path):
    return pd.read_excel(path, sheet_name=None)


def check_png(path: Path):
    """A real, non-trivial picture: PNG signature, a sensible size, many distinct colours."""
    import matplotlib.image as mpimg

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 20_000          # an empty 7x5 in axes at 110 dpi is ~10 kB
    img = mpimg.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 500
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50                     # lines, markers, shading, text: not a blank canvas


def test_analyze_xlsx_every_sheet(tmp_path, capsys):
    out = tmp_path / "an.xlsx"
    assert run(["analyze", str(PAPER), "--report", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    spec = load_spec(PAPER)
    sheets = read_all(out)
    assert list(sheets) == ["Inputs", "Equilibrium", "Modes", "Participation", "Meta"]
    assert all(len(name) <= EXCEL_SHEET_MAX for name in sheets)
    # Inputs: every spec field, with unit and description
    inputs = sheets["Inputs"]
    assert list(inputs.columns) == ["field", "value", "unit", "description"]
    assert list(inputs["field"]) == [r["field"] for r in input_rows(spec)]
    row = inputs.set_index("field").loc["dgs.DG1.m"]
    assert float(row["value"]) == 0.005 and row["unit"] == "rad/s/W"
    # Equilibrium: the published sharing 2·P_1 = P_2 (15) and the power balance Σ P = P_L
    eq = sheets["Equilibrium"].set_index("DG")
    assert eq.loc["DG2", "P (W)"] == pytest.approx(2 * eq.loc["DG1", "P (W)"], rel=1e-12)
    # Modes: the agreed columns, and the same eigenvalues as a direct eigvals of A_r
    modes = sheets["Modes"]
    assert {"scenario", "Re λ (1/s)", "Im λ (rad/s)", "damping ratio ζ (-)"} <= set(modes.columns)
    A_r = analyze(spec).scenarios[0].state_matrix.A_r
    lam = np.linalg.eigvals(A_r)
    lam = lam[lam.imag >= 0]
    got = modes["Re λ (1/s)"].to_numpy() + 1j * modes["Im λ (rad/s)"].to_numpy()
    # as sets; eigvals of a 5x5 matrix agree to ~1e-12, 1e-9 leaves room for LAPACK paths
    assert np.allclose(np.sort_complex(got), np.sort_complex(lam), atol=1e-9)
    zeta = -modes["Re λ (1/s)"] / np.hypot(modes["Re λ (1/s)"], modes["Im λ (rad/s)"])
    assert np.allclose(zeta, modes["damping ratio ζ (-)"], atol=1e-12)
    # Participation: normalised per mode over the 6 states
    part = sheets["Participation"]
    states = [c for c in part.columns if c not in ("scenario", "mode")]
    assert len(states) == 6
    assert np.allclose(part[states].sum(axis=1), 1.0, atol=1e-9)
    # Meta: version, hash of this very spec, date
    meta = dict(zip(sheets["Meta"]["key"], sheets["Meta"]["value"], strict=True))
    assert meta["spec hash (sha256)"] == spec_hash(spec)
    assert meta["tool version"] and meta["date (UTC)"].endswith("Z")
    assert meta["command"].startswith("lvmg-design analyze")
    # the eigenvalue map is embedded in the Modes sheet
    from openpyxl import load_workbook

    wb = load_workbook(out)
    assert len(wb["Modes"]._images) == 1


def test_check_and_sweep_xlsx_sheets(tmp_path, capsys):
    chk = tmp_path / "check.xlsx"
    # a failed check still writes its report
    assert run(["check", str(TWO_DG), "--min-damping", "0.3", "--report", str(chk)]) == 1
    sheets = read_all(chk)
    assert list(sheets) == ["Inputs", "Check", "Equilibrium", "Modes", "Participation", "Meta"]
    c = sheets["Check"].iloc[0]
    assert not c["pass"] and c["binding"] == "damping (-)"
    assert c["margin damping (-)"] == pytest.approx(sheets["Modes"]["damping ratio ζ (-)"].min() - 0.3, abs=1e-12)
    inputs = sheets["Inputs"].set_index("field")
    assert float(inputs.loc["constraints.min_damping_ratio", "value"]) == 0.3     # the override is recorded
    capsys.readouterr()
    sw = tmp_path / "sweep.xlsx"
    argv = ["sweep", str(TWO_DG), "--param", "dgs.*.coupling.Z", "--from", "0.1", "--to", "0.5", "--steps", "5",
            "--report", str(sw)]
    assert run([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    sheets = read_all(sw)
    assert list(sheets) == ["Inputs", "Sweep", "Sweep eigenvalues", "Crossings", "Meta"]
    pts = sheets["Sweep"]
    assert list(pts.columns[:3]) == ["dgs.*.coupling.Z (ohm)", "feasible", "stable"]
    assert np.allclose(pts["dgs.*.coupling.Z (ohm)"], [p["value"] for p in doc["points"]])
    assert list(pts["stable"]) == [p["stable"] for p in doc["points"]]
    assert np.allclose(pts["critical Re λ (1/s)"], [p["critical"]["re"] for p in doc["points"]])
    eig = sheets["Sweep eigenvalues"]
    assert len(eig) == 5 * 5            # 3N − 1 = 5 eigenvalues of the reduced model per point
    cr = sheets["Crossings"]
    assert cr.iloc[0, 0] == pytest.approx(doc["crossings"][0]["value"], rel=1e-12)
    from openpyxl import load_workbook

    wb = load_workbook(sw)
    assert len(wb["Sweep eigenvalues"]._images) == 1 and len(wb["Sweep"]._images) == 1


def test_md_and_csv_folder(tmp_path, capsys):
    md = tmp_path / "sub" / "sw.md"
    argv = ["sweep", str(TWO_DG), "--param", "dgs.*.m", "--from", "1e-4", "--to", "0.02", "--steps", "6", "--log"]
    assert run([*argv, "--report", str(md)]) == 0
    text = md.read_text(encoding="utf-8")
    links = [line.split("](")[1].rstrip(")") for line in text.splitlines() if line.startswith("![")]
    assert sorted(links) == ["sw_root_locus.png", "sw_stability.png"]
    for link in links:
        check_png(md.parent / link)
    assert "stability: stable -> unstable at dgs.*.m" in text
    csv = tmp_path / "sw.csv"
    assert run([*argv, "--report", str(csv)]) == 0
    assert csv.is_dir()
    files = sorted(p.name for p in csv.iterdir())
    assert files == ["crossings.csv", "inputs.csv", "meta.csv", "root_locus.png", "stability.png", "sweep.csv",
                     "sweep_eigenvalues.csv"]
    pts = pd.read_csv(csv / "sweep.csv")
    assert pts.columns[0] == "dgs.*.m (rad/s/W)" and len(pts) == 6
    capsys.readouterr()


def test_eigenvalue_map_png(tmp_path):
    out = tmp_path / "a.md"
    spec = load_spec(TWO_DG).replace("constraints.min_damping_ratio", 0.2).replace("constraints.min_decay_rate", 2)
    write_report(out, spec, analyze(spec), "lvmg-design analyze x.yaml")
    check_png(tmp_path / "a_eigenvalues.png")


def test_default_and_folder_targets(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert resolve("default", "parametric-two-dg").path == Path("reports/parametric-two-dg")
    assert resolve(str(tmp_path), "my spec").path == tmp_path / "my_spec"
    assert run(["analyze", str(TWO_DG), "--report", "default"]) == 0
    folder = tmp_path / "reports" / "parametric-two-dg"
    names = {p.name for p in folder.iterdir()}
    assert {"analyze.xlsx", "analyze.md", "analyze_csv", "analyze_eigenvalues.png"} <= names
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]      # no staging left behind
    assert run(["analyze", str(TWO_DG), "--report", "nope.pdf"]) == 2
    assert "--report" in capsys.readouterr().err


def test_atomic_replacement(tmp_path, monkeypatch):
    """A failure while writing leaves the old report untouched and no temporary files."""
    import lvmg_design.report.excel as excel

    spec = load_spec(TWO_DG)
    result = analyze(spec)
    out = tmp_path / "r.xlsx"
    write_report(out, spec, result, "lvmg-design analyze")
    before = out.read_bytes()

    def half_then_fail(path, tables, plots):
        Path(path).write_bytes(b"half a workbook")
        raise OSError("disk full")

    monkeypatch.setattr(excel, "write_xlsx", half_then_fail)
    # an OSError while writing is a SpecError naming --report (exit 2, one line), not an internal error
    from lvmg_design.errors import SpecError

    with pytest.raises(SpecError, match="--report.*disk full"):
        write_report(out, spec, result, "lvmg-design analyze")
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.xlsx"]


def test_generic_over_tables(tmp_path):
    """A design result (issue 3) plugs in through tables(): Design and Verification sheets."""

    class DesignLike:
        def to_dict(self):
            return {"status": "solved", "scale": 0.5}

        def tables(self):
            return {"Design": pd.DataFrame({"DG": ["DG1"], "Z before (ohm)": [0.5], "Z after (ohm)": [0.25]}),
                    "Verification": pd.DataFrame({"check": ["eigenvalues"], "passed": [True]}),
                    "A sheet name that is far too long for Excel: [x]": pd.DataFrame({"a": [1]})}

    spec = load_spec(TWO_DG)
    out = tmp_path / "d.xlsx"
    write_report(out, spec, DesignLike(), "lvmg-design min-Z x.yaml", meta={"solver": {"iterations": 12}})
    sheets = read_all(out)
    assert list(sheets)[:3] == ["Inputs", "Design", "Verification"]
    long = list(sheets)[3]
    assert len(long) == EXCEL_SHEET_MAX and "[" not in long
    assert sheets["Design"]["Z after (ohm)"].iloc[0] == 0.25
    meta = dict(zip(sheets["Meta"]["key"], sheets["Meta"]["value"], strict=True))
    assert meta["solver.iterations"] == 12
    md = tmp_path / "d.md"
    write_report(md, spec, DesignLike(), "lvmg-design min-Z x.yaml")
    text = md.read_text(encoding="utf-8")
    assert "## Design" in text and "**status**: solved" in text


def test_sheet_names_unique_and_short():
    used: set[str] = set()
    names = [sheet_name("x" * 40, used), sheet_name("x" * 40, used), sheet_name("a/b:c", used)]
    assert names[0] != names[1] and all(len(n) <= EXCEL_SHEET_MAX for n in names)
    assert names[2] == "a_b_c"


def test_simulate_xlsx_and_time_response_plot(tmp_path, capsys):
    out = tmp_path / "sim.xlsx"
    code = run(["simulate", str(PAPER), "--t-end", "0.3", "--event", "t=0.05 load_scale=1.05",
                "--report", str(out)])
    assert code == 0
    sheets = read_all(out)
    assert list(sheets) == ["Inputs", "Simulation", "Node voltages", "Events", "Agreement", "Final state", "Meta"]
    sim = sheets["Simulation"]
    assert {"time (s)", "DG", "frequency (Hz)", "P (W)", "Q (var)"} <= set(sim.columns)
    assert set(sim["DG"]) == {"DG1", "DG2"}
    md = tmp_path / "sim.md"
    assert run(["simulate", str(PAPER), "--t-end", "0.3", "--event", "t=0.05 load_scale=1.05",
                "--report", str(md)]) == 0
    check_png(tmp_path / "sim_time_response.png")
    assert "sim_time_response.png" in md.read_text()
