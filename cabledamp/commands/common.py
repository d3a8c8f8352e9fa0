"""Options and output helpers shared by the commands."""

from __future__ import annotations

import argparse

from cabledamp.core.fileio import write_json
from cabledamp.core.params import Params
from cabledamp.derivation.parameters import load_params

__all__ = ["add_json_option", "add_params_option", "params_from", "write_json"]


def add_params_option(parser: argparse.ArgumentParser) -> None:
    """--params P: a parameter file (default: the bundled paper values)."""
    parser.add_argument("--params", metavar="P", help="parameter file (TOML); default: bundled")


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """--json FILE: write the command's result there."""
    parser.add_argument("--json", metavar="FILE", help="write the result as JSON to FILE")


def params_from(args: argparse.Namespace) -> Params:
    """The parameter set named by --params (or the bundled defaults)."""
    return load_params(getattr(args, "params", None))
