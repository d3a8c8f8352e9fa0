"""Console command ``cabledamp``: one subcommand per module in `cabledamp.commands`.

Bad input (`InputError`) ends with exit status 2 and one line on stderr; nothing else is
printed and no output file is left half-written.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from cabledamp import __version__
from cabledamp.core.errors import InputError

# (command, module in cabledamp.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("run", "run", "the main job: derive, check, design, generate, compile, test, report"),
    ("check-appendix", "check_appendix", "check every printed matrix entry and coefficient"),
    ("reproduce", "reproduce", "recompute every number the paper states"),
    ("params", "params", "print the parameter set in use as TOML"),
    ("modes", "modes", "eigenfrequencies and damping ratios of the three configurations"),
    ("identify", "identify", "cable and drive parameters from measured records (Sec. 2.1.2-3)"),
    ("identify-beam", "identify_beam", "beam parameters from a free-decay record (Sec. 2.1.1)"),
    ("diagnose", "diagnose", "find the effect the model lacks, add it, show the gap shrink"),
    ("generate", "generate", "CasADi C code, harnesses and C tests for plant and controller"),
    ("export-fmu", "export_fmu", "an FMI 2.0 FMU of the plant or of the closed loop"),
    ("simulate-experiment", "simulate_experiment", "records of the paper's experiments"),
    ("calibrate-geometry", "calibrate_geometry", "infer a cable geometry from eigenfrequencies"),
    ("robustness", "robustness", "margins and the uncertainty-box run of the embedded controller"),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand's options."""
    parser = argparse.ArgumentParser(
        prog="cabledamp",
        description="Model, check and code-generate active cable damping of slender "
        "machine-tool structures (Neusser et al. 2022).",
        epilog="Bad input exits with status 2 and one line; every computing command takes "
        "--json FILE.",
    )
    parser.add_argument("--version", action="version", version=f"cabledamp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        mod = importlib.import_module(f"cabledamp.commands.{module}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console command."""
    args = build_parser().parse_args(argv)
    try:
        code = int(args._run(args) or 0)
    except InputError as err:
        print(f"cabledamp {args.command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
