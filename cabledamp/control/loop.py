"""The embedded controller's linear sampled loop (no limits, no faults), python-control systems.

The controller of `embedded.design_embedded_controller` about its running operating point is
the discrete LTI system y_dev -> u_dev (`controller_system`); the design plant sampled with ZOH
at T_s (Eq. (35), with the current-loop lag when the set has it) takes the commanded currents
``n_delay`` samples late (`delayed_plant`); `close` connects the two (`linear_loop`).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from cabledamp.control.discrete_design import controller_matrices
from cabledamp.control.embedded import MEASURED, EmbeddedController, delay_augmented
from cabledamp.control.models import LinearModel

CURRENTS: tuple[str, ...] = ("i1", "i2")


def controller_system(ctrl: EmbeddedController) -> ct.StateSpace:
    """The controller without limits and faults as a discrete LTI system y_dev -> u_dev.

    State [zhat, what, commands on their way]; input the measured [x_n, phi1, phi2] deviations
    (cart at rest); output the commanded current deviations.  Current form, so D != 0.
    """
    Ac, Bc, Cc, Dc = controller_matrices(ctrl.linear)
    N = Ac.shape[0]
    return ct.ss(
        Ac,
        Bc,
        Cc,
        Dc,
        ctrl.Ts,
        states=list(ctrl.s_names[:N]),
        inputs=list(MEASURED),
        outputs=list(CURRENTS),
    )


def with_io_delay(sampled: LinearModel, nd: int) -> LinearModel:
    """A sampled plant whose inputs arrive nd samples late: state [z, u_{k-1}, .., u_{k-nd}]."""
    A, B = delay_augmented(sampled.A, sampled.B, nd)
    n, N = len(sampled.states), A.shape[0]
    way = tuple(f"{q}_way{j + 1}" for j in range(nd) for q in sampled.inputs)
    return LinearModel(
        A,
        B,
        np.vstack([sampled.E, np.zeros((N - n, len(sampled.disturbances)))]),
        np.hstack([sampled.C, np.zeros((len(sampled.outputs), N - n))]),
        states=(*sampled.states, *way),
        inputs=sampled.inputs,
        disturbances=sampled.disturbances,
        outputs=sampled.outputs,
        dt=sampled.dt,
    )


def delayed_plant(ctrl: EmbeddedController, extra_delay: int = 0) -> LinearModel:
    """The sampled design plant from the commanded currents (through the I/O delay).

    State [z, commands on their way (n_delay + extra_delay)]; inputs the commanded currents,
    disturbances [x, xd, w] (held), outputs the measured [x_n, phi1, phi2].
    """
    return with_io_delay(ctrl.linear.sampled, ctrl.n_delay + int(extra_delay))


def close(plant: LinearModel, contr: ct.StateSpace) -> ct.StateSpace:
    """The controller around a delayed sampled plant: input w (held), output x_n."""
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    Ac, Bc, Cc, Dc = contr.A, contr.B, contr.C, contr.D
    top = np.hstack([Ap + Bp @ Dc @ Cp, Bp @ Cc])
    bot = np.hstack([Bc @ Cp, Ac])
    A = np.vstack([top, bot])
    B = np.vstack([plant.E_w[:, None], np.zeros((Ac.shape[0], 1))])
    C = np.hstack([Cp[[plant.outputs.index("x_n")]], np.zeros((1, Ac.shape[0]))])
    return ct.ss(
        A,
        B,
        C,
        np.zeros((1, 1)),
        plant.dt,
        states=[*plant.states, *(f"s_{q}" for q in contr.state_labels)],
        inputs=["w"],
        outputs=["x_n"],
    )


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """The linear sampled loop and the continuous plant it samples."""

    system: ct.StateSpace  # input w held over each sample, output x_n; dt = T_s
    plant: LinearModel  # the continuous plant (for the response to a continuous w)
    sampled: LinearModel  # the plant with ZOH at T_s (its A is e^{A T_s})


def linear_loop(ctrl: EmbeddedController, extra_delay: int = 0) -> SampledLoop:
    """The sampled closed loop without limits: state [z, plant-side delay, controller].

    ``system`` has the input w held per sample (valid well below the Nyquist frequency, where a
    sampled-and-held w is close to the continuous one; `frequency.sampled_loop_frf` takes w
    continuous).  ``extra_delay``: samples of I/O delay beyond the design's.
    """
    system = close(delayed_plant(ctrl, extra_delay), controller_system(ctrl))
    return SampledLoop(system, ctrl.linear.plant.model, ctrl.linear.sampled)
