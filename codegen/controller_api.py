"""What the controller-only header ``cabledamp_controller.h`` states: the design's limits, fault
thresholds, operating point and state layout as C macros, and the indices its API functions
(fault reset, hand-over) address the state by.

Every number comes from the design's `ControllerInfo`; nothing is retyped here.
"""

from __future__ import annotations

from typing import Any

from cabledamp.codegen.sources import c_double
from cabledamp.core.controller_info import COUNTER_FIELDS, FAULT_COUNT_CAP
from cabledamp.numerics.controller_functions import ControllerFunction

# the fault thresholds of `ControllerInfo.fault_limits`, with their unit and meaning
FAULT_LIMIT_TEXT: dict[str, str] = {
    "x_n_range": "m, |x_n - y_op| above this is out of range",
    "phi_range": "rad, |phi_i - y_op| above this is out of range",
    "x_range": "m, |x| above this is out of range",
    "x_n_gate": "m, a tracker jump against the prediction above this is a fault",
    "reacquire": "faulty samples in a row after which a lasting tracker offset is accepted",
    "motion_steps": "reading steps the model must see a sensor move before stuck or frozen",
    "motion_sigmas": "noise sigmas beyond those steps",
    "dwell_time": "s, a reading unchanged for less is never stuck or frozen",
    "dwell_noisy": "s, the same for a sensor whose noise is at least its step",
    "dwell_x_n": "samples the tracker reading must stay unchanged before it can be frozen",
    "dwell_phi1": "samples encoder 1's reading must stay unchanged before it can be stuck",
    "dwell_phi2": "samples encoder 2's reading must stay unchanged before it can be stuck",
    "same_x_n": "m, a tracker change below this is an unchanged reading (half a step)",
    "same_phi1": "rad, an encoder-1 change below this is an unchanged reading",
    "same_phi2": "rad, an encoder-2 change below this is an unchanged reading",
    "stuck_travel1": "m, tip-estimate travel since encoder 1 last changed that makes it stuck",
    "stuck_travel2": "m, tip-estimate travel since encoder 2 last changed that makes it stuck",
    "frozen_dphi1": "rad, encoder-1 travel since the tracker last changed that makes it frozen",
    "frozen_dphi2": "rad, encoder-2 travel since the tracker last changed that makes it frozen",
    "settle_decay": "observer error fraction the hold after an outage waits for",
    "outage_full": "faulty samples after which the feedback returns from the full hold",
    "ramp_holds": "holds the ramp back to feedback lasts",
}

Y_UNITS: tuple[tuple[str, str], ...] = (
    ("X_N", "m"),
    ("PHI1", "rad"),
    ("PHI2", "rad"),
    ("X", "m"),
)


def _value(text: str) -> str:
    """A macro body that stays one number in any expression (a negative one in parentheses)."""
    return f"({text})" if text.startswith("-") else text


# the fault limits that count samples: integer macros
COUNT_LIMITS: tuple[str, ...] = (
    "reacquire",
    "dwell_x_n",
    "dwell_phi1",
    "dwell_phi2",
    "outage_full",
    "ramp_holds",
)

# the stack of one update measured per target: benchmarks/results/targets.md
# (benchmarks/bench_targets.py, -O2, arm-none-eabi-gcc 12.2.1; -fstack-usage of the step's
# call chain); tests/test_controller_lib.py checks the table against that file
MEASURED_STACK: tuple[tuple[str, str, int], ...] = (
    ("x86-64", "double", 3008),
    ("Cortex-M4F", "single", 360),
    ("Cortex-M4F", "double", 752),
    ("Cortex-M7", "double", 3792),
)


def _macro(name: str, prefix: str = "cabledamp") -> str:
    return f"{prefix.upper()}_{name.upper()}"


def _count(v: float) -> str:
    """A whole number of samples as a C integer constant."""
    if v != int(v):
        raise ValueError(f"a count of samples must be a whole number, got {v!r}")
    return str(int(v))


def limit_macros(ctrl: ControllerFunction, prefix: str = "cabledamp") -> list[tuple[str, str, str]]:
    """(macro, value, comment) of the current limits, the preload and the operating point."""
    info = ctrl.info
    out = [
        ("CABLEDAMP_I_MAX", c_double(info.i_max), "A, |i_1|, |i_2| at most this"),
        ("CABLEDAMP_I1_FLOOR", c_double(info.i1_floor), "A, i_1 at least this (cable 1 taut)"),
        (
            "CABLEDAMP_I2_CEILING",
            c_double(info.i2_ceiling),
            "A, i_2 at most this (cable 2 taut; drive 2 pulls with negative current)",
        ),
        ("CABLEDAMP_I1_PRE", c_double(info.u_pre[0]), "A, preload current of drive 1"),
        ("CABLEDAMP_I2_PRE", c_double(info.u_pre[1]), "A, preload current of drive 2"),
        ("CABLEDAMP_F_PRE", c_double(info.F_pre), "N, cable preload"),
    ]
    for (name, unit), v in zip(Y_UNITS, info.y_op, strict=True):
        out.append((f"CABLEDAMP_Y_OP_{name}", c_double(v), f"{unit}, y at the operating point"))
    return [(_renamed(name, prefix), _value(v), text) for name, v, text in out]


def _renamed(name: str, prefix: str) -> str:
    return prefix.upper() + name[len("CABLEDAMP") :]


def fault_macros(ctrl: ControllerFunction, prefix: str = "cabledamp") -> list[tuple[str, str, str]]:
    """(macro, value, comment) of the fault thresholds, the jump gates and the recovery;
    counts of samples as integers."""
    info = ctrl.info
    rec = info.recovery
    out = [
        (
            _macro(f"fault_{k}", prefix),
            _count(v) if k in COUNT_LIMITS else c_double(v),
            FAULT_LIMIT_TEXT.get(k, ""),
        )
        for k, v in sorted(info.fault_limits.items())
    ]
    P = prefix.upper()
    out += [
        (f"{P}_FAULT_PHI1_GATE", c_double(info.phi_gate[0]), "rad, x_n_gate / r_1"),
        (f"{P}_FAULT_PHI2_GATE", c_double(info.phi_gate[1]), "rad, x_n_gate / r_2"),
        (f"{P}_FAULT_COUNT_CAP", str(FAULT_COUNT_CAP), "s[n_faults] stops here (exact in float)"),
        (f"{P}_RECOVERY_HOLD", str(rec.hold), "samples at the preload after an outage"),
        (f"{P}_RECOVERY_RAMP", str(rec.ramp), "samples over which the feedback returns"),
        (f"{P}_RECOVERY_UNIT", str(rec.unit), "counts of recover per sample"),
        (f"{P}_RECOVERY_CAP", str(rec.cap), "recover at full feedback (ramp samples)"),
        (f"{P}_RECOVERY_FLOOR", str(rec.floor), "the lowest recover (hold samples ahead)"),
        (f"{P}_RECOVERY_DROP", str(rec.drop_units), "fall of recover per faulty sample"),
    ]
    return [(name, _value(v), text) for name, v, text in out]


def work_sizes(ctrl: ControllerFunction) -> dict[str, int]:
    """CasADi's work sizes of the generated step (arg, res, iw, w)."""
    fn = ctrl.step_fault if ctrl.step_fault is not None else ctrl.step
    return {"arg": fn.sz_arg(), "res": fn.sz_res(), "iw": fn.sz_iw(), "w": fn.sz_w()}


def controller_api_context(ctrl: ControllerFunction, prefix: str = "cabledamp") -> dict[str, Any]:
    """Template values of ``cabledamp_controller.h`` and ``cabledamp_controller.c``."""
    info = ctrl.info
    layout = info.layout
    bits = sorted(info.fault_bits.items(), key=lambda kv: kv[1])
    return {
        "limit_macros": limit_macros(ctrl, prefix),
        "fault_macros": fault_macros(ctrl, prefix),
        "fault_bit_macros": [(_macro(f"fault_{k}", prefix), str(v)) for k, v in bits],
        "layout_macros": [(_macro(f"s_{n}", prefix), i) for i, n in enumerate(layout.names)],
        "s_names": list(layout.names),
        "int_states": [(n, _macro(f"s_{n}", prefix)) for n in COUNTER_FIELDS],
        "has_way": layout.n_delay > 0,
        "n_way": 2 * layout.n_delay,
        "handover_samples": info.recovery.ramp,
        "work": work_sizes(ctrl),
        "y_index_macros": [(_macro(f"y_{n}", prefix), i) for i, (n, _) in enumerate(Y_UNITS)],
        "u_index_macros": [(_macro("u_i1", prefix), 0), (_macro("u_i2", prefix), 1)],
        "measured_stack": MEASURED_STACK,
    }
