"""Every command's ``--help`` renders its text as written: no emoji from rich's ``:name:`` codes
(``--tf PARENT:CHILD: ...`` once rendered a child's face, issue 29)."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from cutlab.cli import app

runner = CliRunner()
# Emoji and pictographs (the ranges rich's emoji codes map into), and the variation selector.
EMOJI = re.compile("[\U0001f000-\U0001faff\u2600-\u27bf\ufe0f]")


def _commands() -> list[tuple[str, ...]]:
    out = [()]
    out += [(c.name or c.callback.__name__,) for c in app.registered_commands]
    for group in app.registered_groups:
        out.append((group.name,))
        out += [(group.name, c.name or c.callback.__name__) for c in group.typer_instance.registered_commands]
    return out


@pytest.mark.parametrize("words", _commands(), ids=lambda w: " ".join(w) or "cutlab")
def test_help_has_no_emoji(words):
    res = runner.invoke(app, [*words, "--help"], env={"COLUMNS": "100"})
    assert res.exit_code == 0, res.output
    found = EMOJI.findall(res.output)
    assert not found, f"cutlab {' '.join(words)} --help renders {found}"


def _click_commands():
    import typer

    def walk(c, path):
        yield path, c
        for name, sub in getattr(c, "commands", {}).items():
            yield from walk(sub, [*path, name])

    return list(walk(typer.main.get_command(app), ["cutlab"]))


def test_every_option_is_described():
    """issue 31 item 8: no option without a description in its --help."""
    missing = [(" ".join(path), p.opts) for path, c in _click_commands() for p in c.params
               if p.param_type_name == "option" and not getattr(p, "hidden", False)
               and not (p.help or "").strip()]
    assert not missing, missing


def test_every_group_lists_all_its_subcommands():
    """The top-level help's line for a group names every subcommand (`runs` once lacked `compare`)."""
    res = runner.invoke(app, ["--help"], env={"COLUMNS": "200"})
    for group in app.registered_groups:
        line = next(ln for ln in res.output.splitlines() if re.match(rf"\W*{group.name}\s{{2,}}", ln))
        for c in group.typer_instance.registered_commands:
            assert (c.name or c.callback.__name__) in line, (group.name, line)


def test_a_repeatable_option_says_it_repeats():
    res = runner.invoke(app, ["rig", "run", "--help"], env={"COLUMNS": "120"})
    assert re.search(r"--param\s+<str> \(repeatable\)", res.output) and "<str>..." not in res.output
