"""``cabledamp design``: the embedded controller's state feedback for chosen poles.

The torque-mode state feedback of Sec. 3.2 / Sec. 4 placed at the poles ``--poles F1,F2,F3``
(Hz) with damping ratio ``--zeta`` (defaults: the design ``--base``, the experiment's
30/35/40 Hz at zeta = 0.5, or K_place2's 30/80/90 Hz at 0.8), at the preloaded operating point
of the parameter set; then, as for the embedded controller, mapped to the sample time Ts
(poles z = exp(s Ts), eigenvectors matched to the continuous design).  Printed: the placed
poles, the gains K (continuous, u = -K z) and K_d (discrete), the discrete closed-loop modes and
the peak current demand per newton of tip force (0.5-20 Hz).  The generated C
(``cabledamp generate``) embeds the experiment's design; this command shows what other poles
give before a design is chosen.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

from cabledamp.commands.common import add_json_option, add_params_option, params_from, write_json
from cabledamp.core.errors import InputError

BASES: tuple[str, ...] = ("experiment", "K_place2")


@dataclass(frozen=True)
class EmbeddedDesign:
    """A torque-mode design and its discrete counterpart at Ts."""

    continuous: Any  # cabledamp.control.design.Design
    K_d: Any  # discrete gain (2 x 6), du = -K_d dz
    poles_z: Any  # discrete closed-loop poles
    Ts: float
    method: str
    current_demand: dict[str, Any]  # `cabledamp.control.frequency.cost` (0.5-20 Hz)

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON."""
        import numpy as np

        from cabledamp.control import design as cd

        c = self.continuous
        s = np.log(np.asarray(self.poles_z, complex)) / self.Ts
        return {
            "base": c.name,
            "f_hz": list(c.f_hz),
            "zeta": c.zeta,
            "K": np.asarray(c.K).tolist(),
            "K_d": np.asarray(self.K_d).tolist(),
            "states": list(c.state_names),
            "poles_s": [[p.real, p.imag] for p in np.asarray(c.placement.achieved, complex)],
            "modes_continuous": cd.modal(np.asarray(c.placement.achieved)),
            "modes_discrete": cd.modal(s),
            "Ts": self.Ts,
            "feedback_method": self.method,
            "traps": list(c.placement.traps),
            "current_demand": self.current_demand,
        }


def embedded_design(
    params: dict[str, float],
    f_hz: tuple[float, ...] | None = None,
    zeta: float | None = None,
    base: str = "experiment",
) -> EmbeddedDesign:
    """Place the torque-mode poles and map them to Ts (as `design_embedded_controller`)."""
    import numpy as np

    from cabledamp.control import design as cd
    from cabledamp.control import frequency as fr
    from cabledamp.control.embedded import discrete_feedback, discretize
    from cabledamp.core.params import controller_setting

    if base not in BASES:
        raise InputError("--base", None, f"'{base}' is not one of {', '.join(BASES)}")
    if f_hz is not None:
        if len(f_hz) != 3 or not all(np.isfinite(f) and f > 0 for f in f_hz):
            raise InputError(
                "--poles", None, "the torque mode needs three positive pole frequencies in Hz"
            )
    if zeta is not None and not (np.isfinite(zeta) and 0 < zeta < 1):
        raise InputError("--zeta", None, f"must lie in (0, 1), got {zeta:g}")
    Ts = controller_setting(params, "Ts")
    op = cd.operating_point(params)
    try:
        cont = cd.design(params, base, op, f_hz=f_hz, zeta=zeta)
    except RuntimeError as exc:
        raise InputError("--poles", None, f"cannot place these poles ({exc})")
    fastest = max(cont.f_hz) * 2 * np.pi * Ts
    if fastest > 1.0:
        raise InputError(
            "--poles",
            None,
            f"{max(cont.f_hz):g} Hz is too fast for Ts = {Ts:g} s (|s| Ts = {fastest:.2f} > 1)",
        )
    disc = discretize(cont.model, Ts)
    K_d, method = discrete_feedback(cont, disc, Ts)
    poles_z = np.linalg.eigvals(disc["Ad"] - disc["Bd"] @ K_d)
    current = fr.cost(params, cont)
    return EmbeddedDesign(cont, K_d, poles_z, Ts, method, current)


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
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Place, discretize, print the gains and modes; --json writes them."""
    import numpy as np

    params = params_from(args)
    f_hz = _floats(args.poles) if args.poles else None
    des = embedded_design(params, f_hz, args.zeta, args.base)
    d = des.as_dict()
    print(f"torque-mode state feedback from '{d['base']}': poles {d['f_hz']} Hz, zeta {d['zeta']}")
    print(f"{'':<10} " + " ".join(f"{n:>11}" for n in d["states"]))
    for name, K in (("K", d["K"]), ("K_d", d["K_d"])):
        for i, row in enumerate(K):
            print(f"{name + f' (i{i + 1})':<10} " + " ".join(f"{v:>11.4g}" for v in row))
    print(f"discrete closed loop at Ts = {des.Ts:g} s ({des.method}):")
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
    write_json(args.json, d)
    return 0
