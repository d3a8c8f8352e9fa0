"""``cabledamp check-appendix``: every printed coefficient and matrix entry vs the derivation."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.fileio import write_atomic
from cabledamp.derivation.appendix_check import CheckResult, check
from cabledamp.reports.appendix import appendix_markdown as markdown
from cabledamp.reports.appendix import format_number as _fmt


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)
    add_path_option(
        parser,
        "--report",
        OUTPUT_FILE,
        metavar="FILE.md",
        help="write a Markdown report to FILE.md",
    )
    parser.add_argument("--all", action="store_true", help="list matching items too")


def _short(expr: object, width: int = 60) -> str:
    text = str(expr)
    return text if len(text) <= width else text[: width - 16] + " ... (--report)"


def print_table(result: CheckResult, show_all: bool = False) -> None:
    """A readable terminal table of the verdicts."""
    console = Console(width=160)
    table = Table(title="check-appendix: printed vs derived", show_lines=False)
    for col in ("item", "where", "status", "printed", "derived", "difference", "rel.err"):
        table.add_column(col, overflow="fold")
    for v in result.coefficients + result.matrices + result.equations:
        if v.match and not show_all:
            continue
        table.add_row(
            v.item,
            v.where,
            "[green]match[/]" if v.match else "[red]mismatch[/]",
            _short(v.printed),
            _short(v.derived),
            "" if v.match else _short(v.difference),
            "" if v.match else _fmt(v.relative_error),
        )
    console.print(table)
    d = result.as_dict()
    coef = d["coefficients"]
    console.print(
        "coefficients: "
        + " ".join(f"{k}={'ok' if c['status'] == 'match' else 'MISMATCH'}" for k, c in coef.items())
    )
    ident = d["identification"]
    console.print(
        f"identification: (16) rank {ident['eq16']['rank_printed']} (derived "
        f"{ident['eq16']['rank_derived']}); (21) rank {ident['eq21']['rank_printed']} (derived "
        f"{ident['eq21']['rank_derived']})"
    )
    console.print(f"sign convention: {d['linearization']['finding']}")
    s = d["summary"]
    console.print(f"{s['items']} items: {s['match']} match, {s['mismatch']} mismatch")


def run(args: argparse.Namespace) -> int:
    """Run the check; print the table; --json and --report write files."""
    params = params_from(args)
    result = check(params)
    print_table(result, args.all)
    write_json(args.json, result.as_dict())
    if args.report:
        write_atomic(args.report, markdown(result, args.all))
    return 0
