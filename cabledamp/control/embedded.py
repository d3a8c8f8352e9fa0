"""The embedded controller: one sample of a discrete-time observer-based state feedback.

The paper's state feedback (Sec. 3.2, Sec. 4) needs all six states z = [x_n, phi1, phi2, xd_n,
phid1, phid2]; the stand measures y = [x_n, phi1, phi2, x] (laser tracker, drive encoders, cart
position).  This module designs, at the sample time T_s (parameter ``Ts``, default 1 ms), a
controller a drive computer can run on the stand as it is, and returns it as a model value of
sympy expressions (`EmbeddedController`) that the code generator translates to CasADi and C:

1. Operating point: the preloaded rest state of the nonlinear model, Eqs. (1)-(6), with the
   preload currents i1_pre = F_pre r_1 / k_t1, i2_pre = -F_pre r_2 / k_t2 (both cables carry
   F_pre, parameter ``F_pre``); the torque-mode Jacobians there (Eq. (35), physical
   coordinates).  When the current-loop time constants ``T_a1``, ``T_a2`` are given, the
   design model includes the current-loop lag (two torque states, effect ``actuator_lag``).
2. The model with zero-order-held inputs (currents, cart position and velocity, tip force),
   discretized exactly at T_s (`scipy.signal.cont2discrete`, "zoh"), and the computation and
   I/O delay: a current computed from the sample y_k reaches the drives ``n_delay`` samples
   later (parameter ``n_delay``, default 1; 0: at once).  The controller keeps the n_delay
   commands still on their way as states, so the design model is exact for the loop as run.
3. State feedback, one of `EMBEDDED_DESIGNS`:
   - ``lqg`` (default): the discrete LQR of the delay-augmented model (`solve_discrete_are`)
     with weights on the tip position, its speed and the currents, the quietest of a grid that
     meets 10 / 20 / 10 dB at 5 Hz / the resonance / 15 Hz with ``damping_margin_db`` to
     spare, its current noise computed for the stand's sensors (`quiet_design`);
   - ``experiment`` (30/35/40 Hz, zeta 0.5, Sec. 4) and ``K_place2``: the continuous design's
     poles mapped to z = exp(s T_s) with the eigenvectors nearest the continuous design's
     (`control_design.place_matching`), the delay compensated by predicting the state n_delay
     samples ahead from the commands on their way (the delay's poles at z = 0).
   With the parameter keys ``design_f1``, ``design_f2``, ``design_f3`` [Hz] and
   ``design_zeta`` (all four; `cabledamp design --out` writes them) the default is the
   torque-mode pole placement at those poles (the ``experiment`` path) instead of ``lqg``.
4. Observer: a steady-state Kalman filter in "current" form (measurement update with y_k
   before u_k is computed) on the discretized plant augmented with the tip force w as a
   random-walk state.  Noise model: the sensors of the parameter file (`Sensors`: noise and
   quantization q^2/12 of the tracker and each encoder); process noise from the current-loop
   error (``sigma_i``) and the change of w per sample (sigma_dw).  The cart position is a
   known input; its velocity is the backward difference of two samples.  The observer is fed
   the current the drives actually receive (after the limits and the delay).
5. Demanded-current modification (the paper: "the condition of always loaded cables is
   fulfilled by demanded torque modification"): the commanded tension of each cable is
   floored at F_min, and each current is saturated at i_max.
6. Fault handling (`FAULT_LIMITS`): a sample is a fault when a measurement is not finite or
   out of range (|x_n - x_n_op|, |phi_i - phi_i_op|, |x| beyond their bounds; the tests
   |v| < bound are false for NaN and +-inf), when the tracker's innovation jumps by more than
   the gate x_n_gate in one sample (an encoder's by more than x_n_gate / r_i), when an encoder
   is stuck (its reading unchanged for ``dwell_time`` while the estimated tip travels so far
   that the encoder should have moved several counts), or when the tracker's reading stays
   unchanged while an encoder moves several tracker steps' worth (it stopped updating;
   `ResolutionLimits`, from the sensor keys).  On a fault the currents fade to the preload
   (the feedback of the predicted state, its share falling), the controller skips the
   measurement update (the observer predicts on),
   holds the previous cart position and counts; after ``reacquire`` consecutive faults the
   jump gate opens so that a lasting offset is taken up.  The feedback returns through
   `Recovery`: held at the preload while the observer's error decays, then ramped in.  All
   of it is sympy Piecewise in the model value (CasADi if_else), so the C and the FMU have
   it too.  Fault output: [flag, count], flag = sum of `FAULT_BITS`; count = faulty samples
   since the start.
7. Start-up: from s0 (zero deviations, the commands on their way at the preload, not
   started) the first valid sample is taken as the operating point: its x_n, phi1, phi2
   become references the later samples are measured against (encoders count from where the
   stand rests, and a real stand rests a little elsewhere than the model's x_op).  So the
   first output is the preload, with no step, wherever the stand rests.

Internal state s = [zhat (predicted state deviations), what (tip force estimate), the commands
on their way u_{k-1} .. u_{k-n_delay} (deviations from the preload), x_prev, phi_prev (2),
tip travel with an unchanged encoder (2), consecutive faults, fault count, start-up
references of x_n, phi1, phi2, started, the last valid tracker reading, samples it repeated
while an encoder moved, recover].  One step, with ok the fault test and share the feedback's
share after a fault (`Recovery`):

    e      = y_{1:3} - y_op - C zhat                    innovation
    zf     = zhat + M e                                 measurement update ([z, w] estimate)
    u_raw  = u_pre - K_z zf_z - K_u u_way
    i      = preload if not ok else limited (u_pre + share (u_raw - u_pre))
    zhat+  = A_a zf + B_a u_applied + E_ax x + E_axd (x - x_prev) / T_s   (zf -> zhat if not ok)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.control import design as cd
from cabledamp.control.controller_expressions import (
    Y_SYMBOLS,
    controller_pieces,
    initial_states,
)
from cabledamp.control.discrete_design import (
    LQR_WEIGHTS,
    MEASURED,
    NOISE_DEFAULTS,
    DesignPlant,
    LinearDesign,
    delay_augmented,
    discrete_feedback,
    discretize,
    kalman_gain,
    lqr_gain,
    observer_model,
    predictor_gain,
    z_to_modes,
)
from cabledamp.control.fault_logic import (
    FAULT_BITS,
    FAULT_LIMITS,
    ResolutionLimits,
    fault_count,
    recovery_schedule,
    resolution_limits,
)
from cabledamp.control.models import LinearModel
from cabledamp.control.quiet_design import (
    LoopFigures,
    WeightChoice,
    criteria_hz,
    drive_tip_ratios,
    loop_figures,
    quiet_weights,
)
from cabledamp.core.controller_info import ControllerInfo, Recovery, StateLayout
from cabledamp.core.errors import InputError
from cabledamp.core.params import (
    CONTROLLER_DEFAULTS,
    Params,
    controller_setting,
    placement_request,
)
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.effects import with_effects
from cabledamp.derivation.model import paper_model

EMBEDDED_DESIGNS: tuple[str, ...] = ("lqg", "experiment", "K_place2")
DEFAULT_DESIGN = "lqg"
DEFAULT_N_DELAY = int(CONTROLLER_DEFAULTS["n_delay"])


Y_NAMES: tuple[str, ...] = (*MEASURED, "x")  # the controller's input y (the cart: known)


@dataclass(frozen=True, eq=False)
class EmbeddedController:
    """One sample of the discrete controller as sympy expressions of (y, s), numbers substituted."""

    Ts: float  # sample time [s] (parameter key Ts, default 1e-3)
    y: tuple[sp.Symbol, ...]  # measured y = [x_n, phi1, phi2, x] (4 symbols)
    s: tuple[sp.Symbol, ...]  # internal state symbols (observer, commands on their way, ...)
    u: tuple[sp.Expr, ...]  # commanded [i1, i2], preload, limits and fault handling included
    s_next: tuple[sp.Expr, ...]  # next internal state, same symbols
    s0: tuple[float, ...]  # initial internal state (stand at rest at the operating point)
    s_op: tuple[float, ...]  # running internal state at the operating point (started)
    linear: LinearDesign  # the models, gains and observer behind the expressions
    limits: dict[str, float]  # `current_limits`: i_max, F_min, i1_floor, i2_ceiling
    info: ControllerInfo  # what the reports and the generated files state
    fault: tuple[sp.Expr, ...] = ()  # [flag of this sample, faulty samples so far]

    @property
    def s_names(self) -> tuple[str, ...]:
        """Names of the internal state."""
        return tuple(str(q) for q in self.s)

    @property
    def n_delay(self) -> int:
        """Samples of I/O delay the controller is designed for."""
        return self.linear.n_delay

    @property
    def u_pre(self) -> np.ndarray:
        """Preload currents [i1, i2], the output at the operating point."""
        return self.linear.u_pre


def n_delay(params: Params) -> int:
    """The computation and I/O delay in samples (parameter ``n_delay``, default 1)."""
    v = controller_setting(params, "n_delay")
    if v != int(v) or v < 0:
        raise InputError("<parameters>", "n_delay", f"must be a whole number >= 0, got {v:g}")
    return int(v)


def current_limits(params: Params) -> dict[str, float]:
    """Bounds on the commanded currents: tension floor F_min and drive limit i_max."""
    i_max = controller_setting(params, "i_max")
    F_min = controller_setting(params, "F_min")
    F_pre = controller_setting(params, "F_pre")
    i1_floor = F_min * params["r_1"] / params["k_t1"]
    i2_ceiling = -F_min * params["r_2"] / params["k_t2"]
    pre = cd.preload_currents(params, F_pre)
    if i1_floor >= i_max or -i2_ceiling >= i_max:
        raise InputError(
            "<parameters>",
            "F_min",
            f"the tension floor needs {max(i1_floor, -i2_ceiling):.3g} A, at or above "
            f"i_max = {i_max:g} A; lower F_min or raise i_max",
        )
    if F_pre < F_min:
        raise InputError(
            "<parameters>", "F_pre", f"preload {F_pre:g} N is below the floor F_min {F_min:g} N"
        )
    if abs(pre[0]) >= i_max or abs(pre[1]) >= i_max:
        raise InputError(
            "<parameters>",
            "F_pre",
            f"the preload needs {max(abs(pre)):.3g} A, at or above i_max = {i_max:g} A; "
            "lower F_pre or raise i_max",
        )
    return {"i_max": i_max, "F_min": F_min, "i1_floor": i1_floor, "i2_ceiling": i2_ceiling}


def design_model(params: Params, op: cd.OperatingPoint) -> DesignPlant:
    """Torque-mode Jacobians at op, with the current-loop lag when T_a1, T_a2 are given."""
    from cabledamp.numerics.simulate import equilibrium

    lag = "T_a1" in params and "T_a2" in params
    model = with_effects(paper_model(), ["actuator_lag"] if lag else [])
    x_op = equilibrium(model, params, op.u) if lag else op.x
    return DesignPlant(cd.linearized(model, params, x_op, op.u), np.asarray(x_op, float), lag)


SIGMA_FLOOR = 1e-9  # m or rad: a continuous, noise-free sensor still gets this in the Kalman design


def design_noise(params: Params) -> dict[str, float]:
    """The Kalman filter's noise model of a parameter set: the sensors' reading errors (noise and
    quantization, `Sensors.error_sigma`), the current-loop error ``sigma_i``, the tip force's
    change ``sigma_dw``."""
    e = Sensors.of(params).error_sigma
    return {
        **NOISE_DEFAULTS,
        "sigma_xn": max(e[0], SIGMA_FLOOR),
        "sigma_phi1": max(e[1], SIGMA_FLOOR),
        "sigma_phi2": max(e[2], SIGMA_FLOOR),
        "sigma_i": controller_setting(params, "sigma_i"),
        "sigma_dw": controller_setting(params, "sigma_dw"),
    }


def sensor_sigma(params: Params) -> np.ndarray:
    """1-sigma reading errors of [x_n, phi1, phi2] (noise and quantization)."""
    return np.array(Sensors.of(params).error_sigma)


def state_names(states: tuple[str, ...], nd: int) -> tuple[str, ...]:
    """Names of the controller's internal state (`StateLayout`)."""
    return StateLayout(tuple(states), nd).names


# the internal state of the default design on the bundled parameters (no current-loop lag,
# DEFAULT_N_DELAY); a design's own names are info.s_names
S_NAMES: tuple[str, ...] = state_names(cd.STATE_NAMES, DEFAULT_N_DELAY)


def _placed(
    params: Params,
    design: str,
    op: cd.OperatingPoint,
    request: tuple[tuple[float, float, float], float] | None,
    Ts: float,
) -> cd.Design:
    """The continuous design, at the parameter set's poles when it asks for them."""
    if request is None:
        return cd.design(params, design, op)
    f_hz, zeta = request
    fastest = max(f_hz) * 2 * np.pi * Ts
    if fastest > 1.0:
        raise InputError(
            "<parameters>",
            "design_f1",
            f"{max(f_hz):g} Hz is too fast for Ts = {Ts:g} s (|s| Ts = {fastest:.2f} > 1)",
        )
    try:
        return cd.design(params, design, op, f_hz=f_hz, zeta=zeta)
    except RuntimeError as exc:
        raise InputError("<parameters>", "design_f1", f"cannot place these poles ({exc})")


@dataclass(frozen=True, eq=False)
class _Feedback:
    """Step 3: the gain on [plant states, commands on their way] and how it was obtained."""

    K_aug: np.ndarray
    method: str
    cont: cd.Design | None  # the continuous design (pole placement)


def _feedback(
    params: Params,
    design: str,
    op: cd.OperatingPoint,
    plant: DesignPlant,
    disc: LinearModel,
    weights: dict[str, float],
    request: tuple[tuple[float, float, float], float] | None,
) -> _Feedback:
    """The LQR of the delay-augmented model, or the discrete equivalent of a placement."""
    Ts, nd, n = disc.dt, n_delay(params), len(plant.model.states)
    Aaug, Baug = delay_augmented(disc.A, disc.B, nd)
    if design == "lqg":
        how = (
            f"discrete LQR of the model with {nd} sample(s) of I/O delay"
            + (" and the current-loop lag" if plant.lag else "")
            + f" (q_x = {weights['q_x']:g} 1/m^2, q_v = {weights['q_v']:g} s^2/m^2, "
            f"r = {weights['r']:g} 1/A^2)"
        )
        return _Feedback(lqr_gain(Aaug, Baug, n, weights), how, None)
    cont = _placed(params, design, op, request, Ts)
    K6, how = discrete_feedback(cont, discretize(cont.model, Ts), Ts)
    if request:
        how = (
            f"torque-mode pole placement at {', '.join(f'{f:g}' for f in cont.f_hz)} Hz, "
            f"zeta {cont.zeta:g} (parameter keys design_f1..3, design_zeta); " + how
        )
    Kd = np.hstack([K6, np.zeros((2, n - 6))])  # current-loop lag states not fed back
    if nd:
        how += f"; {nd} sample(s) of I/O delay compensated by state prediction"
    return _Feedback(predictor_gain(Kd, disc.A, disc.B, nd), how, cont)


def _info(
    lin: LinearDesign,
    design: str,
    fb: _Feedback,
    op: cd.OperatingPoint,
    limits: dict[str, float],
    noise: dict[str, float],
    weights: dict[str, float],
    extra: tuple[StateLayout, list[float], Recovery, tuple[float, float]],
) -> ControllerInfo:
    """The design data the reports and the generated files state."""
    layout, s_op, rec, phi_gate = extra
    Ts, cont = lin.sampled.dt, fb.cont
    Aaug, Baug = delay_augmented(lin.sampled.A, lin.sampled.B, lin.n_delay)
    cl_d = np.linalg.eigvals(Aaug - Baug @ fb.K_aug)
    obs_poles = observer_poles(lin)
    return ControllerInfo(
        design=design,
        design_f_hz=cont.f_hz if cont else None,
        design_zeta=cont.zeta if cont else None,
        Ts=Ts,
        n_delay=lin.n_delay,
        lag=lin.plant.lag,
        F_pre=op.F_pre,
        u_pre=lin.u_pre.tolist(),
        x_op=lin.plant.x_op.tolist(),
        y_op=lin.y_op.tolist(),
        i_max=limits["i_max"],
        F_min=limits["F_min"],
        i1_floor=limits["i1_floor"],
        i2_ceiling=limits["i2_ceiling"],
        K_d=fb.K_aug,
        K_c=cont.K if cont else None,
        weights=weights if design == "lqg" else None,
        feedback_method=fb.method,
        poles_z=cl_d,
        poles_s_wanted=cont.placement.wanted if cont else None,
        feedback_modes=z_to_modes(cl_d, Ts),
        observer="steady-state Kalman filter (current form) with the tip force as a "
        "random-walk state",
        noise=noise,
        observer_poles_z=obs_poles,
        observer_modes=z_to_modes(obs_poles, Ts),
        states=lin.plant.model.states,
        traps=cont.placement.traps if cont else (),
        layout=layout,
        s_op=s_op,
        y_names=Y_NAMES,
        fault_limits=dict(FAULT_LIMITS),
        fault_bits=dict(FAULT_BITS),
        recovery=rec,
        phi_gate=phi_gate,
    )


def sensor_limits(params: Params, lin: LinearDesign) -> ResolutionLimits:
    """The stuck-encoder and frozen-tracker thresholds for the stand's sensors and this loop."""
    sensors = Sensors.of(params)
    sigma_tip = float(np.sqrt(lin.P[0, 0]))  # the tip estimate's error before the update
    return resolution_limits(
        sensors.steps, sensors.noise, drive_tip_ratios(lin), sigma_tip, lin.sampled.dt
    )


def _with_noise_figures(
    info: ControllerInfo, params: Params, lin: LinearDesign, choice: WeightChoice | None
) -> ControllerInfo:
    """The info with the sensors, the linear current noise and reductions, the trade-off."""
    from dataclasses import replace

    fig = _figures(params, lin)
    margin = controller_setting(params, "damping_margin_db")
    tradeoff = None
    if choice is not None:
        tradeoff = [
            {"q_x": q_x, "q_v": q_v, "std_a": f.noise, "reduction_db": list(f.reduction_db)}
            for q_x, q_v, f in choice.family
            if f.stable
        ]
    return replace(
        info,
        sensors=Sensors.of(params).describe(),
        current_noise={"std_a": list(fig.current_std), "step_std_a": list(fig.step_std)},
        reduction_db=list(fig.reduction_db),
        tradeoff=tradeoff,
        damping_margin_db=margin if choice is not None else None,
        meets_criteria=fig.stable and fig.slack(margin if choice is not None else 0.0) >= 0.0,
    )


def observer_poles(lin: LinearDesign) -> np.ndarray:
    """Poles of the Kalman observer's error, A_a (I - M C_a)."""
    obs = lin.observer
    return np.linalg.eigvals(obs.A @ (np.eye(len(obs.states)) - lin.M @ obs.C))


_CHOICES: dict[tuple, WeightChoice] = {}  # the searched weights, by the design's inputs


def _searched(params: Params, lin: LinearDesign, key: tuple) -> WeightChoice:
    """`quiet_weights` for this stand and its sensors (kept: the search takes a second)."""
    from cabledamp.control.frequency import beam_frf, beam_resonance_hz

    hit = _CHOICES.get(key)
    if hit is None:
        f_b = beam_resonance_hz(params)
        beam = beam_frf(params, criteria_hz(f_b))
        margin = controller_setting(params, "damping_margin_db")
        hit = quiet_weights(lin, sensor_sigma(params), beam, f_b, margin)
        if len(_CHOICES) >= 32:
            _CHOICES.pop(next(iter(_CHOICES)))
        _CHOICES[key] = hit
    return hit


def _linear_design(
    params: Params,
    design: str,
    noise: dict[str, float],
    weights: dict[str, float] | None,
    force_leak_s: float | None,
    request: tuple[tuple[float, float, float], float] | None,
) -> tuple[LinearDesign, _Feedback, cd.OperatingPoint, WeightChoice | None]:
    """Steps 1-4: operating point, sampled plant, feedback, Kalman observer; both checked.

    The LQG design without given ``weights`` takes the quietest of its family that meets the
    criteria with the stand's sensors (`quiet_weights`)."""
    Ts = controller_setting(params, "Ts")
    nd = n_delay(params)
    op = cd.operating_point(params)
    plant = design_model(params, op)
    disc = discretize(plant.model, Ts)
    fb = _feedback(params, design, op, plant, disc, weights or LQR_WEIGHTS, request)
    leak = 1.0 if not force_leak_s else float(np.exp(-Ts / force_leak_s))
    obs = observer_model(disc, leak)
    M, P = kalman_gain(obs, noise)
    without = tuple(kalman_gain(obs, noise, keep)[0] for keep in ((0, 2), (0, 1), (0,)))
    three = (without[0], without[1], without[2])
    lin = LinearDesign(plant, disc, obs, nd, op.u, fb.K_aug, M, P, three)
    if np.max(np.abs(observer_poles(lin))) >= 1.0:
        raise RuntimeError("Kalman observer is not stable; check the noise model")
    choice = None
    if design == "lqg" and weights is None:
        key = (tuple(sorted(params.items())), tuple(sorted(noise.items())), force_leak_s)
        choice = _searched(params, lin, key)
        fb = _feedback(params, design, op, plant, disc, choice.weights, request)
        fb = _Feedback(fb.K_aug, f"{fb.method}; {choice.describe()}", None)
        lin = dataclasses.replace(lin, K_d=fb.K_aug)
    Aaug, Baug = delay_augmented(disc.A, disc.B, nd)
    if np.max(np.abs(np.linalg.eigvals(Aaug - Baug @ fb.K_aug))) >= 1.0:
        raise RuntimeError("the state feedback does not stabilize the design model")
    return lin, fb, op, choice


def _figures(params: Params, lin: LinearDesign) -> LoopFigures:
    """The linear loop's current noise with the stand's sensors and its reductions."""
    from cabledamp.control.frequency import beam_frf, beam_resonance_hz

    f_b = beam_resonance_hz(params)
    return loop_figures(lin, sensor_sigma(params), beam_frf(params, criteria_hz(f_b)), f_b)


def design_embedded_controller(
    params: Params,
    design: str | None = None,
    noise: dict[str, float] | None = None,
    weights: dict[str, float] | None = None,
    force_leak_s: float | None = None,
    friction_comp: tuple[float, float] | None = None,
) -> EmbeddedController:
    """Design the discrete observer-based controller at T_s for a parameter set.

    ``design`` None: pole placement at the parameter set's design_f1..3, design_zeta when it
    has them (the "experiment" path at those poles), else `DEFAULT_DESIGN`; a name: that
    design with its own poles.
    """
    request = placement_request(params) if design is None else None
    if design is None:
        design = "experiment" if request else DEFAULT_DESIGN
    if design not in EMBEDDED_DESIGNS:
        raise InputError(
            "<design>", design, f"embedded design must be one of {', '.join(EMBEDDED_DESIGNS)}"
        )
    noise = {**design_noise(params), **(noise or {})}
    given = None if weights is None else {**LQR_WEIGHTS, **weights}
    limits = current_limits(params)
    lin, fb, op, choice = _linear_design(params, design, noise, given, force_leak_s, request)
    weights = choice.weights if choice is not None else (given or dict(LQR_WEIGHTS))
    layout = StateLayout(lin.plant.model.states, lin.n_delay)
    S = tuple(sp.Symbol(q, real=True) for q in layout.names)
    rec = recovery_schedule(observer_poles(lin), FAULT_LIMITS)
    phi_gate = (
        FAULT_LIMITS["x_n_gate"] / params["r_1"],
        FAULT_LIMITS["x_n_gate"] / params["r_2"],
    )
    # measurements relative to the references taken at start-up (placeholders until the end)
    y_rel = tuple(sp.Symbol(f"_y{i}_rel", real=True) for i in range(3))
    friction = None
    if friction_comp is not None:  # tau_ci / k_ti: the current that answers the friction
        friction = (friction_comp[0] / params["k_t1"], friction_comp[1] / params["k_t2"])
    resolution = sensor_limits(params, lin)
    pc = controller_pieces(lin, layout, S, y_rel, rec, limits, friction, phi_gate, resolution)
    rel = {yc: Y_SYMBOLS[i] - pc.ref_now[i] for i, yc in enumerate(y_rel)}
    u = tuple(sp.sympify(e).xreplace(rel) for e in pc.u)
    flag = sp.sympify(pc.flag).xreplace(rel)
    bad = sp.sympify(pc.bad).xreplace(rel)
    s_next = tuple(sp.sympify(e).xreplace(rel) for e in pc.s_next)
    s0, s_op = initial_states(layout, lin.y_op, rec)
    info = _info(lin, design, fb, op, limits, noise, weights, (layout, s_op, rec, phi_gate))
    info = _with_noise_figures(info, params, lin, choice)
    info.fault_limits.update(resolution.as_limits())
    return EmbeddedController(
        Ts=lin.sampled.dt,
        y=Y_SYMBOLS,
        s=S,
        u=u,
        s_next=s_next,
        s0=tuple(s0),
        s_op=tuple(s_op),
        linear=lin,
        limits=limits,
        info=info,
        fault=(flag, fault_count(S[layout.index("n_faults")], bad)),
    )
