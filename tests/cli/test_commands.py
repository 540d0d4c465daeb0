"""The command line: every subcommand has complete help, and info/validate work end to end."""

import argparse
import json
import subprocess
import sys

import pytest

from grag_jax.cli import build_parser, main
from grag_jax.formats import write_example_sequence


def _subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


def _check_help(name, parser):
    assert parser.description, name
    assert "usage:" in parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                _check_help(f"{name} {sub_name}", sub)
        elif action.dest != "help":
            assert action.help, f"{name}: --{action.dest} has no help"


def test_every_subcommand_has_help_and_description():
    for name, sub in _subcommands().items():
        _check_help(name, sub)


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_info_json(tmp_path, capsys):
    root = write_example_sequence(tmp_path / "s", num_frames=9)
    assert main(["info", str(root), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["num_frames"] == 9 and info["windows"] == 2 and info["object_gaussians"] == 256
    assert main(["info", str(tmp_path / "missing")]) == 2


@pytest.mark.parametrize("args", [["--help"], ["validate", "--help"]])
def test_python_dash_m(args):
    out = subprocess.run([sys.executable, "-m", "grag_jax", *args], capture_output=True, text=True)
    assert out.returncode == 0 and "usage: grag-jax" in out.stdout
