"""Options and output helpers shared by the commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from cabledamp.params import Params, load_params, write_atomic


def add_params_option(parser: argparse.ArgumentParser) -> None:
    """--params P: a parameter file (default: the bundled paper values)."""
    parser.add_argument("--params", metavar="P", help="parameter file (TOML); default: bundled")


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """--json FILE: write the command's result there."""
    parser.add_argument("--json", metavar="FILE", help="write the result as JSON to FILE")


def params_from(args: argparse.Namespace) -> Params:
    """The parameter set named by --params (or the bundled defaults)."""
    return load_params(getattr(args, "params", None))


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.floating | np.integer):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: str | Path | None, result: dict[str, Any]) -> None:
    """Write a result dict as JSON (atomically) when a path is given."""
    if path:
        write_atomic(path, json.dumps(_plain(result), indent=2, sort_keys=False) + "\n")
