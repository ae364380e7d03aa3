"""The command line's surface: every command is documented in the module docstring and has --help."""

from __future__ import annotations

import argparse

import pytest

from vista_mani import cli


def _commands() -> list[tuple[str, ...]]:
    """Every leaf command of the parser, e.g. ("eval",), ("datasets", "stats"), ("train", "paf")."""
    out: list[tuple[str, ...]] = []

    def walk(parser: argparse.ArgumentParser, prefix: tuple[str, ...]) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            out.append(prefix)
            return
        for name, child in subs[0].choices.items():
            walk(child, (*prefix, name))

    walk(cli.build_parser(), ())
    return out


def test_there_are_twenty_five_commands():
    assert len(_commands()) == 25, _commands()


@pytest.mark.parametrize("command", _commands(), ids=" ".join)
def test_every_command_is_in_the_docstring(command):
    assert f"vista-mani {' '.join(command)}" in cli.__doc__ or " ".join(command) in cli.__doc__


@pytest.mark.parametrize("command", _commands(), ids=" ".join)
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([*command, "--help"])
    assert exc.value.code == 0
    assert "usage: vista-mani" in capsys.readouterr().out
