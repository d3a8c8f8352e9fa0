"""``cabledamp params``: every key of the parameter set in use as commented TOML.

The paper's 19 base keys, the embedded controller's settings (Ts, i_max, F_pre, F_min; their
defaults when the set has none) and, commented out, the keys of the named effects that are off.
The output is a complete parameter file: ``cabledamp params > my_stand.toml`` is the place to
start from.
"""

from __future__ import annotations

import argparse

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.core.params import CONTROLLER_DEFAULTS
from cabledamp.derivation.parameters import documented_toml


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Print the set as TOML; --json writes {"parameters": {...}}."""
    params = params_from(args)
    source = args.params or "the bundled defaults (the paper's identified values)"
    print(documented_toml(params, header=f"cabledamp parameter set from {source}"), end="")
    write_json(args.json, {"parameters": {**CONTROLLER_DEFAULTS, **params}})
    return 0
