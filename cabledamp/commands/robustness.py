"""``cabledamp robustness``: margins and the uncertainty-box run of the embedded controller.

Exit status 0 when the run completes, whether or not every case meets the criteria (the
report names the cases that miss one and why; ``--json`` has ``passed`` per amplitude);
2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.core.errors import InputError

if TYPE_CHECKING:
    from cabledamp.control.robustness import Box


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)
    parser.add_argument("--box", metavar="B.toml", help="uncertainty box {name = [lo, hi]}")
    parser.add_argument(
        "--from-identify",
        metavar="ID.json",
        help="k_L, I_i, k_ti ranges: +-3 standard errors of `cabledamp identify --json`",
    )
    parser.add_argument("--draws", type=int, default=0, help="random draws besides the corners")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws")
    parser.add_argument(
        "--amplitudes",
        metavar="A1,A2",
        default=None,
        help="tip-force amplitudes of the sine checks in N, each checked on its own "
        "(default: 2,0.5; the first is the one of the `passed` count)",
    )


def _amplitudes(text: str | None) -> tuple[float, ...]:
    from cabledamp.control import robustness as rb

    if text is None:
        return rb.SINE_AMPLITUDES
    try:
        amps = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError("--amplitudes", None, "give numbers in N separated by commas, e.g. 2,0.5")
    if not amps or not all(math.isfinite(a) and a > 0 for a in amps):
        raise InputError("--amplitudes", None, "every amplitude must be a positive number of N")
    return amps


def _box(path: str | None) -> Box:
    from cabledamp.control import robustness as rb

    if path is None:
        return rb.Box()
    try:
        table = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror}); check the path")
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, None, f"not valid TOML ({exc}); fix the syntax")
    return rb.box_from_table(table, path)


def run(args: argparse.Namespace) -> int:
    """Print the margins and the table; --json writes everything; 0 also when cases fail."""
    from rich.console import Console
    from rich.progress import Progress

    from cabledamp.control import embedded as em
    from cabledamp.control import robustness as rb
    from cabledamp.reports.robustness import markdown

    if args.draws < 0:
        raise InputError("--draws", None, "must be >= 0")
    amplitudes = _amplitudes(args.amplitudes)
    params = params_from(args)
    box = _box(args.box)
    if args.from_identify:
        try:
            ident = json.loads(Path(args.from_identify).read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(args.from_identify, None, f"cannot read the file ({exc.strerror})")
        except json.JSONDecodeError as exc:
            raise InputError(args.from_identify, None, f"not valid JSON ({exc})")
        box = rb.box_from_identification(ident, box, source=args.from_identify)
    ctrl = em.design_embedded_controller(params)
    console = Console(stderr=True)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("box cases", total=len(rb.corners(box)) + args.draws)

        def step(done: int, total: int, name: str) -> None:
            bar.update(task, completed=done, description=name[:40])

        result = rb.run_box(ctrl, params, box, args.draws, args.seed, step, amplitudes)
    from cabledamp.control.sensor_study import rest_noise

    rest = rest_noise(params, ctrl)
    print(markdown(result, ctrl, None, rest))
    summary = {
        **result.summary(),
        "current_noise": {
            **(ctrl.info.current_noise or {}),
            "measured_std_a": list(rest.std_a),
            "measured_max_step_a": rest.max_step_a,
            "measured_false_faults": rest.faults,
        },
    }
    write_json(args.json, json.loads(json.dumps(summary, default=float)))
    return 0
