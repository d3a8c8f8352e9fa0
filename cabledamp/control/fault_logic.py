"""Step 6 of the embedded design: the fault tests and the return to feedback, as sympy.

A sample is a fault when a measurement is not finite or out of range, when an innovation
jumps beyond its gate, when an encoder is stuck, or when the tracker stopped updating
(`FAULT_LIMITS`; stuck and frozen judged against the sensors' resolution, `ResolutionLimits`).
Every test is a condition on plain expressions of y and s written so that
NaN makes it false (``|v| < bound``), and every choice a `Piecewise` with its conditions in
order and no negation (sympy would rewrite ``not (|v| < b)`` as ``|v| >= b``, false for NaN
too); CasADi's if_else carries them into the C.  After a fault the feedback returns through
`Recovery`: held at the preload while the observer's error decays, then ramped in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.control.quiet_design import DriveTipRatio
from cabledamp.core.controller_info import FAULT_COUNT_CAP, Recovery

FAULT_LIMITS: dict[str, float] = {
    "x_n_range": 0.02,  # m, largest |x_n - x_n_op| taken as a valid tracker reading
    "phi_range": 3.0,  # rad, largest |phi_i - phi_i_op| taken as a valid encoder reading
    "x_range": 1.0,  # m, largest |x| taken as a valid cart position
    "x_n_gate": 3e-3,  # m, largest tracker innovation in one sample, and largest encoder
    # innovation as cable length r_i * phi_i (beyond: a jump)
    "reacquire": 50.0,  # consecutive faulty samples after which the jump gate opens
    "motion_steps": 3.0,  # reading steps a sensor must have moved, by the model, before an
    # unchanged reading counts as stuck or frozen (`ResolutionLimits`)
    "motion_sigmas": 8.0,  # and this many sigmas of the reading and estimate errors beyond
    "dwell_time": 0.025,  # s, a reading unchanged for less is never stuck or frozen: a live
    # reading dwells at a turning point while the tip, out of phase, moves on; at the
    # frequencies where that travel is large the dwell is short (`ResolutionLimits`)
    "dwell_noisy": 0.005,  # s, the same for a sensor whose noise is at least its step (a live
    # one rarely repeats its reading)
    "settle_decay": 0.05,  # after a long outage, feedback returns once the observer's slowest
    # mode has decayed to this fraction (hold), then ramps in over as many samples again
    "outage_full": 10.0,  # faulty samples in a row after which the whole hold and ramp apply
    "ramp_holds": 3.0,  # the ramp back to feedback lasts this many holds: a beam that rang
    # while the feedback was off is caught over about a quarter of its period, not in one step
}
FAULT_BITS: dict[str, int] = {"range": 1, "jump": 2, "stuck": 4, "frozen": 8}

ONE, ZERO = sp.Float(1.0), sp.Float(0.0)
# the unchanged-samples count of an encoder found stuck: it stays stuck until its reading changes
STUCK_LATCH = 1e9


@dataclass(frozen=True)
class ResolutionLimits:
    """When an unchanged reading is a stuck encoder or a frozen tracker, for these sensors.

    A reading is unchanged while it differs from the last changed one by less than half its
    step (``same_*``; continuous sensors: 1e-12).  Encoder i is stuck when its reading stayed
    unchanged while the tip estimate travelled ``stuck_travel[i]`` from where it was at the
    reading's last change: the drive moves at least G_min,i (the smallest |phi_i / x_n| of the
    loop with and without feedback over 0.5-20 Hz) times the tip's travel, so that travel means
    ``motion_steps`` counts and ``motion_sigmas`` of the encoder's noise, plus as many sigmas of
    the tip estimate's error.  The tracker is frozen when its reading stayed unchanged while an
    encoder's reading moved ``frozen_dphi[i]``: G_max,i times ``motion_steps`` tracker steps and
    its noise's sigmas, plus two counts and the encoder's noise.

    Both tests wait until the reading has been unchanged for ``dwell`` samples: a live reading
    dwells within half a step of a turning point, and an out-of-phase signal moves on meanwhile,
    most at high frequencies where the dwell is short.
    """

    same_x_n: float  # m
    same_phi: tuple[float, float]  # rad
    stuck_travel: tuple[float, float]  # m of tip-estimate travel
    frozen_dphi: tuple[float, float]  # rad of encoder-reading travel
    dwell: tuple[float, float, float]  # samples a reading of [x_n, phi1, phi2] must stay
    # unchanged before it can be frozen or stuck

    def as_limits(self) -> dict[str, float]:
        """The thresholds as named fault limits."""
        return {
            "same_x_n": self.same_x_n,
            "same_phi1": self.same_phi[0],
            "same_phi2": self.same_phi[1],
            "stuck_travel1": self.stuck_travel[0],
            "stuck_travel2": self.stuck_travel[1],
            "frozen_dphi1": self.frozen_dphi[0],
            "frozen_dphi2": self.frozen_dphi[1],
            "dwell_x_n": self.dwell[0],
            "dwell_phi1": self.dwell[1],
            "dwell_phi2": self.dwell[2],
        }


def _dwell(step: float, noise: float, Ts: float) -> float:
    """Samples a reading must stay unchanged: ``dwell_noisy`` when the noise is at least the
    step (or the sensor is continuous), else ``dwell_time``."""
    t = FAULT_LIMITS["dwell_noisy"] if noise >= step else FAULT_LIMITS["dwell_time"]
    return float(max(1, int(np.ceil(t / Ts - 1e-9))))


def resolution_limits(
    steps: tuple[float, float, float],
    noise: tuple[float, float, float],
    ratio: tuple[DriveTipRatio, DriveTipRatio],
    sigma_tip_estimate: float,
    Ts: float,
) -> ResolutionLimits:
    """The thresholds for sensor ``steps`` and ``noise`` of [x_n, phi1, phi2] (0: continuous),
    the drive-to-tip ratios (`DriveTipRatio` of each drive), the tip
    estimate's error [m] and the sample time [s]."""
    L = FAULT_LIMITS
    n, k = L["motion_steps"], L["motion_sigmas"]
    same = [max(1e-12, 0.5 * q) for q in steps]
    tip = n * steps[0] + k * noise[0]
    travel, dphi = [], []
    for i in (1, 2):
        g = ratio[i - 1]
        enc = n * steps[i] + k * noise[i]
        travel.append(enc / max(g.g_min, 1e-9) + k * sigma_tip_estimate)
        dphi.append(g.g_max * tip + 2.0 * steps[i] + k * noise[i])
    return ResolutionLimits(
        same[0],
        (same[1], same[2]),
        (travel[0], travel[1]),
        (dphi[0], dphi[1]),
        (
            _dwell(steps[0], noise[0], Ts),
            _dwell(steps[1], noise[1], Ts),
            _dwell(steps[2], noise[2], Ts),
        ),
    )


def recovery_schedule(observer_poles: np.ndarray, limits: dict[str, float]) -> Recovery:
    """Hold until the slowest observer mode has decayed to ``settle_decay``, then ramp over
    ``ramp_holds`` times as long; ``outage_full`` faults in a row cost the whole hold and ramp."""
    rho = float(np.max(np.abs(observer_poles)))
    hold = max(1, int(np.ceil(np.log(limits["settle_decay"]) / np.log(rho))))
    ramp = int(limits["ramp_holds"]) * hold
    unit = int(limits["outage_full"])  # a drop of (ramp + hold) / outage_full samples, as counts
    return Recovery(hold=hold, ramp=ramp, drop_units=ramp + hold, unit=unit)


def _small(expr: sp.Expr, bound: float) -> sp.Basic:
    """|expr| < bound: false for NaN and +-inf."""
    return sp.Abs(expr) < sp.Float(bound)


@dataclass(frozen=True)
class FaultInputs:
    """What the tests look at: the raw measurement, the named states, the innovations."""

    y: tuple[sp.Symbol, ...]  # raw [x_n, phi1, phi2, x]
    states: dict[str, sp.Symbol]  # the internal state by name (`StateLayout.names`)
    tip_estimate: sp.Expr  # the estimated tip position deviation (zhat of x_n)
    innovation: tuple[sp.Expr, sp.Expr, sp.Expr]  # y - prediction, [x_n, phi1, phi2]
    y_op: tuple[float, float, float]  # [x_n, phi1, phi2] at the operating point
    phi_gate: tuple[float, float]  # encoder jump gates [rad]
    resolution: ResolutionLimits


@dataclass(frozen=True)
class FaultLogic:
    """The fault conditions of one sample and the next values of the fault states."""

    range_ok: sp.Basic  # every measurement finite and in range
    valid: sp.Basic  # in range and no jump
    stuck: sp.Basic  # the tracker frozen: the sample is a fault
    reset: sp.Basic  # after ``reacquire`` faults in a row, a sample still beyond the gate:
    # restart the estimate from it
    stuck_encoder: tuple[sp.Basic, sp.Basic]  # encoder 1, 2 stuck: left out of the update
    flag: sp.Expr  # sum of `FAULT_BITS` of this sample
    next_states: dict[str, sp.Expr]  # phi_prev, xn_at_phi, x_n_prev, phi_at_xn

    def pick(
        self,
        ok: sp.Expr,
        faulty: sp.Expr,
        without: tuple[sp.Expr, sp.Expr, sp.Expr] | None = None,
        reset: sp.Expr | None = None,
    ) -> sp.Expr:
        """``ok`` on a valid sample, ``faulty`` on a fault (NaN-safe order, no negation);
        ``without`` = (encoder 1 stuck, encoder 2 stuck, both) on a valid sample with those
        encoders stuck, ``reset`` on the valid sample that ends a long run of faults."""
        pieces = [(faulty, self.stuck)]
        if reset is not None:
            pieces.append((reset, self.reset))
        if without is not None:
            s1, s2 = self.stuck_encoder
            pieces += [
                (without[2], sp.And(self.valid, s1, s2)),
                (without[0], sp.And(self.valid, s1)),
                (without[1], sp.And(self.valid, s2)),
            ]
        pieces += [(ok, self.valid), (faulty, True)]
        return sp.Piecewise(*pieces)


def _first(f: FaultInputs) -> sp.Basic:
    """The sample that starts the controller: every reading counts as changed there."""
    return f.states["started"] < sp.Float(0.5)


def _running(f: FaultInputs) -> sp.Basic:
    """A sample after the first (NaN-safe, no negation)."""
    return f.states["started"] >= sp.Float(0.5)


def _changed_reading(f: FaultInputs, j: int, range_ok: sp.Basic) -> sp.Expr:
    """The reading of channel j at its last change by half a step or more, or at the first
    sample (valid samples)."""
    prev = f.states[("x_n_prev", "phi1_prev", "phi2_prev")[j]]
    eps = f.resolution.same_x_n if j == 0 else f.resolution.same_phi[j - 1]
    moved = sp.And(range_ok, sp.Or(sp.Abs(f.y[j] - prev) >= sp.Float(eps), _first(f)))
    return sp.Piecewise((f.y[j], moved), (prev, True))


def _stuck_encoders(
    f: FaultInputs, range_ok: sp.Basic
) -> tuple[list[sp.Expr], list[sp.Expr], list[sp.Basic]]:
    """The tip estimate at each encoder reading's last change, and whether the tip has since
    travelled so far that the unchanged reading is stuck (`ResolutionLimits`); the samples
    each reading has stayed unchanged.  Only samples with every reading valid count: during a
    dropout the tip estimate is a prediction."""
    st, res = f.states, f.resolution
    at_change, counts, bad = [], [], []
    for i in (1, 2):
        same = _small(f.y[i] - st[f"phi{i}_prev"], res.same_phi[i - 1])
        ref = st[f"xn_at_phi{i}"]
        kept = sp.And(range_ok, same, _running(f))  # a fault or the first sample: afresh
        at_change.append(sp.Piecewise((ref, kept), (f.tip_estimate, True)))
        travel = sp.Abs(f.tip_estimate - ref) >= sp.Float(res.stuck_travel[i - 1])
        count = st[f"same{i}"]
        latched = count >= sp.Float(STUCK_LATCH)  # stuck until the reading changes
        stuck = sp.And(kept, sp.Or(sp.And(travel, count + ONE >= sp.Float(res.dwell[i])), latched))
        counts.append(
            sp.Piecewise((sp.Float(STUCK_LATCH), stuck), (count + ONE, kept), (ZERO, True))
        )
        bad.append(stuck)
    return at_change, counts, bad


def _frozen_tracker(f: FaultInputs, range_ok: sp.Basic) -> tuple[list[sp.Expr], sp.Expr, sp.Basic]:
    """The encoder readings at the tracker reading's last change, and whether an encoder has
    since moved so far that the unchanged tracker reading is frozen (`ResolutionLimits`); the
    samples the reading has stayed unchanged."""
    st, res = f.states, f.resolution
    same_x = sp.And(_small(f.y[0] - st["x_n_prev"], res.same_x_n), _running(f))
    changed = sp.And(
        range_ok, sp.Or(sp.Abs(f.y[0] - st["x_n_prev"]) >= sp.Float(res.same_x_n), _first(f))
    )
    at_change = [sp.Piecewise((f.y[i], changed), (st[f"phi{i}_at_xn"], True)) for i in (1, 2)]
    moved = sp.Or(
        *(sp.Abs(f.y[i] - st[f"phi{i}_at_xn"]) >= sp.Float(res.frozen_dphi[i - 1]) for i in (1, 2))
    )
    count = sp.Piecewise((st["same_x_n"] + ONE, same_x), (ZERO, True))
    bad = sp.And(range_ok, same_x, moved, st["same_x_n"] + ONE >= sp.Float(res.dwell[0]))
    return at_change, count, bad


def fault_logic(f: FaultInputs) -> FaultLogic:
    """Range, jump (no test at the first sample, which sets the references), stuck encoder
    and frozen tracker; the flag and the next fault states."""
    L, st = FAULT_LIMITS, f.states
    range_ok = sp.And(
        _small(f.y[0] - sp.Float(f.y_op[0]), L["x_n_range"]),
        _small(f.y[1] - sp.Float(f.y_op[1]), L["phi_range"]),
        _small(f.y[2] - sp.Float(f.y_op[2]), L["phi_range"]),
        _small(f.y[3], L["x_range"]),
    )
    e0, e1, e2 = f.innovation
    jump_ok = sp.Or(
        sp.And(_small(e0, L["x_n_gate"]), _small(e1, f.phi_gate[0]), _small(e2, f.phi_gate[1])),
        st["n_consec"] >= sp.Float(L["reacquire"]),
        st["started"] < sp.Float(0.5),
    )
    # an innovation beyond its gate (the values are finite where range_ok holds)
    beyond = sp.Or(
        sp.Abs(e0) >= sp.Float(L["x_n_gate"]),
        sp.Abs(e1) >= sp.Float(f.phi_gate[0]),
        sp.Abs(e2) >= sp.Float(f.phi_gate[1]),
    )
    xn_at_phi, same_phi, stuck_bad = _stuck_encoders(f, range_ok)
    phi_at_xn, same_x_n, frozen_bad = _frozen_tracker(f, range_ok)
    stuck_enc = sp.Or(*stuck_bad)
    flag = (
        FAULT_BITS["range"] * sp.Piecewise((ZERO, range_ok), (ONE, True))
        + FAULT_BITS["jump"] * sp.Piecewise((ZERO, jump_ok), (ONE, range_ok), (ZERO, True))
        + FAULT_BITS["stuck"] * sp.Piecewise((ONE, stuck_enc), (ZERO, True))
        + FAULT_BITS["frozen"] * sp.Piecewise((ONE, frozen_bad), (ZERO, True))
    )
    next_states = {
        "phi1_prev": _changed_reading(f, 1, range_ok),
        "phi2_prev": _changed_reading(f, 2, range_ok),
        "xn_at_phi1": xn_at_phi[0],
        "xn_at_phi2": xn_at_phi[1],
        "x_n_prev": _changed_reading(f, 0, range_ok),
        "phi1_at_xn": phi_at_xn[0],
        "phi2_at_xn": phi_at_xn[1],
        "same1": same_phi[0],
        "same2": same_phi[1],
        "same_x_n": same_x_n,
    }
    return FaultLogic(
        range_ok=range_ok,
        valid=sp.And(range_ok, jump_ok),
        reset=sp.And(range_ok, st["n_consec"] >= sp.Float(L["reacquire"]), beyond),
        stuck=frozen_bad,
        stuck_encoder=(stuck_bad[0], stuck_bad[1]),
        flag=flag,
        next_states=next_states,
    )


def fault_count(n_faults: sp.Symbol, bad: sp.Expr) -> sp.Expr:
    """The faulty samples so far, stopping at `FAULT_COUNT_CAP` (exact in float)."""
    return sp.Min(n_faults + bad, sp.Float(FAULT_COUNT_CAP))


def feedback_share(recover: sp.Symbol, rec: Recovery) -> sp.Expr:
    """The feedback's share after a fault, recover / ramp clipped to [0, 1] (the full share
    a branch of its own: the running loop's linearization does not see it)."""
    cap = sp.Float(rec.cap)
    return sp.Piecewise((ONE, recover >= cap), (sp.Max(recover / cap, ZERO), True))


def fault_recover(recover: sp.Symbol, rec: Recovery) -> sp.Expr:
    """``recover`` after a faulty sample: down by ``drop_units``, to the floor at the lowest."""
    return sp.Max(recover - sp.Float(rec.drop_units), sp.Float(rec.floor))


def recover_next(logic: FaultLogic, recover: sp.Symbol, rec: Recovery) -> sp.Expr:
    """Up by one sample per valid sample to the ramp's end, down by ``drop_units`` per fault
    to the floor (whole counts: exact in float)."""
    up = sp.Min(recover + sp.Float(rec.unit), sp.Float(rec.cap))
    return logic.pick(up, fault_recover(recover, rec))
