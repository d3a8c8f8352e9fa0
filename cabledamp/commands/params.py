"""``cabledamp params``: print the parameter set in use as TOML (a user's starting point)."""

from __future__ import annotations

import argparse

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.core.params import to_toml


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Print the set as TOML; --json writes {"parameters": {...}}."""
    params = params_from(args)
    source = args.params or "the bundled defaults (the paper's identified values)"
    print(to_toml(params, header=f"cabledamp parameter set from {source}"), end="")
    write_json(args.json, {"parameters": params})
    return 0
