"""Fuzz of every spec field and every numeric option: exit code, one line naming the field, no traceback.

Table-driven (deterministic, in-process through :func:`lvmg_design.cli.run` for speed): every
numeric leaf of a spec that sets every field is replaced by each value of :data:`BAD_NUMBERS`
(NaN, ±inf, booleans, containers, unit mix-ups, 400-digit integers, ±1e±300); every categorical
field by wrong types; structures, YAML faults, special files and every numeric option by bad
values. Each case must exit 2 (bad input) with exactly one stderr line that names the field or
flag, print nothing on stdout and never say "internal error" or show a traceback. Every case
runs under an alarm (a hang fails the case instead of blocking CI); the memory of refusing the
alias bombs and huge values is bounded with tracemalloc. Signals and special files that need a real process are in
``test_harden.py``.
"""

from __future__ import annotations

import copy
import os
import signal
from contextlib import contextmanager

import pytest
import yaml

from tests.conftest import PROBLEMS

# a spec that sets every field of the schema (so every field is fuzzed)
FULL = {
    "name": "fuzz",
    "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
               "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
    "dgs": [
        {"name": "DG1", "node": "b1", "count": 1, "m": 0.005, "n": 0.01, "rating": 5000,
         "power_filter_cutoff": 31.85, "coupling": {"R": 0.11, "L": 0.77e-3},
         "inner": {"preset": "pogaku2007", "coupling": "physical", "Lf": 1.35e-3, "rLf": 0.1, "Cf": 50e-6,
                   "Kpv": 0.05, "Kiv": 390.0, "Kpc": 10.5, "Kic": 16000.0, "F": 0.75}},
        {"name": "DG2", "node": "b2", "m": 0.0025, "n": 0.005, "coupling": {"R": 0.19, "X": 0.59},
         # a virtual coupling: Rv, Lv as the coupling minus the physical inductor (else a contradiction)
         "inner": {"coupling": "virtual", "Lc": 0.35e-3, "rLc": 0.03, "Rv": 0.19 - 0.03, "Lv": 0.59 / 377 - 0.35e-3}},
        {"name": "DG3", "node": "b2", "m": 0.0025, "n": 0.005, "coupling": {"Z": 0.6, "theta": 1.2},
         "secondary": False},
        # per-unit droops and coupling on the rating (lvmg_design.perunit)
        {"name": "DG4", "node": "b1", "m_pu": 0.01, "n_pu": 0.05, "rating": 5000,
         "coupling": {"R_pu": 0.02, "X_pu": 0.1}},
    ],
    # a grid-following class with every field (docs/gfl.md)
    "gfls": [{"name": "PV1", "node": "b2", "count": 2, "rating": 2000, "P": 500, "Q": 100,
              "pll": {"preset": "psid", "kp": 31.7, "ki": 1768.0}, "current": {"kp": 10.5, "ki": 16000.0},
              "support": {"m": 0.01, "n": 0.05}, "voltage_filter_cutoff": 500.0, "Lf": 1.35e-3, "rLf": 0.1,
              "Cf": 20e-6}],
    "loads": [{"name": "load1", "node": "b1", "R": 47, "X": 56.5,
               "model": {"z": 0.5, "i": 0.2, "p": 0.3, "tau": 0.002}},
              {"name": "load2", "node": "b2", "R": 40, "L": 0.1,
               "model": {"type": "exponential", "np": 1.5, "nq": 2.5}},
              {"name": "load3", "node": "b2", "P": 1000, "Q": 300}],
    "lines": [{"name": "l12", "from": "b1", "to": "b2", "R": 0.0815, "X": 0.068},
              {"name": "l12b", "from": "b1", "to": "b2", "R": 0.0815, "L": 0.0002}],
    "scenarios": [{"name": "nominal", "load_scale": 1.0}],
    # network-static: the simplified model refuses a GFL support droop (docs/gfl.md), which this spec sets
    "analysis": {"model": "network-static", "equilibrium": "auto"},
    "constraints": {"min_decay_rate": 0.1, "min_damping_ratio": 0.01, "max_frequency_deviation": 5.0,
                    "max_voltage_deviation": 10.0, "damping_modes": "droop",
                    "node_voltage": [0.9, 1.1], "max_loading": 1.0, "frequency_band": [370.0, 385.0],
                    "min_load_served": 0.9},
    "design": {"min_Z": {"vary": ["DG1"], "keep": "angle", "common_scale": False, "bounds": {"Z": [0.01, 10.0]}},
               "max_droop": {"vary": "m", "proportional": True,
                             "bounds": {"m": [1e-5, 1.0], "n": [1e-5, 1.0]}},
               "formulation": "auto", "verify_model": "simplified", "robust": False,
               "certificate_samples": 10000},
    "tolerances": {"dgs.*.m": 0.1},
    "secondary": {"frequency": {"ki": 2.0}, "voltage": {"ki": 1.0}, "scheme": "centralised", "delay": 0.01,
                  "consensus": 10.0},
}

# (label, YAML text of the value): each must be refused in every numeric field
BAD_NUMBERS = [
    ("nan", ".nan"), ("inf", ".inf"), ("-inf", "-.inf"), ("true", "true"), ("false", "false"),
    ("list", "[1, 2]"), ("map", "{a: 1}"), ("huge int", "1" + "0" * 400), ("1e300", "1.0e+300"),
    ("-1e300", "-1.0e+300"), ("1e-300", "1.0e-300"), ("string nan", "'nan'"), ("wrong unit", "'3 kg'"),
    ("word", "fast"), ("empty string", "''"),
]


def numeric_leaves(data, path=()):
    """(path, display name) of every numeric leaf of ``data`` (bounds pairs: each entry)."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield from numeric_leaves(v, (*path, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from numeric_leaves(v, (*path, i))
    elif isinstance(data, int | float) and not isinstance(data, bool):
        yield path


def display(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def named(path) -> str:
    """The part of the field's path the message must contain (bounds pairs: the bounds key)."""
    if path[:1] == ("tolerances",):
        return "tolerances"
    if "bounds" in path:
        return display(path[: path.index("bounds") + 2])
    return display(path)


NUMERIC = list(numeric_leaves(FULL))


def _keys(data, out=None):
    out = set() if out is None else out
    if isinstance(data, dict):
        for k, v in data.items():
            out.add(k)
            _keys(v, out)
    elif isinstance(data, list):
        for v in data:
            _keys(v, out)
    return out


def test_the_table_covers_every_field_of_the_schema():
    # every field of every spec model class appears in FULL, so a new field is fuzzed too (or this
    # fails and it must be added)
    from pydantic import BaseModel

    import lvmg_design.spec as spec_mod

    present = _keys(FULL)
    missing = []
    for obj in vars(spec_mod).values():
        if isinstance(obj, type) and issubclass(obj, BaseModel) and obj.__module__ == spec_mod.__name__:
            for name, field in obj.model_fields.items():
                if (field.alias or name) not in present and not name.startswith("_"):
                    missing.append(f"{obj.__name__}.{field.alias or name}")
    assert not missing, missing


def set_at(data, path, value):
    d = data
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


@contextmanager
def alarm(seconds: int):
    """Fail (not hang) when a case takes longer than ``seconds``: a bound, not a speed test."""
    def boom(signum, frame):
        raise TimeoutError(f"case exceeded {seconds} s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def assert_clean(code, out, err, expected_code, *names):
    assert code == expected_code, (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    # the whole line is short: a 2 MB repr of an input never reaches the terminal
    assert len(lines[0]) <= 1600, len(lines[0])
    for name in names:
        assert name in lines[0], (name, lines[0])
    if expected_code == 2:
        assert out == ""


def write_spec(tmp_path, data=None, text=None):
    p = tmp_path / "spec.yaml"
    p.write_text(text if text is not None else yaml.safe_dump(data, sort_keys=False))
    return p


def test_full_spec_is_valid(tmp_path, run_cli):
    # analyze, not check: check's margin factors rescale every coupling, which an explicit inner.Rv/Lv
    # then contradicts (exit 2 on a valid spec; reported, not fixed here)
    code, out, err = run_cli("analyze", write_spec(tmp_path, FULL))
    assert code in (0, 1), err       # a verdict, not an input error
    assert "Traceback" not in err


@pytest.mark.parametrize("path", NUMERIC, ids=display)
def test_every_numeric_field_refuses_bad_numbers(path, tmp_path, run_cli):
    key = display(path)
    with alarm(20):
        for label, text in BAD_NUMBERS:
            data = copy.deepcopy(FULL)
            set_at(data, path, "__BAD__")
            body = yaml.safe_dump(data, sort_keys=False).replace("__BAD__", text)
            code, out, err = run_cli("analyze", write_spec(tmp_path, text=body))
            assert code == 2, (key, label, err)
            assert_clean(code, out, err, 2, named(path))


REQUIRED_NUMERIC = [("system", "nominal_voltage"), ("system", "nominal_frequency"), ("dgs", 0, "m"),
                    ("dgs", 0, "n"), ("lines", 0, "R")]


@pytest.mark.parametrize("path", REQUIRED_NUMERIC, ids=display)
def test_null_is_refused_where_a_number_is_required(path, tmp_path, run_cli):
    data = copy.deepcopy(FULL)
    set_at(data, path, None)
    assert_clean(*run_cli("analyze", write_spec(tmp_path, data)), 2, display(path))


CATEGORICAL = [
    (("system", "phases"), [2, True, "three", 3.5]),
    (("analysis", "model"), ["detailedx", 1, True]),
    (("analysis", "equilibrium"), ["newton", 0]),
    (("design", "min_Z", "keep"), ["both", 1]),
    (("design", "min_Z", "common_scale"), ["yes", 1, 0.0]),
    (("design", "max_droop", "proportional"), ["no", 2]),
    (("design", "max_droop", "vary"), ["q", 1]),
    (("design", "formulation"), ["sdp", 1, "MODAL"]),
    (("design", "verify_model"), ["exact", 1, True]),
    (("design", "robust"), ["yes", 2, 0.5]),
    (("constraints", "damping_modes"), ["some", 0, True]),
    (("design", "min_Z", "vary"), [[], ["DGX"], "DG1", 3]),
    (("dgs", 0, "count"), [True, 0, -1, 1.5, 10**400, 10**7, "two"]),
    (("dgs", 0, "name"), ["", 5, None]),
    (("loads", 0, "name"), ["", None]),
    # shares that do not sum to 1, a negative share or exponent, a mix of the two forms, a bare word
    (("loads", 0, "model"), [{"z": 0.5, "p": 0.6}, {"z": 1.2, "p": -0.2}, {"p": 0.3}, {"z": 1, "np": 2},
                             {"type": "exponential", "np": -1, "nq": 2}, {"type": "exponential", "np": 1},
                             {"type": "constant"}, "zip", 1]),
    (("loads", 1, "model", "type"), ["exp", 1, None]),
    (("secondary", "scheme"), ["distributed", 1, None]),
    (("secondary",), [{}, {"delay": 0.1}, "on", 1]),
    (("secondary", "frequency"), [{}, {"ki": 0}, {"ki": -1}, 5]),
    (("dgs", 2, "secondary"), ["no", 1, 0.0]),
    (("scenarios",), [[], None, {"a": 1}]),
    (("dgs",), [None, "DG1"]),
    (("gfls", 0, "pll"), ["fastest", 1, {"preset": "kaura"}, {"kp": 0}]),
    (("gfls", 0, "support"), ["droop", {"k": 1}]),
    (("gfls", 0, "count"), [True, 0, 1.5]),
    (("gfls", 0, "name"), ["", "DG1", None]),
    (("tolerances",), [{"dgs.*.m": 1.5}, {"dgs.*.m": -0.1}, {"dgs.*.m": True}, {"nope.x": 0.1}, [1]]),
]


@pytest.mark.parametrize("path,values", CATEGORICAL, ids=[display(p) for p, _ in CATEGORICAL])
def test_categorical_fields_refuse_wrong_values(path, values, tmp_path, run_cli):
    with alarm(20):
        for value in values:
            data = copy.deepcopy(FULL)
            set_at(data, path, value)
            text = yaml.safe_dump(data, sort_keys=False)
            code, out, err = run_cli("analyze", write_spec(tmp_path, text=text))
            assert_clean(code, out, err, 2, display(path).split("[")[0] if path[0] == "tolerances" else display(path))


BOMB = """
a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]
c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]
d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]
e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]
f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]
g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]
h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g, *g]
"""

GOOD_TEXT = (PROBLEMS / "parametric_two_dg.yaml").read_text()

STRUCTURE = [
    ("top-level list", "- 1\n- 2\n", "mapping"),
    ("scalar", "3\n", "mapping"),
    ("empty", "", "empty"),
    ("comment only", "# nothing\n", "empty"),
    ("unknown key", GOOD_TEXT + "extra: 1\n", "extra: unknown key"),
    ("duplicate top key", GOOD_TEXT + "name: again\n", "duplicate key 'name'"),
    ("duplicate nested key", GOOD_TEXT.replace("phases: 3", "phases: 3\n  phases: 1"), "duplicate key 'phases'"),
    ("duplicate in flow map", GOOD_TEXT.replace("m: 0.001, n: 0.001, coupling: {Z: 0.5",
                                                "m: 0.001, m: 0.002, n: 0.001, coupling: {Z: 0.5", 1),
     "duplicate key 'm'"),
    ("bad indentation", "name: x\n  system: 1\n bad", "not valid YAML"),
    ("tab", "name: x\n\tsystem: 1\n", "not valid YAML"),
    ("alias bomb in a numeric field", BOMB + GOOD_TEXT.replace("nominal_voltage: 180", "nominal_voltage: *h"),
     "aliases"),
    ("alias bomb in tolerances", BOMB + GOOD_TEXT + "tolerances: {dgs.*.m: *h}\n", "aliases"),
    ("recursive alias", "name: &x [*x]\n", "recursive alias"),
    ("python tag", "name: !!python/object:os.system [ls]\n", "not valid YAML"),
    ("deep nesting", "name: " + "[" * 5000 + "]" * 5000 + "\n", ""),
    ("long string value", GOOD_TEXT.replace("nominal_voltage: 180", "nominal_voltage: '" + "9" * 2_000_000 + "'"),
     "system.nominal_voltage"),
]


@pytest.mark.parametrize("label,text,expected", STRUCTURE, ids=[s[0] for s in STRUCTURE])
def test_structure_and_yaml_faults(label, text, expected, tmp_path, run_cli):
    with alarm(20):
        code, out, err = run_cli("analyze", write_spec(tmp_path, text=text))
    assert_clean(code, out, err, 2, expected)


def test_recursive_alias_in_a_mapping_is_refused(tmp_path, run_cli):
    # a mapping that contains itself: expanded size infinite, refused before construction
    text = GOOD_TEXT + "design: &d {min_Z: *d}\n"
    with alarm(20):
        assert_clean(*run_cli("analyze", write_spec(tmp_path, text=text)), 2)


def test_size_budget_of_the_spec_file(tmp_path, run_cli, monkeypatch):
    monkeypatch.setenv("LVMG_MAX_SPEC_BYTES", "1000")
    assert_clean(*run_cli("analyze", write_spec(tmp_path, text=GOOD_TEXT + "#" * 2000 + "\n")), 2,
                 "LVMG_MAX_SPEC_BYTES")


def test_spec_path_special_files(tmp_path, run_cli):
    with alarm(10):
        assert_clean(*run_cli("analyze", "/dev/zero"), 2, "not a regular file")
        assert_clean(*run_cli("analyze", "/dev/null"), 2, "not a regular file")
        fifo = tmp_path / "fifo.yaml"
        os.mkfifo(fifo)
        assert_clean(*run_cli("analyze", fifo), 2, "not a regular file")     # open() would block forever
        assert_clean(*run_cli("analyze", tmp_path), 2)
        assert_clean(*run_cli("analyze", tmp_path / "missing.yaml"), 2, "file not found")
        bad = tmp_path / "latin1.yaml"
        bad.write_bytes(b"name: caf\xe9\n")
        assert_clean(*run_cli("analyze", bad), 2, "UTF-8")


TWO = str(PROBLEMS / "parametric_two_dg.yaml")
STUDY = str(PROBLEMS / "paper_tolerance_study.yaml")
MIN_Z = str(PROBLEMS / "paper_min_z.yaml")
DETAILED = str(PROBLEMS / "paper_detailed.yaml")

# (argv, flag the message must name, exit code)
OPTIONS = [
    (["study", STUDY, "--samples", "2", "--seed", "-1"], "--seed", 2),
    (["study", STUDY, "--samples", "2", "--seed", str(2**70)], "--seed", 2),
    (["study", STUDY, "--samples", "0"], "--samples", 2),
    (["study", STUDY, "--samples", "1000000000"], "--samples", 2),
    (["min-Z", TWO, "--min-decay", "inf"], "--min-decay", 2),
    (["min-Z", TWO, "--min-decay", "nan"], "--min-decay", 2),
    (["min-Z", TWO, "--min-decay", "-1"], "--min-decay", 2),
    (["min-Z", TWO, "--min-damping", "1"], "--min-damping", 2),
    (["max-droop", TWO, "--min-damping", "-0.1"], "--min-damping", 2),
    (["max-droop", TWO, "--min-damping", "nan"], "--min-damping", 2),
    (["check", TWO, "--min-damping", "inf"], "--min-damping", 2),
    (["check", TWO, "--min-decay", "1e30"], "--min-decay", 2),
    (["simulate", TWO, "--atol", "-1"], "--atol", 2),
    (["simulate", TWO, "--atol", "inf"], "--atol", 2),
    (["simulate", TWO, "--rtol", "0"], "--rtol", 2),
    (["simulate", TWO, "--rtol", "nan"], "--rtol", 2),
    (["simulate", TWO, "--t-end", "1e4"], "--t-end", 2),
    (["simulate", TWO, "--t-end", "inf"], "--t-end", 2),
    (["simulate", TWO, "--t-end", "0"], "--t-end", 2),
    (["simulate", TWO, "--dt", "1e-12"], "--t-end/--dt", 2),
    (["simulate", TWO, "--dt", "0"], "--dt", 2),
    (["simulate", TWO, "--dt", "nan"], "--dt", 2),
    (["simulate", TWO, "--plot", "x.txt"], "--plot", 2),
    (["simulate", TWO, "--plot", "/dev/null/x.png"], "--plot", 2),
    (["simulate", TWO, "--event", "t=0.5 load_scale=1e300"], "--event", 2),
    (["simulate", TWO, "--event", "t=0.5 load_scale=inf"], "--event", 2),
    (["simulate", TWO, "--event", "t=0.5 load_scale=true"], "--event", 2),
    (["simulate", TWO, "--event", "t=nan load_scale=1.1"], "--event", 2),
    (["simulate", TWO, "--event", "t=0.5 dgs.DG1.m=inf"], "--event", 2),
    (["simulate", TWO, "--event", "t=0.5 dgs.DG1.m=1e-300"], "--event", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "1", "--steps", "100000000000000000000"],
     "--steps", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "1", "--steps", "10000000"], "--steps", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "1", "--steps", "1"], "--steps", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "1", "--steps", "1e20"], "--steps", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "nan", "--to", "1"], "--from", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "inf"], "--to", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-4", "--to", "1e300"], "--to", 2),
    (["sweep", TWO, "--param", "dgs.*.nope", "--from", "1", "--to", "2"], "--param", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1", "--to", "1"], "--to", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "-1", "--to", "1", "--log"], "--from", 2),
    (["analyze", TWO, "--model", "nope"], "--model", 2),
    (["import-pandapower", "networks:example_simple", "--dg", "0:5 kVA", "--m-pu", "nan"], "--m-pu", 2),
    (["import-pandapower", "networks:example_simple", "--dg", "0:5 kVA", "--n-pu", "-1"], "--n-pu", 2),
    (["import-pandapower", "networks:example_simple", "--dg", "0:5 kVA", "--out", "/dev/null/s.yaml"], "--out", 2),
    (["analyze", TWO, "--report", "r.pdf"], "--report", 2),
    (["check", TWO, "--report", "/dev/null/r.xlsx"], "--report", 2),
    (["check", TWO, "--report", "/proc/no-such-dir/r.md"], "--report", 2),
    (["study", STUDY, "--samples", "2", "--report", "/dev/null/x.xlsx"], "--report", 2),
    # issue 21 item 4: the commands and options added since (tradeoff, --write-spec, --scale, quoting)
    (["tradeoff", MIN_Z, "--to", "1e300"], "--to", 2),
    (["tradeoff", MIN_Z, "--from", "1e-300"], "--from", 2),
    (["tradeoff", MIN_Z, "--from", "nan"], "--from", 2),
    (["tradeoff", MIN_Z, "--steps", "1"], "--steps", 2),
    (["tradeoff", MIN_Z, "--steps", "100000000"], "--steps", 2),
    (["tradeoff", MIN_Z, "--min-damping", "1"], "--min-damping", 2),
    (["tradeoff", MIN_Z, "--min-damping", "nan"], "--min-damping", 2),
    (["tradeoff", MIN_Z, "--report", "r.pdf"], "--report", 2),
    (["min-Z", TWO, "--write-spec", "x.txt"], "--write-spec", 2),
    (["min-Z", TWO, "--write-spec", "/dev/null/x.yaml"], "--write-spec", 2),
    (["min-Z", TWO, "--write-spec", "y" * 300 + ".yaml"], "--write-spec", 2),
    (["max-droop", TWO, "--certificate-samples", "0"], "--certificate-samples", 2),
    (["min-Z", TWO, "--robust", "--certificate-samples", "-5"], "--certificate-samples", 2),
    (["check", TWO, "--report", "y" * 300 + ".md"], "--report", 2),
    (["sweep", TWO, "--scale", "dgs.*.nope", "--from", "1", "--to", "2"], "--scale", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--scale", "dgs.*.m", "--from", "1", "--to", "2"], "--param", 2),
    (["sweep", TWO, "--param", "dgs.*.m", "--from", "1e-3", "--to", "1e-2", "--scenario", "nope"], "--scenario", 2),
    (["sweep", TWO, "--param", 'loads["*"].P', "--from", "1", "--to", "2"], "--param", 2),
    (["sweep", TWO, "--param", "lines.*.R", "--from", "1", "--to", "2"], "--param", 2),
    (["sweep", DETAILED, "--param", "dgs.*.inner.Kiv", "--from", "1", "--to", "2", "--model", "simplified"],
     "--param", 2),
    (["simulate", TWO, "--plot-units", "xx"], "--plot-units", 2),
    (["simulate", TWO, "--event", "t=0.5 loads['*'].P=1000"], "--event", 2),
    (["screen", TWO, "--min-damping", "nan"], "--min-damping", 2),
    (["screen", TWO, "--min-decay", "-1"], "--min-decay", 2),
    (["screen", TWO, "--spec-timeout", "-1"], "--spec-timeout", 2),
    (["screen", TWO, "--spec-timeout", "inf"], "--spec-timeout", 2),
    (["screen", TWO, "--workers", "-3"], "--workers", 2),
    (["screen", TWO, "--out", "r.pdf"], "--out", 2),
    (["screen", TWO, "--out", "/dev/null/r.parquet"], "--out", 2),
    (["screen", TWO, "--model", "nope"], "--model", 2),
    (["screen", "no-such-folder/"], "INPUT[0]", 2),
    (["screen", "no/**/*.yaml"], "INPUT[0]", 2),
]


@pytest.mark.parametrize("argv,flag,code", OPTIONS, ids=[" ".join(a[:1] + a[2:]) for a, _, _ in OPTIONS])
def test_bad_options_name_the_flag(argv, flag, code, run_cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with alarm(20):
        assert_clean(*run_cli(*argv), code, flag)


def test_report_target_under_a_file_is_refused_before_work(tmp_path, run_cli):
    f = tmp_path / "a.txt"
    f.write_text("x")
    assert_clean(*run_cli("check", TWO, "--report", f / "r.xlsx"), 2, "--report", "is a file")
    assert list(tmp_path.iterdir()) == [f]


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_report_target_unwritable_is_refused_before_work(tmp_path, run_cli):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert_clean(*run_cli("check", TWO, "--report", ro / "r.xlsx"), 2, "--report", "cannot write")
    finally:
        ro.chmod(0o700)


def test_state_budget(tmp_path, run_cli, monkeypatch):
    # 40 distinct units in the network model: 120+ states against a budget of 100
    data = yaml.safe_load(GOOD_TEXT)
    data["dgs"] = [dict(data["dgs"][0], name=f"DG{i}") for i in range(40)]
    monkeypatch.setenv("LVMG_MAX_STATES", "100")
    assert_clean(*run_cli("analyze", write_spec(tmp_path, data), "--model", "network-static"), 2,
                 "--model", "LVMG_MAX_STATES")
    assert_clean(*run_cli("analyze", write_spec(tmp_path, data)), 2, "dgs", "LVMG_MAX_STATES")


def test_budget_variable_itself_is_checked(run_cli, monkeypatch):
    monkeypatch.setenv("LVMG_MAX_GRID_POINTS", "many")
    assert_clean(*run_cli("sweep", TWO, "--param", "dgs.*.m", "--from", "1e-3", "--to", "1"), 2,
                 "LVMG_MAX_GRID_POINTS")


@pytest.mark.parametrize(("var", "argv"), [
    ("LVMG_MAX_SECONDS", ["check", TWO]),
    ("LVMG_MAX_DESIGN_MB", ["min-Z", TWO]),
    ("LVMG_MAX_FACTOR_SECONDS", ["check", TWO]),
    ("LVMG_MAX_REPORT_ROWS", ["study", STUDY, "--samples", "2"]),
])
def test_new_budget_variables_are_checked(var, argv, run_cli, monkeypatch):
    for bad in ("abc", "0", "-3"):
        monkeypatch.setenv(var, bad)
        with alarm(20):
            assert_clean(*run_cli(*argv), 2, var)


def test_design_commands_name_the_flag_or_the_spec_path(tmp_path, run_cli):
    assert_clean(*run_cli("min-Z", TWO, "--min-damping", "2"), 2, "--min-damping")
    data = yaml.safe_load(GOOD_TEXT)
    data["constraints"] = {"min_damping_ratio": 2}
    assert_clean(*run_cli("min-Z", write_spec(tmp_path, data)), 2, "constraints.min_damping_ratio")


PHYSICS = [
    # a near short circuit: Newton's trivial root V_L ≈ 0 must not be analysed as "stable"
    ("short circuit", {"loads": [{"name": "l", "R": 1e-4}]}, "short circuit"),
    ("tiny load impedance", {"loads": [{"name": "l", "R": 1e-3, "X": 1e-3}]}, "short circuit"),
]


@pytest.mark.parametrize("label,change,expected", PHYSICS, ids=[p[0] for p in PHYSICS])
def test_non_physical_operating_point_is_refused_with_a_reason(label, change, expected, tmp_path, run_cli):
    data = yaml.safe_load(GOOD_TEXT)
    data.update(change)
    for cmd in ("analyze", "check"):
        code, out, err = run_cli(cmd, write_spec(tmp_path, data))
        assert_clean(code, out, err, 1, "infeasible operating point", expected)
        assert "PASS" not in out and "stable" not in out


@pytest.mark.parametrize("label", ["alias bomb in a numeric field", "alias bomb in tolerances", "long string value"])
def test_memory_bound_of_the_refusal(label, tmp_path, run_cli):
    # the alias bombs and the 2 MB string are refused without expanding them: Python allocates a
    # few MB (the file text, the YAML nodes as written) where the unbounded loader went to 5 GB
    import tracemalloc

    text = next(t for lab, t, _ in STRUCTURE if lab == label)
    path = write_spec(tmp_path, text=text)
    tracemalloc.start()
    try:
        with alarm(20):
            code, out, err = run_cli("analyze", path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2, err
    assert peak < 64 * 2**20, peak       # 64 MiB: 30x the 2 MB input, 80x below the blow-up
