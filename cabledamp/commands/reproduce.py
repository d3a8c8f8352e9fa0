"""``cabledamp reproduce``: every number the paper states beside the reproduced value."""

from __future__ import annotations

import argparse

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.reports.claims import all_claims


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)


def format_table(rows: list[dict[str, object]]) -> str:
    """A plain-text table of claims."""
    head = f"{'where':<16} {'quantity':<38} {'paper':>14} {'reproduced':>16} {'unit':<7} status"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['where']!s:<16} {r['quantity']!s:<38} {r['paper']!s:>14} "
            f"{float(r['reproduced']):>16.6g} {r['unit']!s:<7} {r['status']}"  # type: ignore[arg-type]
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the table; --json writes {"claims": [...], "summary": {...}}."""
    params = params_from(args)
    rows = [c.as_dict() for c in all_claims(params)]
    print(format_table(rows))
    n_match = sum(r["status"] == "match" for r in rows)
    print(f"\n{n_match} of {len(rows)} stated numbers reproduced")
    write_json(args.json, {"claims": rows, "summary": {"match": n_match, "total": len(rows)}})
    return 0
