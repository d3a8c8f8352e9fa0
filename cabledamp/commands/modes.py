"""``cabledamp modes``: eigenfrequencies and damping ratios of the three configurations."""

from __future__ import annotations

import argparse

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.derivation.modes import modal_table

TITLES = {
    "beam": "beam alone, Eq. (28)",
    "position_mode": "cables, drives in position mode, Eq. (31)",
    "torque_mode": "cables, drives in torque mode, Eq. (35)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)


def format_table(table: dict) -> str:
    """Plain-text modal table."""
    lines = [f"{'configuration':<44} {'f [Hz]':>10} {'zeta':>10}", "-" * 66]
    for key, title in TITLES.items():
        for i, m in enumerate(table[key]):
            lines.append(f"{title if i == 0 else '':<44} {m['f_hz']:>10.4f} {m['zeta']:>10.4g}")
        for lam in table["real_poles"][key]:
            lines.append(f"{'':<44} {'real pole':>10} {lam:>10.4g} 1/s")
    lines.append(f"({table['convention']})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the table; --json writes {"beam", "position_mode", "torque_mode", ...}."""
    table = modal_table(params_from(args))
    print(format_table(table))
    write_json(args.json, table)
    return 0
