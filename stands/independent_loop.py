"""An independent simulator of the closed-loop shaker test (Sec. 4), to test the diagnosis of
closed-loop records on records it was not built around.

The stand is `independent_stand.Stand` (Eqs. (1)-(6) written out by hand, exact geometry of
Eqs. (3)-(5), its effects in their own forms); the controller is the *generated C* of a folder
written by ``cabledamp generate`` (``controller.c`` and ``cabledamp_controller.c``), compiled
with the system C compiler and called through ctypes (`CController`).  Nothing comes from
cabledamp's model or its CasADi simulation, except in `sanity_check_loop` (the comparison) and
the nominal parameter file.

The loop, sample by sample at the controller's T_s: the controller reads y = [x_n, phi1, phi2, x]
as measured -- the tracker with white noise and a slow drift (x_n through the hidden delay or
tracker effects), encoders quantized (the controller sees the quantized angles; of a resolution
drawn from a range of bits, or the readings through given `core.sensors.Sensors`) -- and its
command u = [i1, i2] reaches the drives ``io_delay`` samples later, held over the sample (ZOH)
while the stand is integrated by a fixed-step RK4 (plain Python) with the tip force evaluated at
the stages.  Until the first command arrives the drives carry the controller's preload currents.
The tip force: a logarithmic sweep-cosine 0.5 -> 20 Hz after a lead-in at rest (Sec. 4,
Fig. 16), measured by a force sensor.  Columns: t, i1, i2 (as applied, through a current sensor),
phi1, phi2, x, x_n, w.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabledamp.core.sensors import Sensors, quantize
from cabledamp.core.toolchain import find_compiler
from cabledamp.numerics.compiled import cache_folder
from stands.independent_stand import (
    BEAM,
    GEOMETRY,
    PERTURBED,
    Record,
    Stand,
    _Chain,
    _draw_stand,
    _forms,
    _given,
    _measured,
    _sweep,
    draw_effect,
)

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
SOURCES = ("controller.c", "controller.h", "cabledamp_controller.c", "cabledamp_controller.h")
LEAD_IN = 1.0  # s at rest while the controller takes its references (Sec. 4)
RAMP = 0.2  # s, the half-cosine ramp of the shaker force
F0, F1 = 0.5, 20.0  # Hz, the sweep (Sec. 4)
# the encoders' bits drawn by default; `benchmarks/bench_diagnose_loop.py --bits 14,14` and
# `--bits 16,16` measure the diagnosis with the paper's resolver-class feedback
ENCODER_BITS = (17, 20)
SPREAD = {"identified": 0.4, "beam": 0.25, "geometry": 0.0}  # of `_draw_stand`'s spreads

# the controller's numbers, read from its header
_SHIM = r"""
#include <stdlib.h>
#include "cabledamp_controller.h"
void *cdl_new(void) { return malloc(sizeof(cabledamp_controller_t)); }
void cdl_free(void *c) { free(c); }
void cdl_init(void *c) { cabledamp_controller_init((cabledamp_controller_t *)c, 0); }
int cdl_update(void *c, const double *y, double *u, int *flag) {
    int r = cabledamp_controller_update((cabledamp_controller_t *)c, y, u);
    *flag = cabledamp_controller_fault_flag((const cabledamp_controller_t *)c);
    return r;
}
void cdl_info(double *out) {
    out[0] = CABLEDAMP_TS;
    out[1] = CABLEDAMP_IO_DELAY;
    out[2] = CABLEDAMP_I1_FLOOR;
    out[3] = CABLEDAMP_I_MAX;
    out[4] = -CABLEDAMP_I_MAX;
    out[5] = CABLEDAMP_I2_CEILING;
    out[6] = cabledamp_controller_u_pre[0];
    out[7] = cabledamp_controller_u_pre[1];
}
"""


def _build(folder: Path) -> Path:
    """The folder's controller as a shared library, cached by the sha256 of its sources."""
    cc = find_compiler()
    if cc is None:
        raise RuntimeError(
            "no C compiler found (set CC, or install cc, gcc or clang): the generated controller "
            "cannot be compiled"
        )
    digest = hashlib.sha256(_SHIM.encode() + cc.encode())
    for name in SOURCES:
        path = folder / name
        if not path.is_file():
            raise RuntimeError(
                f"{folder}: no {name}; give a folder written by 'cabledamp generate'"
            )
        digest.update(name.encode() + path.read_bytes())
    out = cache_folder() / "loops" / digest.hexdigest()[:20]
    lib = out / "libcabledamp_loop.so"
    if lib.is_file():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    shim = out / f"shim.{os.getpid()}.c"  # per process: another may be building the same
    shim.write_text(_SHIM)
    part = out / f"lib.{os.getpid()}.so"
    cmd = [cc, "-std=c99", "-O2", "-fPIC", "-shared", f"-I{folder}", str(shim)]
    cmd += [str(folder / "controller.c"), str(folder / "cabledamp_controller.c")]
    done = subprocess.run(cmd + ["-o", str(part), "-lm"], capture_output=True, text=True)
    shim.unlink(missing_ok=True)
    if done.returncode != 0:
        raise RuntimeError(f"compiling the controller of {folder} failed:\n{done.stderr}")
    os.replace(part, lib)
    return lib


class CController:
    """The generated C controller of ``folder`` (cabledamp_controller.h), through ctypes."""

    def __init__(self, folder: Path | str = GENERATED) -> None:
        self.folder = Path(folder)
        dll = ctypes.CDLL(str(_build(self.folder)))
        dll.cdl_new.restype = ctypes.c_void_p
        dll.cdl_free.argtypes = [ctypes.c_void_p]
        dll.cdl_init.argtypes = [ctypes.c_void_p]
        pd = ctypes.POINTER(ctypes.c_double)
        dll.cdl_update.argtypes = [ctypes.c_void_p, pd, pd, ctypes.POINTER(ctypes.c_int)]
        info = (ctypes.c_double * 8)()
        dll.cdl_info(info)
        self._dll = dll
        self._c = dll.cdl_new()
        if not self._c:
            raise MemoryError("controller state")
        self.Ts = float(info[0])
        self.io_delay = int(info[1])
        self.limits = ((info[2], info[3]), (info[4], info[5]))  # (i1 lo, hi), (i2 lo, hi), A
        self.u_pre = (float(info[6]), float(info[7]))
        self._y = (ctypes.c_double * 4)()
        self._u = (ctypes.c_double * 2)()
        self._flag = ctypes.c_int()
        self._args = (self._c, self._y, self._u, ctypes.byref(self._flag))
        self.reset()

    def reset(self) -> None:
        """The state s0 (at rest, references taken on the first sample)."""
        self._dll.cdl_init(self._c)

    def step(self, y: tuple[float, ...] | np.ndarray) -> tuple[tuple[float, float], int]:
        """One sample: u = (i1, i2) from y = [x_n, phi1, phi2, x], and the fault flag."""
        self._y[0], self._y[1], self._y[2], self._y[3] = y
        if self._dll.cdl_update(*self._args) != 0:
            raise RuntimeError("the controller step failed")
        return (self._u[0], self._u[1]), self._flag.value

    def __del__(self) -> None:
        c, self._c = getattr(self, "_c", None), None
        if c:
            self._dll.cdl_free(c)


def shaker_force(amplitude: float, duration: float) -> Callable[[np.ndarray], np.ndarray]:
    """w(t): zero for `LEAD_IN` s, then the log sweep-cosine F0 -> F1 ramped in over `RAMP` s."""
    span = duration - LEAD_IN

    def force(t: np.ndarray) -> np.ndarray:
        tt = np.asarray(t, float) - LEAD_IN
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip(tt / RAMP, 0.0, 1.0))
        return np.where(tt > 0, amplitude * ramp * _sweep(np.maximum(tt, 0.0), F0, F1, span), 0.0)

    return force


def _draw_loop_stand(nominal: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """`_draw_stand` with its spreads scaled by `SPREAD`: +-10 % identified, +-5 % beam."""
    drawn = _draw_stand(nominal, rng)
    p = dict(nominal)
    for keys, scale in ((PERTURBED, "identified"), (BEAM, "beam"), (GEOMETRY, "geometry")):
        for k in keys:
            p[k] = nominal[k] * (1.0 + SPREAD[scale] * (drawn[k] / nominal[k] - 1.0))
    return p


def draw_loop_effect(name: str, rng: np.random.Generator, p: dict[str, float]) -> dict:
    """`draw_effect` at magnitudes that matter in closed loop: dry friction 0.008-0.03 N m
    (sharp: v_s 5e-3 rad/s), a tracker delay 1.5-6 ms, a second mode 35-80 Hz."""
    eff = draw_effect(name, rng, p | {"_band_top": 64.0})
    if name == "coulomb_friction":
        for k in ("tau1", "tau2"):
            if eff[k] > 0:
                eff[k] = 0.008 + (eff[k] - 0.012) * (0.022 / 0.023)
        if eff["form"] == "sharp":
            eff["v_s"] = 5e-3
    elif name == "measurement_delay":
        eff["tau"] = 1.5e-3 + (eff["tau"] - 1.5e-3) * (4.5 / 7.5)
    return eff


@dataclass
class _Sensors:
    """What the controller sees at each sample (noise drawn beforehand, see `_measured`)."""

    xn_noise: np.ndarray
    x_seen: np.ndarray
    phi_noise: np.ndarray  # N x 2, encoder noise besides the quantization, rad
    steps: tuple[float, float, float]  # reading steps of x_n, phi1, phi2 (0: continuous)
    delay: float  # tracker delay, s (0: none)
    tracker: dict | None  # tracker nonlinearity (gain, quadratic, offset)


@dataclass
class _LoopRun:
    z: np.ndarray  # N x nz, stand states at the samples
    u: np.ndarray  # N x 2, currents applied over [t_k, t_k+1)
    y: np.ndarray  # N x 4, what the controller saw
    flags: np.ndarray  # N, the controller's fault flags


def _seen(
    z: list[float], k: int, sub: int, tips: list[float], h: float, s: _Sensors, series: bool
) -> tuple[float, float, float, float]:
    """y_k: the tip through the tracker (delayed, nonlinear) and the quantized encoders."""
    if s.delay > 0:
        back = s.delay / h
        j = int(back)
        a = back - j
        i0 = max(k * sub - j, 0)
        i1 = max(i0 - 1, 0)
        xn = (1 - a) * tips[i0] + a * tips[i1]
    else:
        xn = z[0] + z[6] if series else z[0]
    if s.tracker is not None:
        dev = xn - tips[0]
        xn += s.tracker["offset"] + s.tracker["gain"] * dev + s.tracker["quadratic"] * dev * dev
    qx, q1, q2 = s.steps
    xn += s.xn_noise[k]
    phi1 = z[1] + s.phi_noise[k, 0]
    phi2 = z[2] + s.phi_noise[k, 1]
    return (
        round(xn / qx) * qx if qx > 0 else xn,
        round(phi1 / q1) * q1 if q1 > 0 else phi1,
        round(phi2 / q2) * q2 if q2 > 0 else phi2,
        s.x_seen[k],
    )


def _rk4(
    rhs: Callable[..., list[float]], z: list[float], i1: float, i2: float, w: list[float], h: float
) -> list[float]:
    """One RK4 step of the stand under held currents, the tip force at the stages."""
    hh = h / 2
    k1 = rhs(z, i1, i2, w[0])
    k2 = rhs([a + hh * d for a, d in zip(z, k1, strict=True)], i1, i2, w[1])
    k3 = rhs([a + hh * d for a, d in zip(z, k2, strict=True)], i1, i2, w[1])
    k4 = rhs([a + h * d for a, d in zip(z, k3, strict=True)], i1, i2, w[2])
    h6 = h / 6
    return [
        a + h6 * (d1 + 2 * d2 + 2 * d3 + d4)
        for a, d1, d2, d3, d4 in zip(z, k1, k2, k3, k4, strict=True)
    ]


def run_loop(
    stand: Stand,
    ctrl: CController,
    n: int,
    force: Callable[[np.ndarray], np.ndarray],
    sensors: _Sensors,
    io_delay: int = 1,
    substeps: int = 8,
) -> _LoopRun:
    """The loop from rest under the preload for ``n`` samples: measure, step, I/O delay, RK4."""
    Ts = ctrl.Ts
    h = Ts / substeps
    ctrl.reset()
    series = stand.effects.get("second_beam_mode", {}).get("form") == "series"
    z = [float(v) for v in stand.rest(*ctrl.u_pre)]
    tips = [z[0] + z[6] if series else z[0]]
    wg = force(np.arange(2 * substeps * n + 1) * (h / 2)).tolist()
    way = deque([ctrl.u_pre] * io_delay)
    rhs = stand.rhs
    zs, us, ys, flags = [], [], [], []
    for k in range(n):
        y = _seen(z, k, substeps, tips, h, sensors, series)
        u_cmd, flag = ctrl.step(y)
        if io_delay:
            way.append(u_cmd)
            u_cmd = way.popleft()
        i1, i2 = u_cmd
        zs.append(z)
        us.append(u_cmd)
        ys.append(y)
        flags.append(flag)
        for j in range(substeps):
            b = 2 * (k * substeps + j)
            z = _rk4(rhs, z, i1, i2, wg[b : b + 3], h)
            tips.append(z[0] + z[6] if series else z[0])
        if not all(map(math.isfinite, z)):
            raise RuntimeError(f"the closed loop diverged at t = {k * Ts:.3f} s")
    return _LoopRun(np.array(zs), np.array(us), np.array(ys), np.array(flags, dtype=int))


def _loop_chain(
    noise: float, rng: np.random.Generator, bits: tuple[int, int], sensors: Sensors | None
) -> _Chain:
    """The loop's measurement chain: noise levels drawn, encoders of 2^b counts (b drawn in
    ``bits``) and a continuous tracker, or the readings of ``sensors``."""
    sx = noise * float(rng.uniform(2e-6, 10e-6))
    drift_rms = noise * float(rng.uniform(0.0, 20e-6))
    if noise <= 0:
        return _Chain(sx, drift_rms, noise * float(rng.uniform(3e-3, 20e-3)))
    q = 2 * math.pi / 2 ** int(rng.integers(bits[0], bits[1] + 1))
    si = noise * float(rng.uniform(3e-3, 20e-3))
    if sensors is None:
        return _Chain(sx, drift_rms, si, (0.0, q, q))
    return _Chain(sx, drift_rms, si, sensors.steps, noise * sensors.sigma_phi)


@dataclass
class ClosedLoopRecord(Record):
    """A `Record` of the closed-loop test, with the controller's fault flags per sample and
    the currents as applied before the current sensor."""

    fault_flags: np.ndarray
    applied: np.ndarray  # N x 2, A
    seconds: float  # wall time of the simulation


def _slackens(stand: Stand, z: np.ndarray) -> bool:
    """Whether a cable would have to push somewhere in the record."""
    return any(min(stand.tensions(list(row))[:2]) < 0.0 for row in z)


def make_loop_record(
    labels: tuple[str, ...],
    rng: np.random.Generator,
    controller: CController | Path | str = GENERATED,
    duration: float = 24.0,
    nominal: dict[str, float] | None = None,
    noise: float = 1.0,
    io_delay: int = 1,
    perturb: bool = True,
    amplitude: float | None = None,
    substeps: int = 8,
    bits: tuple[int, int] = ENCODER_BITS,
    forms: dict[str, dict] | None = None,
    sensors: Sensors | None = None,
) -> ClosedLoopRecord:
    """A closed-loop shaker record (Sec. 4) of a stand with the effects ``labels`` hidden;
    ``forms``: an effect's form and size given instead of drawn (`draw_loop_effect`).

    Both encoders have 2^b counts, b drawn in the range ``bits``, the tracker is continuous;
    ``sensors`` given: the readings through them instead (encoder counts and noise, the
    tracker's step; the tracker's noise is still drawn).  The draw is made either way, so a
    seed gives the same stand and noise for any sensors; ``noise = 0``: continuous readings."""
    if nominal is None:
        from cabledamp.derivation.parameters import load_params

        nominal = dict(load_params())
    ctrl = controller if isinstance(controller, CController) else CController(Path(controller))
    p = _draw_loop_stand(nominal, rng) if perturb else dict(nominal)
    given = forms or {}
    effects = {name: given.get(name) or draw_loop_effect(name, rng, p) for name in labels}
    stand = Stand(p, effects)
    stand.reference()
    Ts = ctrl.Ts
    n = int(round(duration / Ts)) + 1
    t = np.arange(n) * Ts
    amp = float(rng.uniform(1.0, 2.0)) if amplitude is None else float(amplitude)
    force = shaker_force(amp, duration)
    chain = _loop_chain(noise, rng, bits, sensors)
    zero = np.zeros(n)
    noisy = _Chain(chain.sx, chain.drift_rms, chain.si, sigma_phi=chain.sigma_phi)  # unrounded
    meas = _measured(
        t, np.zeros((3, n)), zero, np.zeros((n, 2)), zero, noisy, True, noise, 1 / Ts, rng
    )
    tracker = effects.get("tracker_nonlinearity")
    seen = _Sensors(
        xn_noise=meas["x_n"],
        x_seen=quantize(meas["x"], chain.steps[0]),
        phi_noise=np.column_stack([meas["phi1"], meas["phi2"]]),
        steps=chain.steps,
        delay=float(effects.get("measurement_delay", {}).get("tau", 0.0)),
        tracker=None if tracker is None else {k: float(v) for k, v in tracker.items()},
    )
    t0 = time.perf_counter()
    run = run_loop(stand, ctrl, n, force, seen, io_delay, substeps)
    seconds = time.perf_counter() - t0
    if "cable_slack" in effects and not _slackens(stand, run.z):
        labels = tuple(name for name in labels if name != "cable_slack")
        effects["cable_slack"] = {"form": "never slackens"}
    cols = {
        "t": t,
        "i1": run.u[:, 0] + meas["i1"],
        "i2": run.u[:, 1] + meas["i2"],
        "phi1": run.y[:, 1],
        "phi2": run.y[:, 2],
        "x": run.y[:, 3],
        "x_n": run.y[:, 0],
        "w": force(t) + meas["w"],  # the force sensor, 0.01 N at noise = 1
    }
    faults = int(np.count_nonzero(run.flags))
    desc = (
        f"closed loop ({ctrl.folder.name}, Ts {1e3 * Ts:g} ms, I/O delay {io_delay}), shaker "
        f"sweep {F0:g}-{F1:g} Hz at {amp:.2f} N; tracker {1e6 * chain.sx:.1f} um, drift "
        f"{1e6 * chain.drift_rms:.0f} um, {chain.encoders()}, {1e3 * chain.si:.0f} mA; "
        f"{faults} faulty samples; effects: {_forms(effects) or 'none'}"
    )
    return ClosedLoopRecord(
        cols,
        _given(nominal, p, effects),
        p,
        effects,
        tuple(labels),
        desc,
        run.flags,
        run.u,
        seconds,
    )


def sine_reduction(
    stand: Stand,
    ctrl: CController,
    f_hz: float,
    amplitude: float,
    steps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    settle: float = 1.0,
) -> float:
    """20 log10 of the beam alone's |x_n/w| (Eq. 28) over the loop's: the generated C on the
    stand, a sine tip force of ``amplitude`` N at ``f_hz``, noise-free readings rounded to
    ``steps``, fitted after ``settle`` s."""
    from cabledamp.control.closed_loop import sine_response
    from cabledamp.control.frequency import beam_frf

    n = int(round((settle + max(1.0, 2.0 / f_hz)) / ctrl.Ts))
    seen = _Sensors(np.zeros(n), np.zeros(n), np.zeros((n, 2)), steps, 0.0, None)

    def force(t: np.ndarray) -> np.ndarray:
        return amplitude * np.sin(2 * np.pi * f_hz * np.asarray(t, float))

    run = run_loop(stand, ctrl, n, force, seen, ctrl.io_delay, substeps=8)
    t = np.arange(n) * ctrl.Ts
    amp = abs(sine_response(t, run.z[:, 0], f_hz, settle)) / amplitude
    beam = abs(beam_frf(stand.p, np.array([f_hz]))[0])
    return float(20 * math.log10(beam / amp))


def sanity_check_loop(duration: float = 24.0, substeps: int = 8) -> dict[str, float]:
    """The effect-free, noise-free nominal stand in closed loop with the generated C against
    cabledamp's own closed-loop simulation (`control.shaker`): relative RMS differences."""
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.control.shaker import ShakerTest, shaker_experiment
    from cabledamp.derivation.parameters import load_params

    params = load_params(GENERATED / "parameters.toml")
    test = ShakerTest(duration=duration)
    ours = make_loop_record(
        (),
        np.random.default_rng(0),
        duration=duration,
        nominal=dict(params),
        noise=0.0,
        perturb=False,
        amplitude=test.amplitude,
        substeps=substeps,
    )
    ref = shaker_experiment(params, design_embedded_controller(params), test, noise=0.0)
    out = {"seconds": ours.seconds}
    m = len(ref["t"]) - 1  # cabledamp repeats the last current
    for name in ("x_n", "i1", "i2", "phi1", "phi2"):
        a, b = ours.columns[name][:m], ref[name][:m]
        out[name] = float(np.sqrt(np.mean((a - b) ** 2)) / np.std(b))
    out["w"] = float(np.max(np.abs(ours.columns["w"][:m] - ref["w"][:m])))
    return out


def main() -> None:
    """The sanity check, and one record per listed effect."""
    print("sanity check (relative RMS differences):", sanity_check_loop())
    ctrl = CController(GENERATED)
    rng = np.random.default_rng(1)
    for labels in [(), ("coulomb_friction",), ("measurement_delay",), ("second_beam_mode",)]:
        rec = make_loop_record(labels, rng, ctrl)
        print(f"{rec.seconds:.1f} s: {rec.description}")


if __name__ == "__main__":
    main()
