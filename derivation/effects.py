"""The named effects, each an addition to the model value of Eqs. (1)-(6).

Each effect is one record in `EFFECTS`: its parameter-file keys (unit, meaning, check), the function
that extends the model value and the metadata of the states it adds. An effect is on when its keys
are in the parameter set. Applying one returns a new `Model`: added generalized-force terms,
coordinates, first-order states, parameters or a wrapped definition. Every later stage
(linearization, CasADi functions, generated C, simulation, identification) sees the effect through
the same path as the paper's model.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import sympy as sp

from cabledamp.core.errors import InputError
from cabledamp.core.params import EQUATION_TERM_KEY, MEASUREMENT_TERM_KEY, TERM_KEY, Key
from cabledamp.derivation import symbols as s
from cabledamp.derivation.calibration import FIXED_STRUCTURE_THRESHOLD, SCANNED_FAMILY_THRESHOLD
from cabledamp.derivation.model import Model, Term, paper_model

# effect parameter symbols
tau_c1, tau_c2 = sp.symbols("tau_c1 tau_c2", real=True)
T_a1, T_a2 = sp.symbols("T_a1 T_a2", real=True)
tau_d = sp.Symbol("tau_d", real=True)
m_2, k_2, b_2 = sp.symbols("m_2 k_2 b_2", real=True)
# states effects add
M1_lag, M2_lag = sp.symbols("M_1lag M_2lag", real=True)
q_2, qd_2 = sp.symbols("q_2 qd_2", real=True)


def coulomb_friction(model: Model) -> Model:
    """Dry friction in both drives: -tau_ci sign(phid_i) besides b_Mi phid_i."""
    terms = model.terms + (
        Term("coulomb_friction_1", s.phi1, -tau_c1 * sp.sign(s.phid1)),
        Term("coulomb_friction_2", s.phi2, -tau_c2 * sp.sign(s.phid2)),
    )
    return model.with_changes(terms=terms, params=model.params + (tau_c1, tau_c2))


def cable_slack(model: Model) -> Model:
    """A cable cannot push: F_i = max(0, k_L/L_i xi_i + b_L/L_i xid_i)."""
    defs = dict(model.definitions)
    defs[s.F1] = sp.Max(0, defs[s.F1])
    defs[s.F2] = sp.Max(0, defs[s.F2])
    return model.with_changes(definitions=defs)


def actuator_lag(model: Model) -> Model:
    """Drive torque follows k_ti i_i through a first-order lag of time constant T_ai."""
    defs = dict(model.definitions)
    rate1 = (defs[s.M1] - M1_lag) / T_a1
    rate2 = (defs[s.M2] - M2_lag) / T_a2
    defs[s.M1] = M1_lag
    defs[s.M2] = M2_lag
    return model.with_changes(
        definitions=defs,
        extra_states=model.extra_states + (M1_lag, M2_lag),
        extra_rates=model.extra_rates + (rate1, rate2),
        params=model.params + (T_a1, T_a2),
    )


def measurement_delay(model: Model) -> Model:
    """The recorded x_n lags the true tip position by tau_d (an output map, no new state)."""
    delays = dict(model.output_delays)
    delays["x_n"] = tau_d
    return model.with_changes(output_delays=delays, params=model.params + (tau_d,))


def second_beam_mode(model: Model) -> Model:
    """A second bending mode: modal mass m_2 coupled to the tip through k_2, b_2."""
    coupling = k_2 * (s.x_n - q_2) + b_2 * (s.xd_n - qd_2)
    terms = model.terms + (
        Term("second_mode_on_tip", s.x_n, -coupling),
        Term("second_mode_coupling", q_2, coupling),
    )
    return model.with_changes(
        coords=model.coords + (q_2,),
        speeds=model.speeds + (qd_2,),
        masses=model.masses + (m_2,),
        terms=terms,
        params=model.params + (m_2, k_2, b_2),
    )


@dataclass(frozen=True)
class FitSpec:
    """How `cabledamp diagnose` refits an effect against a record.

    ``fitted``: the keys as fitted, one group each (the second mode as modal mass, frequency and
    damping ratio); ``per_drive``: a pair of them that share one value when only one drive is
    excited; ``also_free``: parameters of Eqs. (1)-(6) refit with the effect.  ``lower``/
    ``upper`` are ranges in the keys' units, ``lower_samples`` a lower bound in sample periods,
    ``frequency_span`` a frequency between (lo times the beam's sqrt(k/m), hi times fs),
    ``scale`` typical magnitudes (the fit's variable scaling).  ``start`` and ``absent`` name the
    workflow's start strategy and its test of "indistinguishable from absent"; ``threshold`` is
    the least relative held-out improvement that names it (`cabledamp.derivation.calibration`),
    ``family`` says how many members its search has, ``quantity`` names what the absence
    test speaks of.  ``frees_drive``: the effect can leave a drive free (a slack cable), which
    then integrates its current sensor's drift, so a model holding it is held to the noise
    floor's looser limit (`cabledamp.diagnosis.locate.ratio_limit`).  ``scan``: the values a
    plain scan (the ``value_scan`` strategy) tries on all fitted keys alike.
    """

    fitted: tuple[str, ...]
    start: str
    absent: str
    threshold: float
    family: str
    quantity: str = ""
    per_drive: tuple[str, str] | None = None
    also_free: tuple[str, ...] = ()
    lower: dict[str, float] = field(default_factory=dict)
    upper: dict[str, float] = field(default_factory=dict)
    lower_samples: dict[str, float] = field(default_factory=dict)
    frequency_span: dict[str, tuple[float, float]] = field(default_factory=dict)
    scale: dict[str, float] = field(default_factory=dict)
    frees_drive: bool = False
    scan: tuple[float, ...] = ()


@dataclass(frozen=True)
class LoopSpec:
    """How `cabledamp diagnose --controller` fits an effect against a closed-loop record.

    ``start`` names the strategy of its starting values (`cabledamp.diagnosis.loop_effects`):
    ``scan`` the values it tries on all fitted keys alike, ``scan_alone`` those tried on one
    key with the others zero, ``samples`` the range (in sample periods) a scanned value must
    lie in, ``options`` the strategy's further numbers.  ``fit`` names how the best start is
    refit ("refit": by least squares with the nominal parameters; "profile": the nominal
    keys refit with the effect's held, then each of its keys refined on ``refine`` factors,
    for an effect not smooth in its parameters).  ``absent`` names the test of "indistinguishable
    from absent" with its ``limit``; ``when`` a condition the record must meet for the effect
    to be tried at all (empty: always), with ``limit`` of the condition in ``when_limit``.
    """

    start: str
    absent: str
    scan: tuple[float, ...] = ()
    scan_alone: tuple[float, ...] = ()
    samples: tuple[float, float] = (0.0, float("inf"))
    options: dict[str, float] = field(default_factory=dict)
    fit: str = "refit"
    refine: tuple[float, ...] = ()
    limit: float = 0.0
    when: str = ""
    when_limit: float = 0.0


@dataclass(frozen=True)
class Effect:
    """One named effect: its parameter-file keys, how it changes the model value, its states,
    and how the discrepancy workflow fits it to an open-loop record (``fit``) and to a
    closed-loop one (``loop``).

    ``switch`` names a boolean key that turns the effect on by itself (``cable_slack``);
    otherwise the effect is on when all its keys are present.  ``states`` gives each state the
    effect adds a unit and a description (the FMU's variables).
    """

    name: str
    keys: tuple[Key, ...]
    apply: Callable[[Model], Model]
    fit: FitSpec
    loop: LoopSpec
    states: dict[str, tuple[str, str]] = field(default_factory=dict)
    switch: str | None = None

    @property
    def key_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys)


# the named effects, in the order they are applied to the model value
EFFECTS: tuple[Effect, ...] = (
    Effect(
        "coulomb_friction",
        (
            Key("tau_c1", "N m", "coulomb_friction: dry-friction torque of drive 1", "nonnegative"),
            Key("tau_c2", "N m", "coulomb_friction: dry-friction torque of drive 2", "nonnegative"),
        ),
        coulomb_friction,
        FitSpec(
            ("tau_c1", "tau_c2"),
            start="friction_columns",
            absent="dry_friction",
            threshold=FIXED_STRUCTURE_THRESHOLD,
            family="one structure, 2 linear parameters (either drive or both)",
            quantity="both friction torques",
            lower={"tau_c1": 0.0, "tau_c2": 0.0},
            scale={"tau_c1": 1e-2, "tau_c2": 1e-2},
        ),
        LoopSpec(
            start="pair_scan",
            absent="torque_below",
            # on both drives alike, and on one drive alone (a drive's friction alone can
            # explain a record that the same torque on both drives spoils), N m
            scan=(2e-3, 4e-3, 7e-3, 1e-2, 1.5e-2, 2e-2, 3e-2),
            scan_alone=(3e-3, 7e-3, 1.5e-2, 3e-2),
            fit="profile",  # dry friction is not smooth in its torque
            refine=(0.6, 0.8, 1.25, 1.6),
            limit=2e-3,  # N m: a torque below this counts as absent
        ),
    ),
    Effect(
        "cable_slack",
        (
            Key(
                "cable_slack",
                "-",
                "cable_slack: 1 = cables cannot push (F_i = max(0, ...))",
                "bool",
            ),
        ),
        cable_slack,
        FitSpec(
            (),
            start="active_set",
            absent="slackens",
            threshold=FIXED_STRUCTURE_THRESHOLD,
            family="one structure, no parameter",
            quantity="cable",
            frees_drive=True,
        ),
        LoopSpec(
            start="switch_on",
            absent="never",
            # the controller keeps the cables taut: tried only where a tension falls below
            # this share of its preload
            when="cables_near_slack",
            when_limit=0.1,
        ),
        switch="cable_slack",
    ),
    Effect(
        "actuator_lag",
        (
            Key("T_a1", "s", "actuator_lag: current-loop time constant of drive 1", "positive"),
            Key("T_a2", "s", "actuator_lag: current-loop time constant of drive 2", "positive"),
        ),
        actuator_lag,
        FitSpec(
            ("T_a1", "T_a2"),
            start="lag_scan",
            absent="time_constant",
            threshold=FIXED_STRUCTURE_THRESHOLD,
            family="a time constant per drive (scan 0-20 ms)",
            quantity="current-loop lag",
            per_drive=("T_a1", "T_a2"),
            upper={"T_a1": 0.05, "T_a2": 0.05},
            lower_samples={"T_a1": 0.6, "T_a2": 0.6},
            scale={"T_a1": 1e-3, "T_a2": 1e-3},
        ),
        LoopSpec(
            start="shared_scan",
            absent="below_samples",
            scan=(1e-3, 2e-3, 4e-3, 8e-3),  # s
            samples=(0.6, float("inf")),
            limit=0.5,
        ),
        states={
            "M_1lag": ("N m", "actuator_lag: torque of drive 1 behind the current-loop lag"),
            "M_2lag": ("N m", "actuator_lag: torque of drive 2 behind the current-loop lag"),
        },
    ),
    Effect(
        "measurement_delay",
        (Key("tau_d", "s", "measurement_delay: delay of the recorded x_n", "nonnegative"),),
        measurement_delay,
        FitSpec(
            ("tau_d",),
            start="delay_scan",
            absent="delay",
            threshold=SCANNED_FAMILY_THRESHOLD,
            family="a continuum of delays (scan 0-20 ms)",
            quantity="delay",
            lower={"tau_d": 0.0},
            upper={"tau_d": 0.05},
            scale={"tau_d": 1e-3},
        ),
        LoopSpec(
            start="shared_scan",
            absent="below_samples",
            scan=(1e-3, 2e-3, 4e-3, 8e-3, 16e-3),  # s
            samples=(0.0, 24.0),
            limit=0.5,
        ),
    ),
    Effect(
        "second_beam_mode",
        (
            Key("m_2", "kg", "second_beam_mode: modal mass of the second bending mode", "positive"),
            Key("k_2", "N/m", "second_beam_mode: modal stiffness of the second mode", "positive"),
            Key(
                "b_2", "N s/m", "second_beam_mode: modal damping of the second mode", "nonnegative"
            ),
        ),
        second_beam_mode,
        FitSpec(
            ("m_2", "f_2", "zeta_2"),
            start="mode_scan",
            absent="significant_mass",
            threshold=SCANNED_FAMILY_THRESHOLD,
            family="a continuum of mode frequencies (scan to 0.4 fs), 3 parameters",
            quantity="modal mass",
            # Eq. (10)'s m assumes one mode: with a second one the tip's mass is refit, the
            # static stiffness k (Eq. (11)) and the damping b stay
            also_free=("m",),
            lower={"m_2": 1e-3, "zeta_2": 2e-3},
            upper={"zeta_2": 0.25},
            frequency_span={"f_2": (1.5, 0.4)},
            scale={"m_2": 0.1, "zeta_2": 0.05},
        ),
        LoopSpec(
            start="mode_scan",
            absent="modal_mass_in_band",
            # frequencies log-spaced inside the record's band up to f_max_hz, a modal mass of
            # mass_ratio times the tip's, damping ratio zeta
            options={"n": 5, "f_max_hz": 150.0, "mass_ratio": 0.1, "zeta": 0.03},
        ),
        states={
            "q_2": ("m", "second_beam_mode: coordinate of the second modal mass"),
            "qd_2": ("m/s", "second_beam_mode: velocity of the second modal mass"),
        },
    ),
)

EFFECT_NAMES: tuple[str, ...] = tuple(e.name for e in EFFECTS)
EFFECT_KEYS: dict[str, tuple[str, ...]] = {e.name: e.key_names for e in EFFECTS}
EFFECT_PARAMETER_KEYS: tuple[Key, ...] = tuple(k for e in EFFECTS for k in e.keys)
APPLY: dict[str, Callable[[Model], Model]] = {e.name: e.apply for e in EFFECTS}
FIT: dict[str, FitSpec] = {e.name: e.fit for e in EFFECTS}
LOOP: dict[str, LoopSpec] = {e.name: e.loop for e in EFFECTS}
STATE_INFO: dict[str, tuple[str, str]] = {n: info for e in EFFECTS for n, info in e.states.items()}


def active_effects(params: dict[str, float], source: str = "<parameters>") -> tuple[str, ...]:
    """The effects switched on by a parameter set (all of an effect's keys, or none)."""
    on = []
    for effect in EFFECTS:
        keys = effect.key_names
        if effect.switch is not None:
            if params.get(effect.switch, 0.0):
                on.append(effect.name)
            continue
        present = [key for key in keys if key in params]
        if present and len(present) < len(keys):
            missing = next(key for key in keys if key not in params)
            raise InputError(source, missing, f"{effect.name} needs all of {', '.join(keys)}")
        if present:
            on.append(effect.name)
    return tuple(on)


_TERM_VARS = {
    "x_n": s.x_n,
    "xd_n": s.xd_n,
    "phi1": s.phi1,
    "phi2": s.phi2,
    "phid1": s.phid1,
    "phid2": s.phid2,
    "i1": s.i1,
    "i2": s.i2,
}
_TERM_COORD = {"beam": s.x_n, "drive1": s.phi1, "drive2": s.phi2}


def term_basis(key: str) -> tuple[sp.Symbol | None, sp.Expr]:
    """The coordinate and the basis function a discovered-term key names (`TERM_KEY`); the
    coordinate is None for a term of the x_n measurement (``term_measurement__...``)."""
    m = MEASUREMENT_TERM_KEY.match(key)
    if m is not None:
        basis = {"x_n": s.x_n, "pow2_x_n": s.x_n**2, "pow3_x_n": s.x_n**3}
        return None, basis.get(m.group(1), sp.Integer(1))
    m = EQUATION_TERM_KEY.match(key)
    if m is None:
        raise InputError("<parameters>", key, "not a discovered-term key (term_<eq>__<basis>)")
    eq, unary, periodic, n, var = m.groups()
    v = _TERM_VARS[var]
    if unary == "abs":
        f = v * sp.Abs(v)
    elif unary == "pow2":
        f = v**2
    elif unary == "pow3":
        f = v**3
    elif unary == "sign":
        f = sp.sign(v)
    elif periodic is not None:
        f = {"sin": sp.sin, "cos": sp.cos, "tanh": sp.tanh}[periodic](int(n) * v)
    else:
        f = v
    return _TERM_COORD[eq], f


def discovered_terms(model: Model, keys: tuple[str, ...] | list[str]) -> Model:
    """Generic terms found by `cabledamp diagnose`: coefficient (the key's value) times a basis
    function of a state or input, added to the generalized force of one equation of Eq. (1),
    or times a basis function of x_n (or 1), added to the recorded x_n (the output map)."""
    terms, params, names = list(model.terms), list(model.params), list(model.effects)
    recorded = model.recorded_x_n
    for key in sorted(keys):
        coord, f = term_basis(key)
        c = sp.Symbol(key, real=True)
        if coord is None:
            recorded = recorded + c * f
        else:
            terms.append(Term(f"discovered_{key}", coord, c * f))
        params.append(c)
        names.append(key)
    return model.with_changes(
        terms=tuple(terms), params=tuple(params), effects=tuple(names), recorded_x_n=recorded
    )


def with_effects(model: Model, names: tuple[str, ...] | list[str]) -> Model:
    """Apply named effects in the documented order, then discovered terms (``term_...``).

    One shared value per model and effects (cached), so numeric functions built on it are too.
    """
    named = tuple(name for name in EFFECT_NAMES if name in names)
    keys = tuple(sorted(n for n in names if TERM_KEY.match(n)))
    return _with_effects(model, named, keys)


@functools.lru_cache(maxsize=64)
def _with_effects(model: Model, names: tuple[str, ...], term_keys: tuple[str, ...]) -> Model:
    for name in names:
        model = APPLY[name](model)
        model = model.with_changes(effects=model.effects + (name,))
    return discovered_terms(model, term_keys) if term_keys else model


def build_model(params: dict[str, float] | None = None) -> Model:
    """The model for a parameter set: Eqs. (1)-(6) plus the effects its keys switch on and the
    discovered terms it holds."""
    model = paper_model()
    if params is None:
        return model
    terms = tuple(k for k in params if TERM_KEY.match(k))
    return with_effects(model, active_effects(params) + terms)


def param_values(model: Model, params: dict[str, float]) -> list[float]:
    """Numeric values of `model.params` (base keys, then effect keys) from a parameter set."""
    return [float(params[str(sym)]) for sym in model.params]
