"""Robustness of the embedded controller: loop margins and the uncertainty box.

Margins.  The loop of `loop.linear_loop` (design plant, controller without limits) is
broken at each drive input (the current a drive receives, after the I/O delay) and at the
tracker's measurement x_n, the other channels closed.  The loop gain L (negative-feedback
convention, closed loop 1/(1 + L)) is a python-control `StateSpace` (discrete, T_s); its gain,
phase and delay margins come from `control.stability_margins`, its disk margin (balanced,
skew 0) from `control.disk_margins` on a frequency grid up to the Nyquist frequency.

The box (`Box`): I/O delay beyond the nominal (whole samples), current-loop lag T_a, dry
friction tau_c per drive, k_L, I_i and k_ti relative errors.  `linear_check` closes the
controller around the linearized perturbed plant (no friction: its sign is not
linearizable) for a quick stability and reduction test; `nonlinear_check` runs
`closed_loop.simulate_embedded` on the nonlinear model with the effects (Eqs. (1)-(6),
actuator_lag, coulomb_friction) and measures the criteria: stable, ripple at rest after a
pulse, reduction at the beam's resonance and over 2-15 Hz, currents within i_max.  The
reductions are measured at each tip-force amplitude of ``SINE_AMPLITUDES`` (2 N and 0.5 N);
`shortfalls` gives each missed reduction with its reason (`stiction.explain`: dry friction
holding the drives leaves the position mode, Eq. (31)).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import control as ct
import numpy as np

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control import embedded as em
from cabledamp.control import frequency as fr
from cabledamp.control import loop as lp
from cabledamp.control import stiction as st
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params
from cabledamp.derivation.effects import with_effects
from cabledamp.derivation.model import paper_model


# --------------------------------------------------------------------------------------
# margins
# --------------------------------------------------------------------------------------
def loop_systems(ctrl: em.EmbeddedController) -> tuple[ct.StateSpace, ct.StateSpace]:
    """Plant (commanded currents -> [x_n, phi1, phi2], with the I/O delay) and controller."""
    return lp.delayed_plant(ctrl).statespace(), lp.controller_system(ctrl)


BREAKS: tuple[str, ...] = ("drive 1 input", "drive 2 input", "x_n measurement")


def broken_loop(ctrl: em.EmbeddedController, where: str) -> ct.StateSpace:
    """Loop gain L at a break point (negative feedback: the closed loop is 1/(1 + L))."""
    plant, contr = loop_systems(ctrl)
    if where not in BREAKS:
        raise InputError("<margins>", where, f"break point must be one of {', '.join(BREAKS)}")
    if where.startswith("drive"):
        j = int(where.split()[1]) - 1
        G = ct.series(plant, contr)  # currents in -> currents out (u_cmd = K P v)
        F = np.eye(2)
        F[j, j] = 0.0
        other = ct.feedback(G, ct.ss([], [], [], F, ctrl.Ts), sign=+1)
        return -other[j, j]
    G = ct.series(contr, plant)  # measurement in -> measurement out
    F = np.eye(3)
    F[0, 0] = 0.0
    other = ct.feedback(G, ct.ss([], [], [], F, ctrl.Ts), sign=+1)
    return -other[0, 0]


@dataclass(frozen=True)
class Margins:
    """Classical and disk margins of one broken loop."""

    where: str
    gain_margin: float  # factor (inf: none)
    phase_margin_deg: float
    delay_margin_s: float
    f_gain_hz: float
    f_phase_hz: float
    disk_alpha: float
    disk_gain: tuple[float, float]  # gain interval the disk margin guarantees
    disk_phase_deg: float

    def as_dict(self) -> dict[str, object]:
        """Plain numbers."""
        return dict(self.__dict__)


def _num(v: float) -> float:
    return float(v) if np.isfinite(v) else float("inf")


def margins(ctrl: em.EmbeddedController, where: str) -> Margins:
    """Gain, phase, delay margins (`stability_margins`) and the disk margin (`disk_margins`)."""
    L = broken_loop(ctrl, where)
    w = np.unique(np.concatenate([np.geomspace(0.5, np.pi / ctrl.Ts, 3000), [np.pi / ctrl.Ts]]))
    # on the frequency response (the polynomial route loses digits at this order)
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(ct.frd(L, w), method="frd")
    dm = (np.deg2rad(pm) / wgc) if np.isfinite(pm) and np.isfinite(wgc) and wgc > 0 else np.inf
    dmg, dgm, dpm = ct.disk_margins(L, w, skew=0.0)
    alpha = float(np.min(dmg))
    return Margins(
        where=where,
        gain_margin=_num(gm),
        phase_margin_deg=_num(pm),
        delay_margin_s=_num(dm),
        f_gain_hz=_num(wpc / (2 * np.pi)),
        f_phase_hz=_num(wgc / (2 * np.pi)),
        disk_alpha=alpha,
        disk_gain=((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha))
        if alpha < 2
        else (0.0, float("inf")),
        disk_phase_deg=float(np.min(dpm)),
    )


def all_margins(ctrl: em.EmbeddedController) -> list[Margins]:
    """Margins at each drive input and at the measurement."""
    return [margins(ctrl, w) for w in BREAKS]


# --------------------------------------------------------------------------------------
# the uncertainty box
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """The uncertainty box (ranges [lo, hi]); relative errors as fractions."""

    extra_delay: tuple[int, int] = (0, 1)  # samples beyond the nominal
    T_a: tuple[float, float] = (0.0, 2e-3)  # s, current-loop time constant (0: none)
    tau_c: tuple[float, float] = (0.0, 0.015)  # N m, dry friction per drive
    k_L: tuple[float, float] = (-0.2, 0.2)
    I: tuple[float, float] = (-0.2, 0.2)  # per drive
    k_t: tuple[float, float] = (-0.1, 0.1)  # per drive

    def as_dict(self) -> dict[str, list[float]]:
        """Ranges as lists."""
        return {k: list(v) for k, v in self.__dict__.items()}


BOX_KEYS: tuple[str, ...] = ("extra_delay", "T_a", "tau_c", "k_L", "I", "k_t")


def box_from_table(table: dict[str, object], source: str = "<box>") -> Box:
    """A box from a TOML table {name = [lo, hi]} (missing names: the defaults)."""
    base = Box()
    vals = {}
    for k, v in table.items():
        if k not in BOX_KEYS:
            raise InputError(source, k, f"unknown box entry; use {', '.join(BOX_KEYS)}")
        if (
            not isinstance(v, list)
            or len(v) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            or not v[0] <= v[1]
        ):
            raise InputError(source, k, "must be [lo, hi] with two numbers, lo <= hi")
        if k in ("extra_delay",) and (v[0] != int(v[0]) or v[1] != int(v[1]) or v[0] < 0):
            raise InputError(source, k, "delays are whole samples >= 0")
        if k in ("T_a", "tau_c") and v[0] < 0:
            raise InputError(source, k, "must not be negative")
        if k in ("k_L", "I", "k_t") and v[0] <= -1:
            raise InputError(source, k, "a relative error must stay above -1")
        vals[k] = (int(v[0]), int(v[1])) if k == "extra_delay" else (float(v[0]), float(v[1]))
    return Box(**{**base.__dict__, **vals})


@dataclass(frozen=True)
class Case:
    """One point of the box: the stand's parameters and the extra delay."""

    name: str
    extra_delay: int
    T_a: float
    tau_c: tuple[float, float]
    k_L: float
    I: tuple[float, float]
    k_t: tuple[float, float]

    def stand(self, params: Params) -> Params:
        """The stand's parameter set (effects switched on by the keys)."""
        p = dict(params)
        for key in ("T_a1", "T_a2", "tau_c1", "tau_c2"):
            p.pop(key, None)
        p["k_L"] = params["k_L"] * (1 + self.k_L)
        p["I_1"] = params["I_1"] * (1 + self.I[0])
        p["I_2"] = params["I_2"] * (1 + self.I[1])
        p["k_t1"] = params["k_t1"] * (1 + self.k_t[0])
        p["k_t2"] = params["k_t2"] * (1 + self.k_t[1])
        if self.T_a > 0:
            p["T_a1"] = p["T_a2"] = self.T_a
        if max(self.tau_c) > 0:
            p["tau_c1"], p["tau_c2"] = self.tau_c
        return p

    def as_dict(self) -> dict[str, object]:
        """Plain values."""
        return dict(self.__dict__)


def corners(box: Box, per_drive: bool = False) -> list[Case]:
    """The box's corners (the drives' I and k_t errors together unless per_drive)."""
    out = []
    axes = [box.extra_delay, box.T_a, box.tau_c, box.k_L, box.I, box.k_t]
    if per_drive:
        axes += [box.I, box.k_t]
    for c in itertools.product(*[sorted(set(a)) for a in axes]):
        d, Ta, tc, kL, I1, kt1 = c[:6]
        I2, kt2 = (c[6], c[7]) if per_drive else (I1, kt1)
        name = (
            f"d+{d} Ta{Ta * 1e3:g}ms tc{tc:g} kL{kL:+.0%} I{I1:+.0%}/{I2:+.0%} "
            f"kt{kt1:+.0%}/{kt2:+.0%}"
        )
        out.append(Case(name, int(d), float(Ta), (tc, tc), kL, (I1, I2), (kt1, kt2)))
    return out


def draws(box: Box, n: int, seed: int = 0) -> list[Case]:
    """Uniform random draws from the box (delay: a whole number of samples)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        d = int(rng.integers(box.extra_delay[0], box.extra_delay[1] + 1))
        c = Case(
            f"draw {k + 1}",
            d,
            u(box.T_a),
            (u(box.tau_c), u(box.tau_c)),
            u(box.k_L),
            (u(box.I), u(box.I)),
            (u(box.k_t), u(box.k_t)),
        )
        out.append(c)
    return out


def perturbed_plant(ctrl: em.EmbeddedController, stand: Params) -> em.DesignPlant:
    """Linearized stand (actuator lag if given, no friction) at its rest under the preload."""
    from cabledamp.numerics.simulate import equilibrium

    lag = "T_a1" in stand
    model = with_effects(paper_model(), ["actuator_lag"] if lag else [])
    u0 = np.asarray(ctrl.u_pre, float)
    x0 = equilibrium(model, stand, u0)
    return em.DesignPlant(cd.linearized(model, stand, x0, u0), np.asarray(x0, float), lag)


def perturbed_loop(ctrl: em.EmbeddedController, stand: Params, extra_delay: int) -> lp.SampledLoop:
    """Closed loop of the controller with the linearized stand: input w, output x_n."""
    plant = perturbed_plant(ctrl, stand).model
    sampled = em.discretize(plant, ctrl.Ts)
    delayed = lp.with_io_delay(sampled, ctrl.n_delay + int(extra_delay))
    return lp.SampledLoop(lp.close(delayed, lp.controller_system(ctrl)), plant, sampled)


def linear_check(ctrl: em.EmbeddedController, params: Params, case: Case) -> dict[str, float]:
    """Spectral radius and linear reductions (resonance, worst over 2-15 Hz) of one case."""
    loop = perturbed_loop(ctrl, case.stand(params), case.extra_delay)
    rho = float(np.max(np.abs(np.linalg.eigvals(loop.system.A))))
    out = {"rho": rho}
    if rho < 1.0:
        red = fr.reduction(params, lambda f: fr.sinusoid_frf(loop, f), BAND)
        out.update(at_resonance_db=red["at_resonance_db"], worst_band_db=red["worst_db"])
    return out


BAND = (2.0, 15.0)
CRITERIA: dict[str, float] = {
    "ripple_m": 2e-6,  # peak-to-peak x_n at rest after the pulse
    "resonance_db": -20.0,
    "band_db": -10.0,
}


SINE_HZ: tuple[float, ...] = (2.0, 5.0, 15.0)
SINE_AMPLITUDE = 2.0  # N, as the simulated sweeps of the control report
# N: the sweep amplitude and a small one (vibration on a machine tool is small, and dry
# friction weighs most there); each is checked against the criteria on its own
SINE_AMPLITUDES: tuple[float, ...] = (2.0, 0.5)


@dataclass
class Outcome:
    """Criteria measured on the nonlinear loop for one case.

    The reduction fields are those of the first sine amplitude; ``sines`` holds every
    amplitude's responses (``met_at`` checks the criteria at one of them).
    """

    case: Case
    stable: bool
    ripple_m: float
    resonance_db: float
    band_db: float
    i_peak: float  # largest current after the pulse (at rest), A
    i_max: float
    i_sine: float  # largest current in the sine runs (information), A
    faults: int = 0  # samples the controller flagged as sensor faults (there are none)
    traces: dict[str, np.ndarray] = field(default_factory=dict)
    sines: tuple[st.SineResult, ...] = ()
    pulse_faults: int = 0

    def failing(self, k: int = 0) -> list[str]:
        """The criteria missed with the k-th sine amplitude."""
        sine = self.sines[k] if self.sines else None
        res = sine.resonance_db if sine else self.resonance_db
        band = sine.band_db if sine else self.band_db
        faults = self.pulse_faults + sine.faults if sine else self.faults
        out = [
            ("stable", not self.stable),
            ("ripple_m", not self.ripple_m <= CRITERIA["ripple_m"]),
            ("resonance_db", not res <= CRITERIA["resonance_db"]),
            ("band_db", not band <= CRITERIA["band_db"]),
            ("i_max", not self.i_peak < self.i_max),
            ("faults", faults != 0),
        ]
        return [name for name, bad in out if bad]

    def met_at(self, k: int) -> bool:
        """All criteria met with the k-th sine amplitude."""
        return not self.failing(k)

    @property
    def passed(self) -> bool:
        """All criteria met (the first sine amplitude)."""
        return self.met_at(0)

    @property
    def passed_all(self) -> bool:
        """All criteria met at every sine amplitude."""
        return all(self.met_at(k) for k in range(max(len(self.sines), 1)))

    def row(self) -> dict[str, object]:
        """Plain values of the table."""
        return {
            "case": self.case.name,
            "stable": self.stable,
            "ripple_um": self.ripple_m * 1e6,
            "resonance_db": self.resonance_db,
            "band_db": self.band_db,
            "i_peak_A": self.i_peak,
            "i_sine_A": self.i_sine,
            "faults": self.faults,
            "passed": self.passed,
            "passed_all_amplitudes": self.passed_all,
            "amplitudes": [
                {**s.as_dict(), "passed": self.met_at(k), "failing": self.failing(k)}
                for k, s in enumerate(self.sines)
            ],
        }


def _substeps(ctrl: em.EmbeddedController, case: Case) -> int:
    """RK4 substeps no longer than the current-loop lag (explicit RK4 on a fast lag state)."""
    return max(4, int(np.ceil(ctrl.Ts / case.T_a))) if case.T_a > 0 else 4


def nonlinear_check(
    ctrl: em.EmbeddedController,
    params: Params,
    case: Case,
    pulse_n: float = 1.0,
    t_rest: float = 2.5,
    sine_amp: float = SINE_AMPLITUDE,
    keep_traces: bool = False,
    sine_amps: tuple[float, ...] | None = None,
) -> Outcome:
    """The criteria on the nonlinear stand of a case (simulate_embedded with its effects).

    Pulse: 1 N for 10 ms, then t_rest s at rest; ripple = peak-to-peak x_n over the last
    second (with dry friction the stand creeps for about a second before it sticks).
    Reduction: steady sine responses at the beam's resonance and at 2, 5, 15 Hz (sine_amp N,
    the sweep amplitude of the control report, or each of sine_amps; the worst of them is the
    band figure; 0.5 s settling, 0.5 s fitted).  Stable: finite states and the last second's
    deviation from the operating point below 1 % of the pulse's peak, or its ripple within
    the criterion.
    """
    stand = case.stand(params)
    Ts = ctrl.Ts
    x_op = float(ctrl.linear.plant.x_op[0])
    n = int(round((0.02 + t_rest) / Ts))
    sub = _substeps(ctrl, case)
    delay = ctrl.n_delay + case.extra_delay
    res = cl.simulate_embedded(
        stand,
        ctrl,
        n,
        lambda t: np.where((t >= 0.01) & (t < 0.02), pulse_n, 0.0),
        io_delay=delay,
        substeps=sub,
    )
    x = res.x_n
    finite = bool(np.all(np.isfinite(res.traj.states)))
    tail = x[-int(round(1.0 / Ts)) :] if finite else np.array([np.inf])
    ripple = float(tail.max() - tail.min()) if finite else float("inf")
    peak = float(np.max(np.abs(x - x_op))) if finite else float("inf")
    settled = finite and float(np.max(np.abs(tail - x_op))) < max(0.01 * peak, 2e-6)
    pulse_faults = int(res.s[-1, ctrl.s_names.index("n_faults")]) if finite else -1
    traces = (
        {"t": res.t, "x_n": x - x_op, "i1": res.u[:, 0], "i2": res.u[:, 1]} if keep_traces else {}
    )
    freqs = (fr.beam_resonance_hz(params), *SINE_HZ)
    amps = (sine_amp,) if sine_amps is None else tuple(sine_amps)
    sines = tuple(st.sine_result(ctrl, params, stand, a, freqs, delay, sub) for a in amps)
    return Outcome(
        case=case,
        stable=bool(settled) or (finite and ripple <= CRITERIA["ripple_m"]),
        ripple_m=ripple,
        resonance_db=sines[0].resonance_db,
        band_db=sines[0].band_db,
        i_peak=float(np.max(np.abs(res.u))) if finite else float("inf"),
        i_max=ctrl.limits["i_max"],
        i_sine=sines[0].i_sine,
        faults=pulse_faults + sines[0].faults,
        traces=traces,
        sines=sines,
        pulse_faults=pulse_faults,
    )


def shortfalls(ctrl: em.EmbeddedController, params: Params, out: Outcome) -> list[st.Shortfall]:
    """The reduction criteria a case misses at each amplitude, each with its reason."""
    found = []
    stand = out.case.stand(params)
    free = Case(**{**out.case.__dict__, "tau_c": (0.0, 0.0)}).stand(params)
    sub, delay = _substeps(ctrl, out.case), ctrl.n_delay + out.case.extra_delay
    for k, sine in enumerate(out.sines):
        missed = out.failing(k)
        runs = {
            "resonance_db": [sine.at(sine.f_resonance)],
            "band_db": [r for r in sine.runs if r.db > CRITERIA["band_db"]],
        }
        for name in ("resonance_db", "band_db"):
            for run in runs[name] if name in missed else []:
                crit = (name, CRITERIA[name])
                args = (sine, run, crit, out.case.name, delay, sub)
                found.append(st.explain(ctrl, params, stand, free, *args))
    return found


@dataclass
class BoxRun:
    """Margins, the table of cases and the worst cases of a box run.

    ``outcomes`` carry every amplitude of ``amplitudes`` (the first is the one of the
    ``passed`` count); ``shortfalls`` are the reduction criteria missed, with their reasons.
    """

    margins: list[Margins]
    outcomes: list[Outcome]
    box: Box
    seconds: float
    amplitudes: tuple[float, ...] = (SINE_AMPLITUDE,)
    shortfalls: list[st.Shortfall] = field(default_factory=list)

    def worst(self, n: int = 2) -> list[Outcome]:
        """Failed cases first, then the smallest reduction at the band."""
        key = lambda o: (o.passed, o.passed_all, -o.band_db, -o.ripple_m)  # noqa: E731
        return sorted(self.outcomes, key=key)[:n]

    def per_amplitude(self) -> list[dict[str, object]]:
        """Cases met and the shortfalls at each amplitude."""
        return [
            {
                "amplitude_N": a,
                "passed": sum(o.met_at(k) for o in self.outcomes),
                "total": len(self.outcomes),
                "failed_cases": [o.case.name for o in self.outcomes if not o.met_at(k)],
                "shortfalls": [s.as_dict() for s in self.shortfalls if s.amplitude == a],
            }
            for k, a in enumerate(self.amplitudes)
        ]

    def summary(self) -> dict[str, object]:
        """Plain values (JSON); passed and total count the first amplitude."""
        return {
            "box": self.box.as_dict(),
            "criteria": dict(CRITERIA),
            "margins": [m.as_dict() for m in self.margins],
            "cases": [o.row() for o in self.outcomes],
            "passed": sum(o.passed for o in self.outcomes),
            "total": len(self.outcomes),
            "seconds": self.seconds,
            "sine_amplitudes_N": list(self.amplitudes),
            "passed_all_amplitudes": sum(o.passed_all for o in self.outcomes),
            "amplitudes": self.per_amplitude(),
        }


def run_box(
    ctrl: em.EmbeddedController,
    params: Params,
    box: Box,
    n_draws: int = 0,
    seed: int = 0,
    progress: Callable[[int, int, str], None] | None = None,
    amplitudes: tuple[float, ...] = SINE_AMPLITUDES,
) -> BoxRun:
    """Margins, every corner and n_draws random draws on the nonlinear model, the sines at
    each of ``amplitudes``, and the reasons of the reduction criteria missed.

    ``progress`` is called with (done, total, case name) after each case.
    """
    import time

    t0 = time.perf_counter()
    cases = corners(box) + draws(box, n_draws, seed)
    amps = tuple(float(a) for a in amplitudes)
    outs = []
    for k, case in enumerate(cases):
        outs.append(nonlinear_check(ctrl, params, case, keep_traces=True, sine_amps=amps))
        if callable(progress):
            progress(k + 1, len(cases), case.name)
    found = [s for o in outs if not o.passed_all for s in shortfalls(ctrl, params, o)]
    run = BoxRun(all_margins(ctrl), outs, box, 0.0, amps, found)
    keep = {id(o) for o in run.worst(2)}
    for o in outs:  # keep the traces of the worst cases only
        o.traces = o.traces if id(o) in keep else {}
    run.seconds = time.perf_counter() - t0
    return run


def box_from_identification(
    result: dict[str, object], base: Box | None = None, k_sigma: float = 3.0, source: str = "<id>"
) -> Box:
    """The parameter ranges of a box from ``cabledamp identify --json``: +- k_sigma standard
    errors (relative) of k_L, the larger of I_1, I_2 and of k_t1, k_t2; the rest from base."""
    base = Box() if base is None else base
    vals, errs = result.get("parameters"), result.get("std_errors")
    if not isinstance(vals, dict) or not isinstance(errs, dict):
        raise InputError(source, "std_errors", "not an identify result (no parameters/std_errors)")

    def rel(name: str) -> float:
        v, e = vals.get(name), errs.get(name)
        if not isinstance(v, int | float) or not isinstance(e, int | float) or v == 0:
            raise InputError(source, name, "no identified value with a standard error")
        return k_sigma * abs(float(e) / float(v))

    kL = rel("k_L")
    dI = max(rel("I_1"), rel("I_2"))
    dk = max(rel("k_t1"), rel("k_t2"))
    return Box(
        extra_delay=base.extra_delay,
        T_a=base.T_a,
        tau_c=base.tau_c,
        k_L=(-kL, kL),
        I=(-dI, dI),
        k_t=(-dk, dk),
    )
