"""The parameter file (one flat TOML table, the paper's symbols, SI units).

`PARAMETER_KEYS` is the table of base keys in its order; that order is also the order of the
parameter vector ``p`` of the generated C (``cabledamp_plant_ode``).  `CONTROLLER_KEYS` are the
embedded controller's settings (defaults apply when absent).  The keys of the named effects
belong to the effects' records (`cabledamp.derivation.effects`); the functions here take the
optional keys they accept as an argument, and `cabledamp.derivation.parameters` binds them.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from cabledamp.core.errors import InputError


@dataclass(frozen=True)
class Key:
    """One parameter-file key: its unit, meaning and physical constraint."""

    name: str
    unit: str
    meaning: str
    constraint: str  # "positive", "nonnegative", "finite", "bool" or "counts" (whole, >= 0)


PARAMETER_KEYS: tuple[Key, ...] = (
    Key("m", "kg", "beam equivalent mass (Eq. 13)", "positive"),
    Key("k", "N/m", "beam stiffness (Eq. 11)", "positive"),
    Key("b", "N s/m", "beam damping (Eq. 13)", "nonnegative"),
    Key("k_L", "N", "cable stiffness per unit length, F = k_L/L xi (Eq. 2)", "positive"),
    Key("b_L", "N s", "cable damping per unit length (Eq. 2)", "nonnegative"),
    Key("I_1", "kg m^2", "rotor inertia of drive 1 (Eq. 1)", "positive"),
    Key("I_2", "kg m^2", "rotor inertia of drive 2 (Eq. 1)", "positive"),
    Key("b_M1", "N m s", "bearing damping of drive 1 (Eq. 1)", "nonnegative"),
    Key("b_M2", "N m s", "bearing damping of drive 2 (Eq. 1)", "nonnegative"),
    Key("k_t1", "N m/A", "current constant of drive 1 (Eq. 6)", "positive"),
    Key("k_t2", "N m/A", "current constant of drive 2 (Eq. 6)", "positive"),
    Key("r", "m", "radius of the beam-tip cable pulley (Eq. 3)", "positive"),
    Key("r_1", "m", "radius of the drive-1 cable pulley (Eq. 3)", "positive"),
    Key("r_2", "m", "radius of the drive-2 cable pulley (Eq. 3)", "positive"),
    Key("y_n", "m", "height of the beam tip (Eq. 4)", "finite"),
    Key("y_1", "m", "height of the drive-1 pulley centre (Eq. 4)", "finite"),
    Key("y_2", "m", "height of the drive-2 pulley centre (Eq. 4)", "finite"),
    Key("dx_1", "m", "drive-1 pulley centre at x = -dx_1 (Eq. 4)", "positive"),
    Key("dx_2", "m", "drive-2 pulley centre at x = +dx_2 (Eq. 4)", "positive"),
)

PARAMETER_NAMES: tuple[str, ...] = tuple(k.name for k in PARAMETER_KEYS)

# controller / embedded-code settings (defaults apply when absent)
CONTROLLER_KEYS: tuple[Key, ...] = (
    Key("Ts", "s", "controller sample time (default 1e-3)", "positive"),
    Key("i_max", "A", "drive current limit (default 10)", "positive"),
    Key("F_pre", "N", "cable preload tension at the operating point (default 20)", "positive"),
    Key("F_min", "N", "floor on the commanded cable tension (default 2)", "nonnegative"),
    Key(
        "n_delay",
        "samples",
        "computation and I/O delay to the drives (whole, default 1)",
        "nonnegative",
    ),
    # all four or none: the embedded controller placed at these torque-mode poles (Sec. 4's
    # design path, the delay compensated by prediction) instead of the default LQG design
    Key("design_f1", "Hz", "embedded pole placement: 1st pole frequency (absent: LQG)", "positive"),
    Key("design_f2", "Hz", "embedded pole placement: 2nd pole frequency", "positive"),
    Key("design_f3", "Hz", "embedded pole placement: 3rd pole frequency", "positive"),
    Key("design_zeta", "-", "embedded pole placement: damping ratio, 0 < zeta < 1", "positive"),
    # the stand's sensors (cabledamp.core.sensors): the embedded controller is designed for them
    # and the simulated records read through them
    Key("enc_counts_1", "counts/rev", "drive-1 angle resolution (0: continuous)", "counts"),
    Key("enc_counts_2", "counts/rev", "drive-2 angle resolution (0: continuous)", "counts"),
    Key("sigma_phi", "rad", "drive-angle noise besides its quantization, 1 sigma", "nonnegative"),
    Key("sigma_xn", "m", "tip-position (laser tracker) noise, 1 sigma", "nonnegative"),
    Key("xn_resolution", "m", "tip-position reading step (0: continuous)", "nonnegative"),
    Key("sigma_i", "A", "current-loop error per sample the observer allows for", "positive"),
    Key("sigma_dw", "N", "tip-force change per sample the observer allows for", "positive"),
    Key(
        "damping_margin_db",
        "dB",
        "embedded LQG: reduction kept beyond the criteria (more: more damping, more current noise)",
        "nonnegative",
    ),
)
SENSOR_KEYS: tuple[str, ...] = (
    "enc_counts_1",
    "enc_counts_2",
    "sigma_phi",
    "sigma_xn",
    "xn_resolution",
)
DESIGN_KEYS: tuple[str, ...] = ("design_f1", "design_f2", "design_f3", "design_zeta")

RK4_SUBSTEPS = 2  # classical RK4 sub-steps per plant step of T_s (generated plant, simulation)

CONTROLLER_DEFAULTS: dict[str, float] = {
    "Ts": 1e-3,
    "i_max": 10.0,
    "F_pre": 20.0,
    "F_min": 2.0,
    "n_delay": 1.0,
    # the paper's stand (Sec. 4): resolver feedback of the AX5000 drives, a Leica AT960 tracker
    "enc_counts_1": 65536.0,
    "enc_counts_2": 65536.0,
    "sigma_phi": 1e-5,
    "sigma_xn": 2e-6,
    "xn_resolution": 1e-6,
    "sigma_i": 0.1,
    "sigma_dw": 0.2,
    "damping_margin_db": 3.0,
}

# A discovered term (`cabledamp diagnose`).  Equation side: ``term_<equation>__<basis>`` holds
# the coefficient of a function of one state or input added to the generalized force of one
# equation of Eq. (1) (beam: N, drives: N m); the basis is ``<var>``, ``abs_<var>`` (var |var|),
# ``pow2_<var>``, ``pow3_<var>``, ``sign_<var>``, ``sin<N>_<var>``, ``cos<N>_<var>`` or
# ``tanh<N>_<var>``.  Measurement side: ``term_measurement__<basis>`` adds the coefficient times
# ``x_n``, ``x_n^2``, ``x_n^3`` (bases ``x_n``, ``pow2_x_n``, ``pow3_x_n``) or 1 (``offset``) to
# the recorded x_n (a gain error, a nonlinearity, an offset of the tracker).
EQUATION_TERM_KEY = re.compile(
    r"^term_(beam|drive1|drive2)__(?:(abs|pow2|pow3|sign)_|(sin|cos|tanh)(\d+)_)?"
    r"(x_n|xd_n|phi1|phi2|phid1|phid2|i1|i2)$"
)
MEASUREMENT_TERM_KEY = re.compile(r"^term_measurement__(x_n|pow2_x_n|pow3_x_n|offset)$")
TERM_KEY = re.compile(f"{EQUATION_TERM_KEY.pattern}|{MEASUREMENT_TERM_KEY.pattern}")

_MEASUREMENT_TERMS: dict[str, tuple[str, str]] = {
    "x_n": ("-", "gain error: recorded x_n += c x_n"),
    "pow2_x_n": ("m^-1", "quadratic: recorded x_n += c x_n^2"),
    "pow3_x_n": ("m^-2", "cubic: recorded x_n += c x_n^3"),
    "offset": ("m", "offset: recorded x_n += c"),
}


def term_key(name: str) -> Key | None:
    """The `Key` (unit, meaning) of a discovered-term key, or None when ``name`` is not one."""
    m = EQUATION_TERM_KEY.match(name)
    if m is not None:
        eq = m.group(1)
        unit = "N" if eq == "beam" else "N m"
        return Key(name, unit, f"discovered term, {eq}", "finite")
    m = MEASUREMENT_TERM_KEY.match(name)
    if m is not None:
        unit, meaning = _MEASUREMENT_TERMS[m.group(1)]
        return Key(name, unit, f"discovered term, x_n measurement: {meaning}", "finite")
    return None


Params = dict[str, float]


def default_params_path() -> Path:
    """Path of the bundled default parameter file (the paper's identified values)."""
    return Path(str(resources.files("cabledamp") / "data" / "default_params.toml"))


def _check_value(key: Key, source: str, value: Any) -> float:
    name = key.name
    if key.constraint == "bool":
        if isinstance(value, bool):
            return 1.0 if value else 0.0
        if isinstance(value, int | float) and value in (0, 1):
            return float(value)
        raise InputError(source, name, "must be true or false")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(source, name, f"must be a number in {key.unit}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(source, name, "must be a finite number")
    if key.constraint == "positive" and v <= 0.0:
        raise InputError(source, name, f"must be positive ({key.meaning}), got {v:g}")
    if key.constraint == "counts" and (v < 0.0 or v != int(v)):
        raise InputError(source, name, f"must be a whole number of counts >= 0, got {v:g}")
    if key.constraint == "nonnegative" and v < 0.0:
        raise InputError(source, name, f"must not be negative ({key.meaning}), got {v:g}")
    return v


def check_table(
    table: dict[str, Any], optional: tuple[Key, ...], source: str = "<parameters>"
) -> Params:
    """Check a parsed table against the base and the ``optional`` keys; return it as floats."""
    known = {k.name: k for k in PARAMETER_KEYS + optional}
    for name in table:
        if name not in known and term_key(name) is None:
            raise InputError(
                source, name, "unknown key; run 'cabledamp params' to see the valid keys"
            )
    out = {}
    for name in table:
        key = known.get(name) or term_key(name)
        assert key is not None
        out[name] = _check_value(key, source, table[name])
    missing = [name for name in PARAMETER_NAMES if name not in table]
    if missing:
        keys = ", ".join(missing)
        raise InputError(
            source,
            None,
            f"missing key{'s' if len(missing) > 1 else ''} {keys}; a parameter file holds every "
            "base key: start from the output of 'cabledamp params' (or set them with --set)",
        )
    placement_request(out, source)
    return out


def placement_request(
    params: Params, source: str = "<parameters>"
) -> tuple[tuple[float, float, float], float] | None:
    """The embedded pole placement the set asks for, ((f1, f2, f3) Hz, zeta), or None (LQG).

    All four `DESIGN_KEYS` or none of them; zeta in (0, 1).
    """
    present = [k for k in DESIGN_KEYS if k in params]
    if not present:
        return None
    missing = [k for k in DESIGN_KEYS if k not in params]
    if missing:
        raise InputError(
            source,
            missing[0],
            f"missing; the embedded pole placement needs all of {', '.join(DESIGN_KEYS)} "
            f"(or none of them for the default LQG design), got only {', '.join(present)}",
        )
    zeta = float(params["design_zeta"])
    if not 0.0 < zeta < 1.0:
        raise InputError(source, "design_zeta", f"must lie in (0, 1), got {zeta:g}")
    f = (float(params["design_f1"]), float(params["design_f2"]), float(params["design_f3"]))
    return f, zeta


def read_table(path: str | Path | None = None) -> tuple[dict[str, Any], str]:
    """Read a parameter file's flat TOML table and its name; ``None``: the bundled defaults."""
    p = default_params_path() if path is None else Path(path)
    source = str(path) if path is not None else "default_params.toml"
    try:
        text = p.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputError(source, None, f"cannot read the file ({exc.strerror}); check the path")
    except UnicodeDecodeError as exc:
        raise InputError(
            source, None, f"not UTF-8 text (byte {exc.start}); save the parameter file as UTF-8"
        )
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, None, f"not valid TOML ({exc}); fix the syntax")
    nested = [k for k, v in table.items() if isinstance(v, dict)]
    if nested:
        raise InputError(source, nested[0], "nested tables are not allowed; use one flat table")
    return table, source


def controller_setting(params: Params, name: str) -> float:
    """An embedded-controller setting from the parameter set, or its documented default."""
    return float(params.get(name, CONTROLLER_DEFAULTS[name]))


def render_toml(params: Params, optional: tuple[Key, ...], header: str = "") -> str:
    """A parameter set as a commented TOML table (base keys first, then ``optional`` in order)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for key in PARAMETER_KEYS + optional:
        if key.name in params:
            value = params[key.name]
            if key.constraint == "bool":
                text = "true" if value else "false"
            else:
                text = repr(float(value))
            lines.append(f"{key.name} = {text}  # [{key.unit}] {key.meaning}")
    for name in sorted(params):
        term = term_key(name)
        if term is not None:
            lines.append(f"{name} = {float(params[name])!r}  # [{term.unit}] {term.meaning}")
    return "\n".join(lines) + "\n"


def render_documented_toml(params: Params, optional: tuple[Key, ...], header: str = "") -> str:
    """Every key the tools read, with unit and meaning: the set's values, the controller
    settings (their defaults when absent) and, commented out, the optional keys that are off."""
    full = dict(params)
    for name, value in CONTROLLER_DEFAULTS.items():
        full.setdefault(name, value)
    lines = [render_toml(full, optional, header).rstrip("\n")]
    off = [k for k in optional if k.name not in full and k.name not in DESIGN_KEYS]
    if off:
        lines.append("# named effects, off while their keys are absent (set all keys of one):")
        for key in off:
            lines.append(f"# {key.name} = ...  # [{key.unit}] {key.meaning}")
    off = [k for k in optional if k.name not in full and k.name in DESIGN_KEYS]
    if off:
        lines.append("# embedded pole placement instead of the LQG default (set all four):")
        for key in off:
            lines.append(f"# {key.name} = ...  # [{key.unit}] {key.meaning}")
    return "\n".join(lines) + "\n"


def vector(params: Params) -> list[float]:
    """The parameter vector p, in the order of `PARAMETER_KEYS`."""
    return [float(params[n]) for n in PARAMETER_NAMES]
