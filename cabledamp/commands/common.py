"""Options and output helpers shared by the commands.

Every file or folder a user names on the command line is declared here (`add_path_option`,
`declare_paths`) and checked by `check_paths` before the command does any work: an input must
be a readable file, an output must be creatable.  A bad path is refused with one line (exit 2)
and nothing is written.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_json
from cabledamp.core.params import Params

__all__ = [
    "add_json_option",
    "add_params_option",
    "add_path_option",
    "check_paths",
    "declare_paths",
    "params_from",
    "parse_set",
    "spinner",
    "warn",
    "write_json",
    "INPUT_FILE",
    "OUTPUT_DIR",
    "OUTPUT_FILE",
]

# the kinds of path an option can hold
INPUT_FILE, OUTPUT_FILE, OUTPUT_DIR = "input file", "output file", "output folder"
_PATHS_DEFAULT = "_paths"


def declare_paths(
    parser: argparse.ArgumentParser,
    inputs: Iterable[str] = (),
    files: Iterable[str] = (),
    dirs: Iterable[str] = (),
) -> None:
    """Record which destinations of ``parser`` hold input files, output files, output folders."""
    paths: dict[str, str] = dict(parser.get_default(_PATHS_DEFAULT) or {})
    paths.update({d: INPUT_FILE for d in inputs})
    paths.update({d: OUTPUT_FILE for d in files})
    paths.update({d: OUTPUT_DIR for d in dirs})
    parser.set_defaults(**{_PATHS_DEFAULT: paths})


def add_path_option(
    parser: argparse.ArgumentParser, flag: str, kind: str, **kwargs: Any
) -> argparse.Action:
    """``parser.add_argument(flag, **kwargs)`` with the path checked before the command runs."""
    action = parser.add_argument(flag, **kwargs)
    declare_paths(
        parser,
        inputs=[action.dest] if kind == INPUT_FILE else [],
        files=[action.dest] if kind == OUTPUT_FILE else [],
        dirs=[action.dest] if kind == OUTPUT_DIR else [],
    )
    return action


def add_params_option(parser: argparse.ArgumentParser) -> None:
    """--params P (a parameter file, default: the bundled paper values) and --set KEY=VALUE."""
    add_path_option(
        parser,
        "--params",
        INPUT_FILE,
        metavar="P",
        help="parameter file (TOML; start from the output of 'cabledamp params'); "
        "default: the bundled paper values",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="set",
        help="override one key of the parameter set, e.g. --set k_L=3e4 (repeatable)",
    )


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """--json FILE: write the command's result there."""
    add_path_option(
        parser, "--json", OUTPUT_FILE, metavar="FILE", help="write the result as JSON to FILE"
    )


def parse_set(items: Iterable[str]) -> dict[str, Any]:
    """``["k_L=3e4", "cable_slack=true"]`` as a table of TOML values (raises InputError)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key) or not text:
            raise InputError("--set", None, f"'{item}' is not KEY=VALUE (e.g. --set k_L=3e4)")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            raise InputError("--set", key, f"'{text}' is not a number or true/false")
    return out


def params_from(args: argparse.Namespace) -> Params:
    """The parameter set named by --params (or the bundled defaults), with --set applied."""
    from cabledamp.derivation.parameters import load_params  # sympy: only when a command runs

    overrides = parse_set(getattr(args, "set", None) or [])
    return load_params(getattr(args, "params", None), overrides, overrides_from="--set")


def _values(value: object) -> list[str]:
    if value is None:
        return []
    if isinstance(value, list | tuple):
        return [str(v) for v in value]
    return [str(value)]


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_folder(folder: Path, option: str, shown: str) -> None:
    """Raise unless a file can be created in the existing folder ``folder``."""
    if not folder.is_dir():
        raise InputError(
            f"{option} {shown}", None, f"'{folder}' is a file, not a folder; choose another place"
        )
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".cabledamp-probe-")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{option} {shown}", None, f"cannot write into '{folder}' ({reason})")
    os.close(fd)
    os.unlink(probe)


def check_path(text: str, kind: str, option: str) -> None:
    """Refuse a path that cannot serve as ``kind`` (raises InputError; writes nothing)."""
    where = f"{option} {text}"
    if not text or "\0" in text:
        raise InputError(where, None, "empty or invalid path; name a file")
    path = Path(text)
    if kind == INPUT_FILE:
        if not path.exists():
            raise InputError(where, None, "no such file; check the path")
        if path.is_dir():
            raise InputError(where, None, "is a folder; name a file")
        if not os.access(path, os.R_OK):
            raise InputError(where, None, "cannot read the file (permission denied)")
        return
    if kind == OUTPUT_DIR:
        if path.exists() and not path.is_dir():
            raise InputError(where, None, "is a file; name a folder (new or existing)")
        _writable_folder(_nearest_existing(path), option, text)
        return
    if path.is_dir():
        raise InputError(where, None, "is a folder; name a file")
    _writable_folder(_nearest_existing(path.parent), option, text)


def check_paths(args: argparse.Namespace) -> None:
    """Check every path option a command declared (before any work; raises InputError)."""
    for dest, kind in (getattr(args, _PATHS_DEFAULT, None) or {}).items():
        option = "--" + dest.replace("_", "-")
        for text in _values(getattr(args, dest, None)):
            check_path(text, kind, option)


def warn(args: argparse.Namespace, text: str) -> None:
    """A doubtful request or result: one line on stderr; the command goes on (exit 0)."""
    print(
        f"cabledamp {getattr(args, 'command', None) or 'cabledamp'}: warning: {text}",
        file=sys.stderr,
    )


def spinner(command: str) -> tuple[Callable[[str], None], Callable[[], None]]:
    """A progress callback and its stop: a spinner with the current step on stderr when it is
    a terminal, and one line per message that starts with "result: "; silent otherwise."""
    if not sys.stderr.isatty():
        return (lambda _msg: None), (lambda: None)
    from rich.console import Console

    console = Console(stderr=True, highlight=False)
    status = console.status(f"{command}: starting")
    status.start()
    t0 = time.perf_counter()

    def update(msg: str) -> None:
        stamp = f"{command} [{time.perf_counter() - t0:5.1f} s]"
        if msg.startswith("result: "):
            console.print(f"{stamp} {msg[len('result: ') :]}", markup=False)
        else:
            status.update(f"{stamp}: {msg}")

    return update, status.stop
