"""The ``armnet`` command line: every subcommand's module exists and builds its parser."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys

import pytest

from armnet.cli import COMMANDS


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_has_its_module(name):
    module = importlib.import_module(COMMANDS[name][0])
    parser = argparse.ArgumentParser(prog=f"armnet {name}")
    module.add_arguments(parser)
    assert callable(module.run)


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "armnet", "--help"], capture_output=True, text=True, check=True)
    for name in COMMANDS:
        assert name in out.stdout
