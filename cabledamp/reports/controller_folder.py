"""The controller of a generated folder (``--controller DIR``): its parameter set and design.

A folder written by ``cabledamp generate`` holds its parameter set (parameters.toml) and a
MANIFEST; its controller.c is the translation of `design_embedded_controller` on that set, so
the design is rebuilt from it.  Where the MANIFEST says other inputs made the folder (another
cabledamp version, edited files) the rebuilt controller may differ from the C that ran: that is
said, and the command goes on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params


@dataclass(frozen=True)
class ControllerFolder:
    """A generated folder's parameter set, its embedded controller, and what to know."""

    path: Path
    params: Params
    ctrl: EmbeddedController
    precision: str
    notes: tuple[str, ...]


def load_controller_folder(path: str | Path) -> ControllerFolder:
    """Read a generated folder; refuse one that is not (InputError, exit 2)."""
    from cabledamp.codegen.manifest import (
        MANIFEST,
        PARAMETERS,
        check_folder,
        folder_precision,
        folder_prefix,
    )
    from cabledamp.codegen.sources import Options
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.derivation.parameters import load_params

    folder = Path(path)
    what = "give the folder whose controller ran, as 'cabledamp generate' wrote it (generated/)"
    if not folder.is_dir():
        raise InputError(str(folder), None, f"is not a folder; {what}")
    for name in (PARAMETERS, MANIFEST):
        if not (folder / name).is_file():
            raise InputError(str(folder), name, f"missing: not a generated folder; {what}")
    params = load_params(folder / PARAMETERS)
    precision = folder_precision(folder) or "double"
    notes = []
    prefix = folder_prefix(folder) or Options.prefix
    result = check_folder(folder, Options(precision=precision, prefix=prefix))
    if result.differing:
        notes.append(
            f"{folder} is not what this cabledamp generates from its parameters.toml "
            f"({', '.join(result.inputs_differ or result.differing)}); its controller is "
            "rebuilt from that parameter set and may differ from the C that ran"
        )
    if precision == "single":
        notes.append(
            "the folder's controller computes in float; it is simulated in double (the two "
            "differ by less than 1e-3 A, docs/embedded.md)"
        )
    ctrl = design_embedded_controller(params)
    return ControllerFolder(folder, params, ctrl, precision, tuple(notes))
