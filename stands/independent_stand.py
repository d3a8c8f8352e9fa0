"""An independent simulator of the stand, to test `cabledamp diagnose` on records it was not
built around.

Nothing here comes from cabledamp's model value or its CasADi simulation: the right-hand side
of Eqs. (1)-(6) with the exact geometry of Eqs. (3)-(5) is written out by hand in plain Python
(`Stand.rhs`), integrated by scipy's adaptive ``solve_ivp`` (RK45 with dense output), and the
currents are continuous functions of time, not sample-and-hold.  The effects take forms other
than the diagnosis' own:

* dry friction smoothed by tanh (velocity scale 0.02-0.1 rad/s) or sharp (2e-3 rad/s, stiff,
  integrated by LSODA), on drive 1, drive 2 or both;
* a current-loop lag of first order or of second order (zeta 0.7, the same low-frequency delay);
* a measurement delay read from the dense output, so any fraction of a sample;
* a second bending mode as a coupled mass (like the diagnosis' form) or *in series* (modal
  superposition: x_n = q_1 + q_2, both modes driven by the tip force);
* cables that cannot push (F_i = max(0, ...)).

Effects outside the diagnosis' list: a cogging torque periodic in the drive angle, a
current-dependent torque constant that saturates (k_t i_sat tanh(i / i_sat)), and a tracker
with a gain error, an offset and a quadratic nonlinearity.

Excitation: a sweep on drive 1 then drive 2, a sweep on one drive, or a random-phase multisine
on both, up to 30-80 Hz, at preloads of 12-30 N, optionally with a weak shaker force on the tip
(recorded in ``w``).  Noise: tracker white noise 2-10 um and a random-walk drift, current
sensors 3-20 mA with an offset drift; the readings through the stand's sensors (`core.sensors`,
the parameter file's): encoder noise and counts, the tracker's step.  Stands are drawn +-25 %
around the file's k_L, b_L and drive values, geometry +-15 %, the beam +-20 %; the diagnosis is
given the geometry and beam as measured and the file's k_L, b_L and drive values as its guess.

The generator that calibrates the diagnosis' thresholds (`stands.cases`, our own
simulate-experiment) is kept apart: this module only tests.  Run it as a script
(``python -m stands.independent_stand`` from the repository) for a
sanity check against cabledamp's own simulation of the effect-free stand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve
from scipy.signal import butter, sosfiltfilt

from cabledamp.core.sensors import Sensors, quantize

LISTED = (
    "coulomb_friction",
    "cable_slack",
    "actuator_lag",
    "measurement_delay",
    "second_beam_mode",
)
UNLISTED = ("cogging_torque", "torque_saturation", "tracker_nonlinearity")
PAIRS = (
    ("coulomb_friction", "measurement_delay"),
    ("actuator_lag", "second_beam_mode"),
    ("cable_slack", "coulomb_friction"),
    ("measurement_delay", "second_beam_mode"),
    ("actuator_lag", "coulomb_friction"),
)
PERTURBED = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2")
BEAM = ("m", "k", "b")
DRAWN_BITS = (12, 14, 16, 18)  # the encoder resolutions `make_record` draws from when asked
GEOMETRY = ("dx_1", "dx_2", "y_1", "y_2")


@dataclass
class Stand:
    """The stand's parameters (the parameter file's keys) and its hidden effects."""

    p: dict[str, float]
    effects: dict[str, dict[str, float | str]] = field(default_factory=dict)

    # ---- Eqs. (3)-(5), exact geometry, written out -----------------------------------
    def geometry(self, xn: float) -> tuple[float, float, float, float, float, float]:
        """(L1, L2, alpha1, alpha2, dlam1/dxn, dlam2/dxn) where lam_i = L_i + (r_i - r) alpha_i
        is the free length plus the wrap (the projection convention)."""
        p = self.p
        x1, h1, e1 = xn + p["dx_1"], p["y_n"] - p["y_1"], p["r_1"] - p["r"]
        x2, h2, e2 = p["dx_2"] - xn, p["y_n"] - p["y_2"], p["r_2"] - p["r"]
        l1 = math.sqrt(x1 * x1 + h1 * h1 - e1 * e1)
        l2 = math.sqrt(x2 * x2 + h2 * h2 - e2 * e2)
        a1 = math.atan(h1 / x1) + math.atan(e1 / l1)
        a2 = math.atan(h2 / x2) + math.atan(e2 / l2)
        dl1, dl2 = x1 / l1, -x2 / l2
        da1 = -h1 / (x1 * x1 + h1 * h1) - e1 / (l1 * l1 + e1 * e1) * dl1
        da2 = h2 / (x2 * x2 + h2 * h2) - e2 / (l2 * l2 + e2 * e2) * dl2
        return l1, l2, a1, a2, dl1 + e1 * da1, dl2 + e2 * da2

    def reference(self) -> None:
        """L_i0 + (r_i - r) alpha_i0 at x_n = 0 (extensions are zero there)."""
        l1, l2, a1, a2, _, _ = self.geometry(0.0)
        p = self.p
        self._lam0 = (l1 + (p["r_1"] - p["r"]) * a1, l2 + (p["r_2"] - p["r"]) * a2)

    # ---- states ----------------------------------------------------------------------
    def layout(self) -> list[str]:
        """State names: tip (or first-mode) position, drives, rates, then effect states."""
        names = ["xn", "phi1", "phi2", "vn", "w1", "w2"]
        mode = self.effects.get("second_beam_mode")
        if mode is not None:
            names += ["q2", "v2"]
        lag = self.effects.get("actuator_lag")
        if lag is not None:
            names += ["M1", "M2"]
            if lag["order"] == 2:
                names += ["dM1", "dM2"]
        return names

    def torque_command(self, i1: float, i2: float) -> tuple[float, float]:
        """k_t i, or a torque constant that saturates with the current."""
        p = self.p
        sat = self.effects.get("torque_saturation")
        if sat is None:
            return p["k_t1"] * i1, p["k_t2"] * i2
        s = float(sat["i_sat"])
        return p["k_t1"] * s * math.tanh(i1 / s), p["k_t2"] * s * math.tanh(i2 / s)

    def tensions(self, z: np.ndarray) -> tuple[float, float, float, float]:
        """The cables' forces as springs that could push (Eq. (2)), and their angles."""
        p = self.p
        mode = self.effects.get("second_beam_mode")
        series = mode is not None and mode["form"] == "series"
        xn_tip = z[0] + z[6] if series else z[0]
        vn_tip = z[3] + z[7] if series else z[3]
        l1, l2, a1, a2, g1, g2 = self.geometry(xn_tip)
        xi1 = l1 + (p["r_1"] - p["r"]) * a1 - self._lam0[0] + p["r_1"] * z[1]
        xi2 = l2 + (p["r_2"] - p["r"]) * a2 - self._lam0[1] - p["r_2"] * z[2]
        xid1 = g1 * vn_tip + p["r_1"] * z[4]
        xid2 = g2 * vn_tip - p["r_2"] * z[5]
        f1 = p["k_L"] / l1 * xi1 + p["b_L"] / l1 * xid1
        f2 = p["k_L"] / l2 * xi2 + p["b_L"] / l2 * xid2
        return f1, f2, a1, a2

    def rhs(self, z: np.ndarray, i1: float, i2: float, w: float) -> list[float]:
        """d/dt of the state for currents i1, i2 and tip force w (cart at rest)."""
        p, eff = self.p, self.effects
        mode = eff.get("second_beam_mode")
        series = mode is not None and mode["form"] == "series"
        phi1, phi2, w1, w2 = z[1], z[2], z[4], z[5]
        f1, f2, a1, a2 = self.tensions(z)
        if "cable_slack" in eff:
            f1, f2 = max(0.0, f1), max(0.0, f2)
        tip = f2 * math.cos(a2) - f1 * math.cos(a1) + w
        out = [0.0] * len(z)
        m1, m2 = self.torque_command(i1, i2)
        lag = eff.get("actuator_lag")
        k = 6 + (2 if mode is not None else 0)
        if lag is not None:
            t1, t2 = float(lag["T1"]), float(lag["T2"])
            if lag["order"] == 1:
                out[k] = (m1 - z[k]) / t1
                out[k + 1] = (m2 - z[k + 1]) / t2
            else:
                # second order, zeta 0.7, the same low-frequency delay 2 zeta / w = T
                for j, (mc, tt) in enumerate(((m1, t1), (m2, t2))):
                    wn = 1.4 / tt
                    out[k + j] = z[k + 2 + j]
                    out[k + 2 + j] = wn * wn * (mc - z[k + j]) - 1.4 * wn * z[k + 2 + j]
            m1, m2 = z[k], z[k + 1]
        tq1 = m1 - f1 * p["r_1"] - p["b_M1"] * w1
        tq2 = m2 + f2 * p["r_2"] - p["b_M2"] * w2
        fr = eff.get("coulomb_friction")
        if fr is not None:
            vs = float(fr["v_s"])
            tq1 -= float(fr["tau1"]) * math.tanh(w1 / vs)
            tq2 -= float(fr["tau2"]) * math.tanh(w2 / vs)
        cog = eff.get("cogging_torque")
        if cog is not None:
            n, a = float(cog["periods"]), float(cog["amplitude"])
            tq1 += a * math.sin(n * phi1 + float(cog["phase1"]))
            tq2 += a * math.sin(n * phi2 + float(cog["phase2"]))
        beam = -p["k"] * z[0] - p["b"] * z[3]
        out[0], out[1], out[2] = z[3], w1, w2
        out[4] = tq1 / p["I_1"]
        out[5] = tq2 / p["I_2"]
        if mode is None:
            out[3] = (beam + tip) / p["m"]
        elif series:
            # modal superposition: both modes driven by the tip force
            out[3] = (beam + tip) / p["m"]
            out[6] = z[7]
            k_2, b_2, m_2 = (float(mode[k]) for k in ("k2", "b2", "m2"))
            out[7] = (-k_2 * z[6] - b_2 * z[7] + tip) / m_2
        else:
            c = mode["k2"] * (z[0] - z[6]) + mode["b2"] * (z[3] - z[7])
            out[3] = (beam + tip - c) / p["m"]
            out[6] = z[7]
            out[7] = c / mode["m2"]
        return out

    def rest(self, i1: float, i2: float) -> np.ndarray:
        """The rest state under constant currents (velocities zero, positions solving f = 0)."""
        names = self.layout()
        n = len(names)
        pos = [j for j, s in enumerate(names) if s in ("xn", "phi1", "phi2", "q2")]
        lag = self.effects.get("actuator_lag")
        m1, m2 = self.torque_command(i1, i2)

        def full(x: np.ndarray) -> np.ndarray:
            z = np.zeros(n)
            z[pos] = x
            if lag is not None:
                z[names.index("M1")], z[names.index("M2")] = m1, m2
            return z

        def residual(x: np.ndarray) -> np.ndarray:
            f = self.rhs(full(x), i1, i2, 0.0)
            acc = [names.index(s) for s in ("vn", "w1", "w2", "v2") if s in names]
            return np.array([f[j] for j in acc])

        x0 = np.zeros(len(pos))
        x0[1] = 20.0 / self.p["k_L"] * 0.5 / self.p["r_1"]
        x0[2] = -20.0 / self.p["k_L"] * 0.5 / self.p["r_2"]
        sol = fsolve(residual, x0, xtol=1e-12)
        return full(sol)


# ---- excitation -----------------------------------------------------------------------


def _sweep(t: np.ndarray, f0: float, f1: float, duration: float) -> np.ndarray:
    k = math.log(f1 / f0) / duration
    return np.cos(2 * math.pi * f0 * (np.exp(k * t) - 1.0) / k)


def _multisine(t: np.ndarray, f0: float, f1: float, rng: np.random.Generator) -> np.ndarray:
    freqs = np.geomspace(f0, f1, 60)
    phases = rng.uniform(0, 2 * math.pi, len(freqs))
    x = np.sum(np.cos(2 * math.pi * freqs[:, None] * t[None, :] + phases[:, None]), axis=0)
    return x / np.max(np.abs(x))


@dataclass
class Record:
    """One generated record, with what the diagnosis is given and what is hidden."""

    columns: dict[str, np.ndarray]
    start: dict[str, float]
    truth: dict[str, float]
    effects: dict[str, dict[str, float | str]]
    labels: tuple[str, ...]
    description: str


def draw_effect(name: str, rng: np.random.Generator, p: dict[str, float]) -> dict:
    """A realistic magnitude and a form of one effect."""
    if name == "coulomb_friction":
        which = rng.choice(["both", "drive1", "drive2"])
        tau = rng.uniform(0.012, 0.035, 2)
        if which == "drive1":
            tau[1] = 0.0
        elif which == "drive2":
            tau[0] = 0.0
        sharp = bool(rng.random() < 0.5)
        vs = 2e-3 if sharp else float(rng.uniform(0.02, 0.1))
        return {"tau1": tau[0], "tau2": tau[1], "v_s": vs, "form": "sharp" if sharp else "tanh"}
    if name == "actuator_lag":
        return {
            "T1": rng.uniform(1.2e-3, 4e-3),
            "T2": rng.uniform(1.2e-3, 4e-3),
            "order": int(rng.choice([1, 2])),
        }
    if name == "measurement_delay":
        return {"tau": float(rng.uniform(1.5e-3, 9e-3))}
    if name == "second_beam_mode":
        # inside the excited band or just above it (a mode far above the band leaves less
        # in the record than its noise)
        top = float(p.get("_band_top", 80.0))
        f2 = float(rng.uniform(max(35.0, 0.5 * top), min(120.0, 1.25 * top)))
        w2 = 2 * math.pi * f2
        zeta = float(rng.uniform(0.01, 0.05))
        if rng.random() < 0.5:
            m2 = float(rng.uniform(0.10, 0.25)) * p["m"]
            return {
                "form": "coupled",
                "f2": f2,
                "m2": m2,
                "k2": m2 * w2**2,
                "b2": 2 * zeta * m2 * w2,
            }
        k2 = p["k"] / float(rng.uniform(0.08, 0.2))  # 8-20 % of the static compliance
        m2 = k2 / w2**2
        return {"form": "series", "f2": f2, "m2": m2, "k2": k2, "b2": 2 * zeta * m2 * w2}
    if name == "cable_slack":
        return {}
    if name == "cogging_torque":
        return {
            "periods": float(rng.integers(20, 60)),
            "amplitude": float(rng.uniform(0.02, 0.05)),
            "phase1": float(rng.uniform(0, 2 * math.pi)),
            "phase2": float(rng.uniform(0, 2 * math.pi)),
        }
    if name == "torque_saturation":
        return {"i_sat": float(rng.uniform(2.5, 5.0))}
    if name == "tracker_nonlinearity":
        return {
            "gain": float(rng.choice([-1, 1]) * rng.uniform(0.04, 0.1)),
            "quadratic": float(rng.choice([-1, 1]) * rng.uniform(20.0, 60.0)),  # 1/m
            "offset": float(rng.uniform(-1e-3, 1e-3)),
        }
    raise ValueError(name)


def _draw_stand(nominal: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """The stand's parameters drawn around the parameter file's (see the module docstring)."""
    p = dict(nominal)
    for k in PERTURBED:
        p[k] = nominal[k] * rng.uniform(0.75, 1.25)
    for k in BEAM:
        p[k] = nominal[k] * rng.uniform(0.8, 1.2)
    for k in GEOMETRY:
        p[k] = nominal[k] * rng.uniform(0.85, 1.15)
    return p


def _currents(
    kind: str,
    tg: np.ndarray,
    i_pre: np.ndarray,
    frac: float,
    f1: float,
    duration: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, str]:
    """The currents on the fine grid ``tg`` for an excitation ``kind``, and its label."""
    ug = np.tile(i_pre, (len(tg), 1))
    if kind == "sweep both":
        half = duration / 2
        a = _sweep(tg, 0.5, f1, half) * (tg < half)
        b = _sweep(tg - half, 0.5, f1, half) * (tg >= half)
        ug[:, 0] += frac * abs(i_pre[0]) * a
        ug[:, 1] += frac * abs(i_pre[1]) * b
    elif kind == "sweep one":
        j = int(rng.integers(0, 2))
        ug[:, j] += frac * abs(i_pre[j]) * _sweep(tg, 0.5, f1, duration)
        kind = f"sweep drive {j + 1}"
    else:
        for j in range(2):
            ug[:, j] += 0.8 * frac * abs(i_pre[j]) * _multisine(tg, 0.5, f1, rng)
    return ug, kind


def _tip_position(
    stand: Stand, sol: Any, t: np.ndarray, z: np.ndarray, effects: dict[str, dict[str, float | str]]
) -> np.ndarray:
    """The tip position the tracker sees: both modes in series, delayed, through a
    nonlinear tracker, as the effects say."""
    names = stand.layout()
    series = effects.get("second_beam_mode", {}).get("form") == "series"
    xn = z[0] + z[names.index("q2")] if series else z[0]
    if "measurement_delay" in effects:
        tau = float(effects["measurement_delay"]["tau"])
        zd = sol.sol(np.maximum(t - tau, 0.0))
        xn = zd[0] + zd[names.index("q2")] if series else zd[0]
    tr = effects.get("tracker_nonlinearity")
    if tr is not None:
        dev = xn - xn[0]
        xn = xn + float(tr["offset"]) + float(tr["gain"]) * dev + float(tr["quadratic"]) * dev**2
    return xn


@dataclass
class _Chain:
    """The measurement chain's levels (see the module docstring)."""

    sx: float  # m, tracker white noise
    drift_rms: float  # m, tracker drift
    si: float  # A, current-sensor noise
    steps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x_n, phi1, phi2 steps (0: continuous)
    sigma_phi: float = 0.0  # rad, encoder noise besides the quantization

    def encoders(self) -> str:
        """The encoders and the tracker's step, for a record's description."""
        counts = [round(2 * math.pi / q) if q > 0 else 0 for q in self.steps[1:]]
        names = [f"{c.bit_length() - 1}-bit" if c & (c - 1) == 0 else f"{c}-count" for c in counts]
        enc = "/".join(
            dict.fromkeys("continuous" if c == 0 else n for c, n in zip(counts, names, strict=True))
        )
        res = f"{1e6 * self.steps[0]:g} um steps" if self.steps[0] > 0 else "continuous"
        return f"{enc} encoders, tracker {res}"


def _measured(
    t: np.ndarray,
    z: np.ndarray,
    xn: np.ndarray,
    cur: np.ndarray,
    wt: np.ndarray,
    chain: _Chain,
    shaker: bool,
    noise: float,
    fs: float,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """The record's columns: the true signals through the measurement chain (the encoders'
    noise drawn last, so the other channels' noise does not depend on it)."""
    n = len(t)
    sos = butter(2, 0.2, fs=fs, output="sos")

    def drift(rms: float) -> np.ndarray:
        walk = np.cumsum(rng.standard_normal(n))
        walk = sosfiltfilt(sos, walk - walk.mean())
        return walk * rms / max(float(np.std(walk)), 1e-30)

    si, sx, (qx, q1, q2) = chain.si, chain.sx, chain.steps
    i1 = cur[:, 0] + si * rng.standard_normal(n) + drift(si / 3)
    i2 = cur[:, 1] + si * rng.standard_normal(n) + drift(si / 3)
    x = sx * rng.standard_normal(n) + drift(chain.drift_rms)
    x_n = xn + sx * rng.standard_normal(n) + drift(chain.drift_rms)
    w = wt + (0.01 * noise * rng.standard_normal(n) if shaker else 0.0)
    phi = z[1:3].T + (chain.sigma_phi * rng.standard_normal((n, 2)) if chain.sigma_phi else 0.0)
    return {
        "t": t,
        "i1": i1,
        "i2": i2,
        "phi1": quantize(phi[:, 0], q1),
        "phi2": quantize(phi[:, 1], q2),
        "x": quantize(x, qx),
        "x_n": quantize(x_n, qx),
        "w": w,
    }


def _chain(
    noise: float, rng: np.random.Generator, sensors: Sensors, bits: tuple[int, ...] | None
) -> _Chain:
    """The measurement chain: the noise levels drawn, the readings through ``sensors`` or
    encoders of 2^b counts, b drawn from ``bits``."""
    sx = noise * float(rng.uniform(2e-6, 10e-6))
    drift_rms = noise * float(rng.uniform(0.0, 40e-6))
    if noise <= 0:
        return _Chain(sx, drift_rms, noise * float(rng.uniform(3e-3, 20e-3)))
    drawn = 2.0 * math.pi / 2 ** int(rng.choice(bits or DRAWN_BITS))
    si = noise * float(rng.uniform(3e-3, 20e-3))
    steps = (sensors.steps[0], drawn, drawn) if bits else sensors.steps
    return _Chain(sx, drift_rms, si, steps, noise * sensors.sigma_phi)


def _given(
    nominal: dict[str, float], p: dict[str, float], effects: dict[str, dict[str, float | str]]
) -> dict[str, float]:
    """The parameter file the diagnosis is given: the file's values, the geometry and the
    beam as measured."""
    start = dict(nominal)
    for k in BEAM + GEOMETRY + ("r", "r_1", "r_2", "y_n"):
        start[k] = p[k]
    mode = effects.get("second_beam_mode")
    if mode is not None and mode["form"] == "series":
        # the beam as measured: the static stiffness of both modes in series (Eq. 11 is a
        # static stiffness), the first mode's frequency and damping ratio (Eqs. 7-10, 13)
        k_static = 1.0 / (1.0 / p["k"] + 1.0 / float(mode["k2"]))
        w1 = math.sqrt(p["k"] / p["m"])
        zeta1 = p["b"] / (2.0 * math.sqrt(p["k"] * p["m"]))
        start["k"] = k_static
        start["m"] = k_static / w1**2
        start["b"] = 2.0 * zeta1 * start["m"] * w1
    return start


def _forms(effects: dict[str, dict[str, float | str]]) -> str:
    """The hidden effects with their forms, for the description."""
    return ", ".join(
        f"{k}"
        + (f" ({v['form']})" if "form" in v else "")
        + (f" (order {v['order']})" if "order" in v else "")
        for k, v in effects.items()
    )


def make_record(
    labels: tuple[str, ...],
    rng: np.random.Generator,
    duration: float = 16.0,
    fs: float = 1000.0,
    nominal: dict[str, float] | None = None,
    noise: float = 1.0,
    sensors: Sensors | None = None,
    bits: tuple[int, ...] | None = None,
) -> Record:
    """A record of a stand with the effects ``labels`` hidden (``()`` for none).

    The readings go through ``sensors`` (default: the sensors of ``nominal``, the parameter
    defaults when it names none): the encoders' counts and noise, the tracker's step.  ``bits``:
    both encoders of 2^b counts instead, b drawn from these (today's `DRAWN_BITS` spread).  The
    draw is made whatever the sensors, so a seed gives the same stand and noise for any of
    them; ``noise = 0`` gives continuous readings."""
    if nominal is None:
        from cabledamp.derivation.parameters import load_params

        nominal = load_params()
    sensors = Sensors.of(nominal) if sensors is None else sensors
    p = _draw_stand(nominal, rng)
    f1 = float(rng.choice([30.0, 50.0, 80.0]))
    effects = {name: draw_effect(name, rng, p | {"_band_top": f1}) for name in labels}
    stand = Stand(p, effects)
    stand.reference()
    t = np.arange(int(round(duration * fs))) / fs
    preload = float(rng.uniform(12.0, 30.0))
    i_pre = np.array([preload * p["r_1"] / p["k_t1"], -preload * p["r_2"] / p["k_t2"]])
    slack = "cable_slack" in labels
    frac = rng.uniform(1.05, 1.3) if slack else rng.uniform(0.3, 0.8)
    kind = str(rng.choice(["sweep both", "sweep one", "multisine"]))
    fg = 20.0 * fs  # the currents as continuous functions: a fine grid, linear in between
    tg = np.arange(int(duration * fg) + 2) / fg
    ug, kind = _currents(kind, tg, i_pre, frac, f1, duration, rng)
    shaker = bool(rng.random() < 0.4)
    wg = np.zeros(len(tg))
    if shaker:
        wg = float(rng.uniform(0.3, 1.5)) * _multisine(tg, 1.0, 100.0, rng)

    def inputs(tt: float) -> tuple[float, float, float]:
        x = tt * fg
        k = min(int(x), len(tg) - 2)
        a = x - k
        return (
            (1 - a) * ug[k, 0] + a * ug[k + 1, 0],
            (1 - a) * ug[k, 1] + a * ug[k + 1, 1],
            (1 - a) * wg[k] + a * wg[k + 1],
        )

    z0 = stand.rest(*inputs(0.0)[:2])

    def f(tt: float, z: np.ndarray) -> list[float]:
        return stand.rhs(z, *inputs(tt))

    fr = effects.get("coulomb_friction")
    stiff = fr is not None and fr["form"] == "sharp"
    sol = solve_ivp(
        f,
        (0.0, t[-1]),
        z0,
        method="LSODA" if stiff else "RK45",
        rtol=1e-7,
        atol=1e-10,
        max_step=2.0 / fs,
        dense_output=True,
    )
    if not sol.success:
        raise RuntimeError(f"independent stand: {sol.message}")
    z = sol.sol(t)
    if "cable_slack" in effects:
        # a cable that never slackens leaves nothing to find: the effect is not hidden then
        pushing = sum(min(stand.tensions(z[:, j])[:2]) < 0.0 for j in range(len(t)))
        if pushing == 0:
            labels = tuple(name for name in labels if name != "cable_slack")
            effects["cable_slack"] = {"form": "never slackens"}
    xn = _tip_position(stand, sol, t, z, effects)
    chain = _chain(noise, rng, sensors, bits)
    cur = np.array([inputs(tt)[:2] for tt in t])
    wt = np.array([inputs(tt)[2] for tt in t])
    cols = _measured(t, z, xn, cur, wt, chain, shaker, noise, fs, rng)
    desc = (
        f"{kind} 0.5-{f1:g} Hz at {frac:.2f} of preload {preload:.1f} N"
        f"{', shaker' if shaker else ''}; tracker {1e6 * chain.sx:.1f} um, "
        f"drift {1e6 * chain.drift_rms:.0f} um, {chain.encoders()}, "
        f"{1e3 * chain.si:.0f} mA; effects: {_forms(effects) or 'none'}"
    )
    return Record(cols, _given(nominal, p, effects), p, effects, tuple(labels), desc)


def sanity_check() -> float:
    """The effect-free stand: this simulator against cabledamp's own (relative RMS of x_n)."""
    from cabledamp.derivation.parameters import load_params
    from cabledamp.numerics.simulate import simulate

    rng = np.random.default_rng(3)
    rec = make_record((), rng, duration=4.0, noise=0.0)
    cols = rec.columns
    u = np.column_stack([cols["i1"], cols["i2"]])
    traj = simulate(load_params() | rec.truth, cols["t"], u, w_column(cols), substeps=4)
    return float(np.std(traj["x_n"] - cols["x_n"]) / np.std(cols["x_n"]))


def w_column(cols: dict[str, np.ndarray]) -> np.ndarray:
    """Disturbances (cart position, its rate, tip force) for cabledamp's simulation."""
    n = len(cols["t"])
    return np.column_stack([np.zeros(n), np.zeros(n), cols["w"]])


def main() -> None:
    """Print a few records' descriptions and the effect-free sanity check."""
    rng = np.random.default_rng(1)
    for labels in [(), ("second_beam_mode",), ("coulomb_friction",), ("cogging_torque",)]:
        rec = make_record(labels, rng, duration=4.0)
        print(labels, rec.description, f"x_n std {np.std(rec.columns['x_n']):.3g}")
    print(
        f"effect-free: relative x_n difference to cabledamp.numerics.simulate {sanity_check():.3g}"
    )


if __name__ == "__main__":
    main()
