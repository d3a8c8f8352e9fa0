"""``cabledamp reproduce``: every number the paper states beside the reproduced value."""

from __future__ import annotations

import argparse

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.reports.claims import Claim, all_claims


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)


def format_table(claims: list[Claim]) -> str:
    """A plain-text table of claims."""
    head = f"{'where':<16} {'quantity':<38} {'paper':>14} {'reproduced':>16} {'unit':<7} status"
    lines = [head, "-" * len(head)]
    for c in claims:
        lines.append(
            f"{c.where!s:<16} {c.quantity!s:<38} {c.paper!s:>14} "
            f"{float(c.reproduced):>16.6g} {c.unit!s:<7} {c.status}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the table; --json writes {"claims": [...], "summary": {...}}."""
    params = params_from(args)
    claims = all_claims(params)
    rows = [c.as_dict() for c in claims]
    print(format_table(claims))
    n_match = sum(r["status"] == "match" for r in rows)
    print(f"\n{n_match} of {len(rows)} stated numbers reproduced")
    write_json(args.json, {"claims": rows, "summary": {"match": n_match, "total": len(rows)}})
    return 0
