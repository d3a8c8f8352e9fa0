"""``cabledamp design``: pole placement for the embedded controller, shown and written.

The torque-mode state feedback of Sec. 3.2 / Sec. 4 placed at the poles ``--poles F1,F2,F3``
(Hz) with damping ratio ``--zeta`` (defaults: the design ``--base``, the experiment's
30/35/40 Hz at zeta = 0.5, or K_place2's 30/80/90 Hz at 0.8) at the preloaded operating point
of the parameter set, then as the embedded controller runs it: mapped to the sample time Ts
(poles z = exp(s Ts), eigenvectors matched to the continuous design) and the ``n_delay``
samples of I/O delay compensated by predicting the state (the delay's poles at z = 0).
Printed: the gains K (continuous, u = -K z) and K_d (discrete, on the plant states and the
commands on their way), the discrete closed-loop modes and the peak current demand per newton
of tip force (0.5-20 Hz).

The generated C (``cabledamp generate``) embeds the default LQG design unless the parameter
set holds the keys ``design_f1``, ``design_f2``, ``design_f3``, ``design_zeta``; ``--out P.toml``
writes the parameter set with these keys, so that ``cabledamp generate --params P.toml`` (and
``export-fmu``, ``robustness``) embed the design shown here.
"""

from __future__ import annotations

import argparse

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.control.pole_design import BASES, EmbeddedDesign, embedded_design
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        raise InputError("--poles", None, f"'{text}' is not F1,F2,F3 in Hz (e.g. 30,35,40)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    parser.add_argument(
        "--base", choices=BASES, default="experiment", help="the design whose poles are the start"
    )
    parser.add_argument(
        "--poles", metavar="F1,F2,F3", help="closed-loop pole frequencies in Hz (default: --base's)"
    )
    parser.add_argument("--zeta", type=float, help="their damping ratio (default: --base's)")
    add_path_option(
        parser,
        "--out",
        OUTPUT_FILE,
        metavar="P.toml",
        help="write the parameter set with this design (keys design_f1..3, design_zeta); "
        "'cabledamp generate --params P.toml' embeds it",
    )
    add_path_option(
        parser,
        "--figure",
        OUTPUT_FILE,
        metavar="STEM",
        help="write STEM.png/.svg: the default LQG design's damping against current noise "
        "(parameter key damping_margin_db moves its choice)",
    )
    add_json_option(parser)


def _noise(params: Params, des: EmbeddedDesign, figure: str | None) -> dict[str, object]:
    """Print the current noise at rest with the stand's sensors: this placement and the
    default LQG design (the quietest that meets the criteria); its trade-off figure."""
    from pathlib import Path

    from cabledamp.control import embedded as em
    from cabledamp.control.quiet_design import CRITERIA_HZ
    from cabledamp.reports.sensors import noise_line, tradeoff_figure

    placed = em.design_embedded_controller({**params, **des.parameter_keys})
    lqg = em.design_embedded_controller(params, design="lqg")
    red = lqg.info.reduction_db or []
    print("this placement: " + noise_line(placed.info))
    print(
        f"the default LQG design (damping_margin_db = {lqg.info.damping_margin_db:g}, "
        f"{' / '.join(f'{r:.1f}' for r in red)} dB at {' / '.join(CRITERIA_HZ)}): "
        + noise_line(lqg.info)
    )
    if figure:
        tradeoff_figure(lqg.info, Path(figure))
        print(f"wrote {figure}.png: damping against current noise of the LQG family")
    return {
        "current_noise": placed.info.current_noise,
        "lqg": {
            "weights": lqg.info.weights,
            "current_noise": lqg.info.current_noise,
            "reduction_db": red,
            "damping_margin_db": lqg.info.damping_margin_db,
        },
    }


def run(args: argparse.Namespace) -> int:
    """Place, discretize, print the gains and modes; --out writes the parameter set."""
    import numpy as np

    from cabledamp.core.fileio import write_atomic
    from cabledamp.derivation.parameters import to_toml, validate

    params = params_from(args)
    f_hz = _floats(args.poles) if args.poles else None
    des = embedded_design(params, f_hz, args.zeta, args.base)
    d = des.as_dict()
    print(f"torque-mode state feedback from '{d['base']}': poles {d['f_hz']} Hz, zeta {d['zeta']}")
    width = max(11, *(len(n) + 1 for n in des.gain_states))
    print(f"{'':<10} " + " ".join(f"{n:>{width}}" for n in des.gain_states))
    for name, K in (("K", d["K"]), ("K_d", d["K_d"])):
        for i, row in enumerate(K):
            print(f"{name + f' (i{i + 1})':<10} " + " ".join(f"{v:>{width}.4g}" for v in row))
    print(f"discrete closed loop at Ts = {des.Ts:g} s, {des.n_delay} sample(s) of I/O delay:")
    print(f"  {des.method}")
    for m in d["modes_discrete"]:
        print(f"  {m['f_hz']:8.3f} Hz  zeta {m['zeta']:.4f}")
    c = des.current_demand
    print(
        "peak current demand (0.5-20 Hz): "
        + ", ".join(
            f"i{k + 1} {a:.3g} A/N at {f:.3g} Hz"
            for k, (a, f) in enumerate(zip(c["peak_A_per_N"], c["f_peak_hz"], strict=True))
        )
        + f"; i_max reached at a tip force of {c['force_at_i_max_N']:.3g} N"
    )
    if np.any(np.abs(des.poles_z) >= 1.0):
        raise InputError("--poles", None, "the discrete closed loop is unstable at this Ts")
    d.update(_noise(params, des, args.figure))
    if args.out:
        chosen = validate({**params, **des.parameter_keys}, str(args.out))
        header = (
            f"cabledamp design: the embedded controller placed at {d['f_hz']} Hz, "
            f"zeta {d['zeta']} (keys design_f1..3, design_zeta)"
        )
        write_atomic(args.out, to_toml(chosen, header))
        print(f"wrote {args.out}: 'cabledamp generate --params {args.out}' embeds this design")
    write_json(args.json, d)
    return 0
