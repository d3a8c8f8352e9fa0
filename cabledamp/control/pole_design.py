"""Pole placement for the embedded controller: the torque-mode design at chosen poles and the
discrete feedback the embedded controller runs for it (Sec. 3.2, Sec. 4).

The torque-mode state feedback placed at three pole frequencies with one damping ratio at the
preloaded operating point, then as the embedded controller runs it: mapped to the sample time
Ts (poles z = exp(s Ts), eigenvectors matched to the continuous design) and the ``n_delay``
samples of I/O delay compensated by predicting the state; with the peak current demand per
newton of tip force (0.5-20 Hz) and the parameter keys that make ``generate`` embed it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cabledamp.core.errors import InputError

BASES: tuple[str, ...] = ("experiment", "K_place2")
ZERO_POLE = 1e-6  # |z| below this: a pole of the delay (z = 0), no continuous equivalent


@dataclass(frozen=True)
class EmbeddedDesign:
    """A torque-mode design and the embedded controller's feedback for it at Ts."""

    continuous: Any  # cabledamp.control.design.Design
    K_d: Any  # discrete gain (2 x (plant states + 2 n_delay)), du = -K_d [dz, commands on way]
    poles_z: Any  # discrete closed-loop poles (the delay's at z = 0)
    Ts: float
    n_delay: int
    gain_states: tuple[str, ...]  # the columns of K_d
    method: str
    current_demand: dict[str, Any]  # `cabledamp.control.frequency.cost` (0.5-20 Hz)
    parameter_keys: dict[str, float]  # design_f1..3, design_zeta: this design in a parameter set

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON."""
        import numpy as np

        from cabledamp.control import design as cd

        c = self.continuous
        z = np.asarray(self.poles_z, complex)
        s = np.log(z[np.abs(z) > ZERO_POLE]) / self.Ts
        return {
            "base": c.name,
            "f_hz": list(c.f_hz),
            "zeta": c.zeta,
            "K": np.asarray(c.K).tolist(),
            "K_d": np.asarray(self.K_d).tolist(),
            "states": list(c.state_names),
            "gain_states": list(self.gain_states),
            "poles_s": [[p.real, p.imag] for p in np.asarray(c.placement.achieved, complex)],
            "poles_z": [[p.real, p.imag] for p in z],
            "modes_continuous": cd.modal(np.asarray(c.placement.achieved)),
            "modes_discrete": cd.modal(s),
            "Ts": self.Ts,
            "n_delay": self.n_delay,
            "feedback_method": self.method,
            "traps": list(c.placement.traps),
            "current_demand": self.current_demand,
            "parameter_keys": dict(self.parameter_keys),
        }


def embedded_design(
    params: dict[str, float],
    f_hz: tuple[float, ...] | None = None,
    zeta: float | None = None,
    base: str = "experiment",
) -> EmbeddedDesign:
    """Place the torque-mode poles; the embedded controller's feedback for them at Ts.

    The discrete gain is the one `design_embedded_controller` embeds for the parameter set
    with these poles as its design_f1..3, design_zeta keys.
    """
    import numpy as np

    from cabledamp.control import design as cd
    from cabledamp.control import frequency as fr
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.core.params import DESIGN_KEYS, controller_setting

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
    keys = dict(zip(DESIGN_KEYS, (*cont.f_hz, cont.zeta), strict=True))
    ctrl = design_embedded_controller({**params, **keys})
    way = (q for q in ctrl.s_names if q.startswith("u_way"))
    gain_states = (*ctrl.linear.plant.model.states, *way)
    current = fr.cost(params, cont)
    return EmbeddedDesign(
        cont,
        ctrl.linear.K_d,
        np.asarray(ctrl.info.poles_z),
        Ts,
        ctrl.n_delay,
        tuple(gain_states),
        str(ctrl.info.feedback_method),
        current,
        keys,
    )
