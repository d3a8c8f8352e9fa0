"""Sensor faults in the nonlinear loop: what the embedded controller's currents do.

Run: .venv/bin/python benchmarks/bench_faults.py
Writes benchmarks/results/faults.md (docs/faults.md quotes its summary): for each fault,
stand (nominal and two corners of the box) and motion (2 N sine at the beam's resonance with
noise-free sensors, or at rest with the design's sensor noise) the largest deviation from the
loop without the fault, whether a current reached a bound, the largest step between samples
(beside the fault-free loop's) and the time until the currents are back within 0.02 A.
"""

from __future__ import annotations

import results_file

from cabledamp.control import embedded as em
from cabledamp.control.faults import STUDY_STANDS, Fault, fault_response, study_stand
from cabledamp.derivation.parameters import load_params

FAULTS = [
    Fault("x_n", "nan", 1),
    Fault("x_n", "nan", 20),
    Fault("x_n", "nan", 100),
    Fault("x_n", "nan", 500),
    Fault("phi1", "inf", 100),
    Fault("phi2", "-inf", 500),
    Fault("x", "nan", 100),
    Fault("x_n", "range", 50),
    Fault("x_n", "jump", 5),
    Fault("phi1", "jump", 1),
    Fault("x_n", "frozen", 300),
    Fault("phi2", "frozen", 300),
]


def main() -> None:
    params = dict(load_params())
    ctrl = em.design_embedded_controller(params)
    rec = ctrl.info.recovery
    lines = [
        f"Recovery: hold {rec.hold} samples, ramp {rec.ramp} samples, drop {rec.drop:g} a fault.",
        "",
        "| stand | motion | fault | max dev [A] | at a bound | max step [A] (no fault) "
        "| back after [s] | flagged |",
        "| --- | --- | --- | ---: | --- | ---: | ---: | ---: |",
    ]
    worst = {"dev": 0.0, "step_moving": 0.0, "back": 0.0, "bound": False}
    for name, case in STUDY_STANDS.items():
        stand, delay = study_stand(params, ctrl, case)
        for moving in (True, False):
            amp = 2.0 if moving else 0.0
            for f in FAULTS:
                r = fault_response(
                    params, ctrl, f, amp, stand=stand, io_delay=delay, noisy=not moving
                )
                worst["dev"] = max(worst["dev"], r.max_deviation_a)
                worst["back"] = max(worst["back"], r.back_after_s)
                worst["bound"] = worst["bound"] or r.at_limit
                if moving:
                    worst["step_moving"] = max(worst["step_moving"], r.max_step_a)
                lines.append(
                    f"| {name} | {'2 N sine' if moving else 'rest, noise'} "
                    f"| {f.channel} {f.kind} x{f.samples} | {r.max_deviation_a:.3f} "
                    f"| {'yes' if r.at_limit else 'no'} "
                    f"| {r.max_step_a:.3f} ({r.ref_max_step_a:.3f}) "
                    f"| {r.back_after_s:.3f} | {r.flagged} |"
                )
    lines += [
        "",
        f"Worst: deviation {worst['dev']:.3f} A, step while moving {worst['step_moving']:.3f} A, "
        f"back after {worst['back']:.3f} s, a bound reached: {'yes' if worst['bound'] else 'no'}.",
    ]
    out = results_file.write("faults", "Sensor faults in the nonlinear loop", lines)
    print("\n".join(lines[-1:]))
    print(f"written {out}")


if __name__ == "__main__":
    main()
