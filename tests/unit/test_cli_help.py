"""Every option of every command says, in its ``--help``, what it does and its default.

The help is rendered the way a user sees it (Typer's rich help, a wide terminal), because the
rendering is what lost the defaults once: rich reads ``[default: ...]`` written into a help
string as a markup tag and drops it, leaving "Workers ." on the screen. So each parameter's own
help string must appear in the rendered page word for word, and be followed by, or contain, a
default or "required".
"""

from __future__ import annotations

import re
from typing import Any

import pytest
import typer
from typer.core import TyperGroup, TyperOption
from typer.testing import CliRunner

from sensectl.cli import app

#: Wide enough that no help line wraps inside a word.
WIDTH = 200
ROOT = typer.main.get_command(app)
assert isinstance(ROOT, TyperGroup)
#: Typer's commands (Typer vendors its own click: its classes, not click's).
COMMANDS: dict[str, Any] = {"sensectl": ROOT, **ROOT.commands}
#: A space before a full stop (a sentence whose end was cut out), not an ellipsis.
CUT_SENTENCE = re.compile(r"\s\.(?!\.)")
#: What says a parameter's default: in its own words, or what Typer appends.
SAYS_DEFAULT = re.compile(r"default|required", re.IGNORECASE)
#: The frameworks' own options (their help is Typer's).
FRAMEWORK_OPTIONS = ("help",)


def _flat(text: str) -> str:
    """The rendered page as one line: box drawing removed, whitespace collapsed (a help string
    that wraps is then contiguous again)."""
    return " ".join(re.sub(r"[\u2500-\u257f]", " ", text).split())


def _render(name: str) -> str:
    args = ["--help"] if name == "sensectl" else [name, "--help"]
    result = CliRunner().invoke(app, args, env={"COLUMNS": str(WIDTH)}, terminal_width=WIDTH)
    assert result.exit_code == 0, result.output
    return _flat(result.stdout)


def _parameters(command: Any) -> list[Any]:
    return [p for p in command.params if p.name not in FRAMEWORK_OPTIONS]


def _label(param: Any) -> str:
    return "/".join(param.opts) if isinstance(param, TyperOption) else str(param.name)


@pytest.mark.parametrize("name", COMMANDS)
def test_no_sentence_lost_its_end(name: str) -> None:
    page = _render(name)
    assert not CUT_SENTENCE.search(page), CUT_SENTENCE.findall(page)


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_says_what_it_does_and_its_default(name: str) -> None:
    page = _render(name)
    params = _parameters(COMMANDS[name])
    assert params or name == "schema"  # (schema takes none)
    for param in params:
        help_text = _flat(getattr(param, "help", None) or "")
        assert help_text, f"{name} {_label(param)}: no help"
        at = page.find(help_text)
        assert at >= 0, f"{name} {_label(param)}: its help is not shown as written: {help_text!r}"
        shown = page[at:at + len(help_text) + len(" [default: ...]") + 40]
        following = page[at + len(help_text):].lstrip()
        assert SAYS_DEFAULT.search(help_text) or following.startswith(
            ("[default:", "[required]")
        ), f"{name} {_label(param)}: no default and not required: {shown!r}"


def test_the_check_catches_a_default_swallowed_as_markup() -> None:
    """The rendering really drops ``[default: ...]`` written into a help string, and the check
    above sees it."""
    probe = typer.Typer(add_completion=False)

    @probe.command()
    def main(jobs: int = typer.Option(1, help="Workers [default: the number of CPUs].",
                                      show_default=False)) -> None:
        """A probe."""

    result = CliRunner().invoke(probe, ["--help"], env={"COLUMNS": str(WIDTH)},
                                terminal_width=WIDTH)
    page = _flat(result.stdout)
    assert CUT_SENTENCE.search(page)
    assert page.find("Workers [default: the number of CPUs].") < 0
