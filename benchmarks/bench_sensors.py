"""The embedded controller with the stand's sensors: quantized encoders, a noisy tracker.

Run: .venv/bin/python benchmarks/bench_sensors.py
Writes benchmarks/results/sensors.md (docs/sensors.md quotes it) and the trade-off figure
benchmarks/results/sensors_tradeoff.png.  For each sensor set the controller is designed for
those sensors (the parameter keys) and run on the nonlinear model (Eqs. (1)-(6), one sample of
I/O delay) with their readings: white noise, then rounded to the counts and steps, seed 0.
Columns: current std and largest step at rest (after 1 s), false faults in 60 s at rest and in
60 s of a 2 N sine at the beam's resonance, the reduction of |x_n/w| against the beam alone at
5 / 10.81 / 15 Hz (2 N), when a stuck encoder is flagged (held while the 2 N sine runs) and the
counts the live one travelled in 0.3 s, and a 50-sample tracker dropout in motion: the largest
step between samples and how far the currents are from the fault-free run 1 s after it.
"""

from __future__ import annotations

import time
from pathlib import Path

import results_file

from cabledamp.control import embedded as em
from cabledamp.control import sensor_study as ss
from cabledamp.derivation.parameters import load_params
from cabledamp.reports.sensors import tradeoff_figure

TRACKER_10UM = {"sigma_xn": 1e-5, "xn_resolution": 0.0}
SETS: list[tuple[str, dict[str, float]]] = [
    *(
        (f"2^{b}, 10 um tracker", {"enc_counts_1": 2.0**b, "enc_counts_2": 2.0**b, **TRACKER_10UM})
        for b in (14, 16, 18, 20)
    ),
    ("2^16, 2 um tracker at 1 um (the defaults)", {}),
]


def _row(name: str, keys: dict[str, float]) -> tuple[str, em.EmbeddedController]:
    params = load_params(overrides=keys)
    ctrl = em.design_embedded_controller(params)
    rest = ss.rest_noise(params, ctrl, seconds=60.0)
    sine = ss.run(params, ctrl, 60.0, force=2.0)
    red = [ss.reduction_db(params, ctrl, f)[0] for f in (5.0, 10.81, 15.0)]
    stuck = [ss.stuck_encoder(params, ctrl, d) for d in (1, 2)]
    drop = ss.dropout(params, ctrl)
    lin = ctrl.info.current_noise or {}

    def stuck_text(s: ss.StuckEncoder) -> str:
        t = "never" if s.flagged_after_s == float("inf") else f"{1e3 * s.flagged_after_s:.0f} ms"
        return f"{t} ({s.live_counts_0_3s:.0f})"

    text = (
        f"| {name} | {1e3 * max(rest.std_a):.1f} ({1e3 * max(lin.get('std_a', [0])):.1f}) | "
        f"{rest.max_step_a:.3f} | {rest.faults} | {sine.n_faults} | "
        + " / ".join(f"{r:.1f}" for r in red)
        + f" | {stuck_text(stuck[0])}, {stuck_text(stuck[1])} | {drop.max_step_a:.3f} "
        f"({drop.ref_max_step_a:.3f}) | {drop.off_after_1s_a:.2g} |"
    )
    return text, ctrl


def main() -> None:
    t0 = time.time()
    lines = [
        "| sensors | current std at rest [mA] (linear) | largest step at rest [A] | "
        "false faults, 60 s rest | false faults, 60 s 2 N sine | reduction 5 / 10.81 / 15 Hz "
        "[dB] | stuck encoder 1, 2 flagged after (live counts in 0.3 s) | 50-sample dropout "
        "in motion: largest step [A] (fault-free) | off the fault-free run 1 s later [A] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    default_ctrl = None
    for name, keys in SETS:
        text, ctrl = _row(name, keys)
        lines.append(text)
        print(text, flush=True)
        default_ctrl = ctrl if not keys else default_ctrl
    if default_ctrl is not None:
        out = Path(results_file.RESULTS) / "sensors_tradeoff"
        tradeoff_figure(default_ctrl.info, out)
        lines += ["", "Trade-off of the default sensors' design: sensors_tradeoff.png"]
    lines += ["", f"Whole run: {time.time() - t0:.0f} s."]
    results_file.write("sensors", "The embedded controller with quantized, noisy sensors", lines)


if __name__ == "__main__":
    main()
