"""The CLI's front: ``navsvc --version``, and every subcommand's help shows named options (no bare ``args``)."""

from __future__ import annotations

import argparse
import re

import pytest

from navsvc.cli import build_parser, main, package_version


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"navsvc {package_version()}" and re.fullmatch(r"navsvc \d+\.\d+\.\d+\S*", out), out


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, (*path, name))


PARSERS = dict(_parsers(build_parser()[0]))


@pytest.mark.parametrize("path", sorted(PARSERS), ids=lambda p: " ".join(p) or "navsvc")
def test_every_positional_is_explained(path):
    """A positional has its own help, or is a choice of subcommands each with a help line."""
    for action in PARSERS[path]._actions:
        if action.option_strings:
            continue
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            assert set(helps) == set(action.choices) and all(helps.values()), (path, helps)
        else:
            assert action.help and action.nargs != argparse.REMAINDER, (path, action.dest)


@pytest.mark.parametrize("argv", [["model"], ["model", "export"], ["train"], ["replay"]])
def test_help_parses(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: navsvc {' '.join(argv)}") and " args" not in out


def test_model_actions_are_listed(capsys):
    with pytest.raises(SystemExit):
        main(["model", "--help"])
    out = capsys.readouterr().out
    assert all(a in out for a in ("info", "table", "export"))
