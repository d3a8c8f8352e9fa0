"""Console command ``cabledamp``: one subcommand per module in `cabledamp.commands`.

Bad input (`InputError`, an unusable path, a file that is not text) ends with exit status 2 and
one line on stderr; nothing else is printed and no output file is left half-written.  Any other
failure is a fault of the tool: one line and exit status 1 (``CABLEDAMP_TRACEBACK=1`` shows the
traceback).  Only the
module of the command being run is imported, so ``cabledamp --help`` answers at once.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from collections.abc import Sequence
from typing import Any

from cabledamp import __version__
from cabledamp.core.errors import InputError

# (command, module in cabledamp.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("run", "run", "the main job: derive, check, design, generate, compile, test, report"),
    ("check-appendix", "check_appendix", "check every printed matrix entry and coefficient"),
    ("reproduce", "reproduce", "recompute every number the paper states"),
    ("params", "params", "print every key of the parameter set in use as commented TOML"),
    ("modes", "modes", "eigenfrequencies and damping ratios of the three configurations"),
    ("identify", "identify", "cable and drive parameters from measured records (Sec. 2.1.2-3)"),
    ("identify-beam", "identify_beam", "beam parameters from a free-decay record (Sec. 2.1.1)"),
    ("diagnose", "diagnose", "find the effect the model lacks, add it, show the gap shrink"),
    ("generate", "generate", "CasADi C code, harnesses and C tests for plant and controller"),
    ("export-fmu", "export_fmu", "an FMI 2.0 FMU of the plant or of the closed loop"),
    ("export-linear", "export_linear", "the linear models (A, B, C, D) as JSON, .mat or .npz"),
    ("design", "design", "embedded pole placement; --out writes a parameter file that embeds it"),
    ("simulate-experiment", "simulate_experiment", "records of the paper's experiments"),
    ("calibrate-geometry", "calibrate_geometry", "infer a cable geometry from eigenfrequencies"),
    ("robustness", "robustness", "margins and the uncertainty-box run of the embedded controller"),
    ("commission", "commission", "a new stand from its records to a checked controller folder"),
)

# a negative number, exponents included (argparse alone takes "-70e9" for an option)
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help texts that show each option's default (where it has one)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return text + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """A parser that takes "-70e9" for a value; its subparsers are of this class too.

    argparse has no public setting for what counts as a negative number: the pattern is the
    (typed) attribute its ``__init__`` sets, replaced here once for every parser.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER


def _command_in(argv: Sequence[str]) -> str | None:
    names = {name for name, _, _ in COMMANDS}
    return next((a for a in argv if a in names), None)


def build_parser(only: str | None = None, all_commands: bool = False) -> argparse.ArgumentParser:
    """The argument parser; subcommand options are added for ``only`` (or every command)."""
    parser = _Parser(
        prog="cabledamp",
        description="Model, check and code-generate active cable damping of slender "
        "machine-tool structures (Neusser et al. 2022).",
        epilog="Bad input exits with status 2 and one line; every computing command takes "
        "--json FILE. 'cabledamp COMMAND --help' lists a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"cabledamp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if all_commands or name == only:
            mod = importlib.import_module(f"cabledamp.commands.{module}")
            if mod.__doc__:
                p.description = mod.__doc__.strip()
                p.formatter_class = _RawDescription
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


class _RawDescription(argparse.RawDescriptionHelpFormatter, _Formatter):
    """A command's module docstring as its description, verbatim; defaults shown."""


def _message(command: str, err: InputError) -> str:
    text = str(err)
    prefix = f"{command}: "
    while text.startswith(prefix):  # a stage that names the command itself
        text = text[len(prefix) :]
    return f"cabledamp {command}: {text}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(only=_command_in(argv)).parse_args(argv)
    try:
        from cabledamp.commands.common import check_paths

        check_paths(args)
        code = int(args._run(args) or 0)
    except InputError as err:
        print(_message(args.command, err), file=sys.stderr)
        return 2
    except UnicodeDecodeError as err:
        print(
            f"cabledamp {args.command}: a file is not UTF-8 text ({err.reason} at byte "
            f"{err.start}); save it as UTF-8",
            file=sys.stderr,
        )
        return 2
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        print(
            f"cabledamp {args.command}: {where}{err.strerror or err}; check the path",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as err:  # a fault of the tool, not of the input: one line, exit 1
        if os.environ.get("CABLEDAMP_TRACEBACK"):
            raise
        print(
            f"cabledamp {args.command}: internal error ({type(err).__name__}: {err}); "
            "rerun with CABLEDAMP_TRACEBACK=1 for the traceback and report it",
            file=sys.stderr,
        )
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
