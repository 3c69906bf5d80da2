"""The README and the manual stay true to the product: every command line they show parses against
the command-line interface, every command has an example in the README, every spec they show
validates, every design status is explained, and the generated references cover the schema and the
CLI. (The README's Python example is run by ``tests/test_api.py``; ``make docs`` builds the manual
with warnings as errors.)"""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

import click
import pytest

from lvmg_design.cli.main import cli
from lvmg_design.spec import SpecError, input_rows, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = [README, *sorted(DOCS.glob("*.md"))]
sys.path.insert(0, str(DOCS / "_ext"))

# the design statuses of CONTRACT.md ("Exit codes and statuses")
STATUSES = ["solved", "feasible", "optimistic", "not-robust", "infeasible", "failed"]


def _blocks(path: Path, lang: str = "") -> list[str]:
    """Fenced code blocks of a Markdown page (``lang`` '' = blocks without a language)."""
    text = path.read_text(encoding="utf-8")
    return [m.group(2) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M) if m.group(1) == lang]


def _command_lines(path: Path) -> list[str]:
    """Every ``$ lvmg-design ...`` line of a page's shell blocks, continuation lines joined."""
    lines = []
    for block in _blocks(path):
        text = block.replace("\\\n", " ")
        for line in text.splitlines():
            line = line.strip()
            if line.startswith("$ lvmg-design "):
                line = line[2:].split(";")[0]                       # '...; echo $?'
                lines.append(re.sub(r"\s+#.*$", "", line))        # trailing shell comment
    return lines


def _commands() -> dict[str, click.Command]:
    with click.Context(cli) as ctx:
        return {name: cli.get_command(ctx, name) for name in cli.list_commands(ctx)}


def test_every_command_has_an_example_in_the_readme():
    shown = {shlex.split(line)[1] for line in _command_lines(README)}
    assert set(_commands()) <= shown, f"README shows no example of {sorted(set(_commands()) - shown)}"


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_every_command_line_shown_parses(path, monkeypatch):
    """Each example's command, options and option values are accepted by the CLI as it is (parsed,
    not run: click checks the option names, choices, types and that the spec files exist)."""
    monkeypatch.chdir(ROOT)
    commands = _commands()
    lines = _command_lines(path)
    if path == README:
        assert len(lines) >= len(commands)
    for line in lines:
        argv = shlex.split(line)[1:]
        assert argv[0] in commands, f"{path.name}: {line!r}: no command {argv[0]!r}"
        command = commands[argv[0]]
        try:
            command.make_context(argv[0], argv[1:])
        except click.UsageError as exc:                      # unknown option, bad choice, missing file
            pytest.fail(f"{path.name}: {line!r}: {exc.format_message()}")


def test_the_readme_spec_validates_and_names_what_it_shows():
    (text,) = [b for b in _blocks(README, "yaml") if "dgs:" in b]
    spec = parse_spec(text, "README.md")
    # the front-page spec is the published test microgrid with the design blocks filled in
    paper = load_spec(ROOT / "problems" / "paper_test_microgrid.yaml")
    assert [d.name for d in spec.dgs] == [d.name for d in paper.dgs]
    assert spec.constraints.min_damping_ratio == 0.1 and spec.design.min_Z.vary == ["DG1", "DG2"]
    assert set(spec.tolerances) == {"dgs.*.coupling.Z", "dgs.*.m"}


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_every_full_spec_shown_validates(path):
    for text in _blocks(path, "yaml"):
        if "name:" in text and "system:" in text and "dgs:" in text:
            try:
                parse_spec(text, path.name)
            except SpecError as exc:
                pytest.fail(f"{path.name}: a spec that does not validate: {exc.one_line()}")


def test_every_design_status_is_explained_in_the_readme():
    text = README.read_text(encoding="utf-8")
    rows = {m.group(1) for m in re.finditer(r"^\| `([a-z-]+)` \|", text, re.M)}
    statuses = set(STATUSES)
    try:                                        # the typed outcome, where the engine has one
        from lvmg_design.design.outcome import Status  # type: ignore[import-not-found]

        statuses |= {s.value for s in Status}
    except ImportError:
        pass
    assert statuses <= rows, f"README status table lacks {sorted(statuses - rows)}"


def test_the_readme_links_into_pages_that_exist():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [link for link in links if not re.match(r"\w+://", link)]
    assert any(link.startswith("docs/") for link in local)
    for link in local:
        assert (ROOT / link).exists(), f"README links to {link}, which does not exist"


def test_the_spec_reference_has_every_key_of_a_full_spec():
    """Independent walk: the Inputs-sheet rows of real specs (instances) against the schema walk."""
    from lvmg_reference import spec_rows

    keys = {row[0][1] for row in spec_rows()}
    for name in ("paper_detailed.yaml", "paper_tolerance_robust.yaml", "cigre_lv_residential.yaml", "paper_gfl.yaml"):
        spec = load_spec(ROOT / "problems" / name)
        lists = {"dgs": spec.dgs, "gfls": spec.gfls, "loads": spec.loads, "lines": spec.lines,
                 "scenarios": spec.scenarios}
        for row in input_rows(spec):
            path = row["field"]
            for key, items in lists.items():                  # dgs.DG1.m -> dgs[].m
                for item in items:
                    if path.startswith(f"{key}.{item.name}."):
                        path = f"{key}[]." + path[len(f"{key}.{item.name}."):]
            if path in lists:                                   # an empty list: lines = []
                path += "[]"
            if path == "tolerances" or path.startswith("tolerances."):
                path = "tolerances.<PATH>"
            assert path in keys, f"{name}: {row['field']} ({path}) is not in the spec reference"


def test_the_spec_reference_gives_units_defaults_and_choices():
    from lvmg_reference import spec_rows

    rows = {row[0][1]: row[1:] for row in spec_rows()}
    assert rows["system.nominal_voltage"][1:3] == ["V", "required"]
    models = set(rows["analysis.model"][0].split(" | "))
    assert {"simplified", "network-static", "network-dynamic", "detailed"} <= models
    assert rows["analysis.equilibrium"][2] == "auto" and rows["design.min_Z.common_scale"][2] == "false"
    assert rows["design.min_Z.bounds.Z"][1:3] == ["ohm", "[0.01, 10.0]"]
    assert rows["dgs[].coupling.L"][1] == "H"


def test_the_command_reference_has_every_command_and_option():
    from lvmg_reference import cli_help

    helps = dict(cli_help())
    for name, command in _commands().items():
        text = helps[f"lvmg-design {name}"]
        for param in command.params:
            for opt in param.opts:
                if opt.startswith("-"):
                    assert opt in text, f"{name}: {opt} missing from its reference"


def test_docstring_helpers():
    from lvmg_reference import end_field_lists, escape_bars

    assert escape_bars("the modulus |λ| of ``a|b``") == r"the modulus \|λ\| of ``a|b``"
    assert escape_bars("| a line block") == "| a line block"
    assert end_field_lists([":param x: one", "   more", "Prose."]) == [":param x: one", "   more", "", "Prose."]
    assert end_field_lists([":class:`A` is", "prose"]) == [":class:`A` is", "prose"]


def test_the_feature_toctree_lists_the_pages_that_exist_and_skips_the_others(tmp_path):
    """A tiny Sphinx project with warnings as errors: one feature page present, one absent."""
    sphinx_main = pytest.importorskip("sphinx.cmd.build").main
    pytest.importorskip("myst_parser")
    src = tmp_path / "src"
    src.mkdir()
    (src / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {str(DOCS / '_ext')!r})\n"
        "extensions = ['myst_parser', 'lvmg_reference']\n", encoding="utf-8")
    (src / "index.md").write_text(
        "# Index\n\n```{feature-toctree}\n:caption: Features\n\nengine\nscreen\n```\n", encoding="utf-8")
    (src / "engine.md").write_text("# Engine\n\nA feature page.\n", encoding="utf-8")
    out = tmp_path / "out"
    code = sphinx_main(["-W", "-q", "-b", "html", str(src), str(out)])
    assert code == 0                                     # no warning for the absent 'screen'
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="engine.html"' in index and "screen" not in index.split("Features", 1)[1].split("</div>")[0]
