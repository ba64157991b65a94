"""docs/cli.md lists every command and option: its middle part is generated from the
argument parser by docs/gen_cli.py, and the committed page is what the parser says."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import pytest

from ptpin.cli import _build_parser

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def gen():
    spec = importlib.util.spec_from_file_location("gen_cli", ROOT / "docs" / "gen_cli.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sections(text: str) -> dict[str, str]:
    """The text under each ``## ptpin NAME`` heading, by NAME."""
    parts = text.split("\n## ptpin ")[1:]
    return {p.split("\n", 1)[0].strip(): p for p in parts}


def test_the_committed_page_is_what_the_parser_says(gen):
    current = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert gen.page(current) == current, "docs/cli.md is not current: run python docs/gen_cli.py"


def test_every_command_and_every_option_is_on_the_page():
    """Read from the parser independently of the generator: each subcommand has its
    section, and each of its option strings and positionals appears in it."""
    parser = _build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sections = _sections((ROOT / "docs" / "cli.md").read_text(encoding="utf-8"))
    assert {"sweep", "kernel", "track", "compare"} <= set(sub.choices)
    assert set(sections) == set(sub.choices)
    for name, command in sub.choices.items():
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            for flag in action.option_strings or [action.dest]:
                assert f"`{flag}" in sections[name], f"ptpin {name}: {flag} missing"
            if action.choices:
                for choice in action.choices:
                    assert f"`{choice}`" in sections[name], f"ptpin {name} {flag}: {choice}"


def test_the_hand_written_parts_are_kept_verbatim(gen):
    before = "# The command line\n\nprose *kept*\n\n"
    after = "\n\n## Exit status and metrics\n\nexit 3 | kept\n"
    stale = f"{before}{gen.BEGIN}\nold options\n{gen.END}{after}"
    new = gen.page(stale)
    assert new.startswith(before + gen.BEGIN) and new.endswith(gen.END + after)
    assert "old options" not in new and "## ptpin sweep" in new
    with pytest.raises(SystemExit, match="markers"):
        gen.page("# no markers\n")
