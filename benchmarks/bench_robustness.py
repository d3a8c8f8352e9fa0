"""The embedded controller over the whole uncertainty box, and the friction answers compared.

    .venv/bin/python benchmarks/bench_robustness.py [--params P] [--draws 100] [--quick]
        [--out benchmarks/results/robustness.md]

On the nonlinear model (`control.robustness.nonlinear_check`: Eqs. (1)-(6) with actuator_lag
and coulomb_friction as each case needs, the stand's delay beyond the design's), each part
with the sines at 2 N and at 0.5 N (`robustness.SINE_AMPLITUDES`, each amplitude checked on
its own):

1. the default controller in every corner of the default box with the drives' I and k_t
   errors independent (2^8 = 256 corners), and ``--draws`` uniform random draws;
2. the same controller at the corners (drives' errors together, 64) with a 1 N sine;
3. the friction answers at the 64 corners: none (default), a leak on the tip-force estimate
   (10 ms), dry-friction compensation with tau_c = 7.5 mN m and with 15 mN m;
4. the delay-free design of the paper's experiment (30/35/40 Hz) with the fast observer
   (sigma_i = 0.05 A), for comparison;
5. the reasons of the corners that miss a reduction at 0.5 N (`robustness.shortfalls`).

Prints Markdown tables (docs/robustness.md) with the wall time of each part and writes them
to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from cabledamp.control import embedded as em
from cabledamp.control import robustness as rb
from cabledamp.derivation.parameters import load_params

HEAD = (
    "| controller / cases | sine | met | worst ripple [um] | worst resonance [dB] | "
    "worst 2-15 Hz [dB] | peak current at rest [A] | false faults | time [s] |\n"
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
)


def summarize(name: str, outs: list[rb.Outcome], seconds: float, k: int = 0) -> str:
    """One row at the k-th sine amplitude: cases met, worst of each criterion."""
    fin = [o for o in outs if np.isfinite(o.ripple_m)]
    worst_ripple = max((o.ripple_m for o in fin), default=float("inf")) * 1e6
    worst_res = max(o.sines[k].resonance_db for o in outs)
    worst_band = max(o.sines[k].band_db for o in outs)
    i_peak = max(o.i_peak for o in outs)
    faults = sum(o.pulse_faults + o.sines[k].faults for o in outs)
    n_ok = sum(o.met_at(k) for o in outs)
    amp = outs[0].sines[k].amplitude
    return (
        f"| {name} | {amp:g} N | {n_ok} / {len(outs)} | {worst_ripple:.3g} | {worst_res:.1f} | "
        f"{worst_band:.1f} | {i_peak:.3g} | {faults} | {seconds:.0f} |"
    )


def run(ctrl: em.EmbeddedController, params: dict, cases: list[rb.Case], **kw) -> tuple:
    t0 = time.perf_counter()
    kw.setdefault("sine_amps", rb.SINE_AMPLITUDES)
    outs = [rb.nonlinear_check(ctrl, params, c, **kw) for c in cases]
    return outs, time.perf_counter() - t0


def rows(name: str, outs: list[rb.Outcome], seconds: float) -> list[str]:
    """A row per sine amplitude (the time is the part's, all amplitudes)."""
    return [summarize(name, outs, seconds, k) for k in range(len(outs[0].sines))]


def parts(params: dict, args: argparse.Namespace) -> list[str]:
    """Every part's table rows and the lists of failed cases and shortfalls."""
    box = rb.Box()
    cut = slice(0, 8) if args.quick else slice(None)
    ctrl = em.design_embedded_controller(params)
    out = [HEAD]
    corners8 = rb.corners(box, per_drive=True)[cut]
    outs, sec = run(ctrl, params, corners8)
    out += rows(f"default, {len(corners8)} corners (drives independent)", outs, sec)
    failed = [o for o in outs if not o.passed_all]
    draws = rb.draws(box, args.draws)[cut]
    outs_d, sec = run(ctrl, params, draws)
    out += rows(f"default, {len(draws)} random draws", outs_d, sec)
    failed += [o for o in outs_d if not o.passed_all]
    corners = rb.corners(box)[cut]
    outs_1, sec = run(ctrl, params, corners, sine_amps=(1.0,))
    out += rows(f"default, {len(corners)} corners", outs_1, sec)
    variants = {
        "default": {},
        "leak on the force estimate, 10 ms": {"force_leak_s": 0.01},
        "friction compensation 7.5 mN m": {"friction_comp": (0.0075, 0.0075)},
        "friction compensation 15 mN m": {"friction_comp": (0.015, 0.015)},
    }
    outs_c: list[rb.Outcome] = []
    for name, kw in variants.items():
        c = em.design_embedded_controller(params, **kw)  # type: ignore[arg-type]
        outs, sec = run(c, params, corners)
        outs_c = outs if name == "default" else outs_c
        out += rows(f"{name}, {len(corners)} corners", outs, sec)
    old = em.design_embedded_controller(
        dict(params, n_delay=0), design="experiment", noise={"sigma_i": 0.05}
    )
    outs, sec = run(old, params, corners)
    out += rows(f"delay-free experiment design, {len(corners)} corners", outs, sec)
    out += ["", f"default controller, cases missing a criterion at some amplitude: {len(failed)}"]
    out += [f"- {o.case.name}: {o.failing(0)} at 2 N, {o.failing(1)} at 0.5 N" for o in failed]
    missed_1 = [o for o in outs_1 if not o.passed]
    out += ["", f"default controller, corners missing a criterion with a 1 N sine: {len(missed_1)}"]
    out += [
        f"- {o.case.name}: {o.failing(0)}, band {o.band_db:.2f} dB, "
        f"ripple {o.ripple_m * 1e6:.2f} um"
        for o in missed_1
    ]
    out += ["", f"default controller, {len(corners)} corners: reductions missed, with the reason:"]
    for o in outs_c:
        out += [f"- `{s.case}`: {s.reason}" for s in rb.shortfalls(ctrl, params, o)]
    out += ["", "| break | gain margin | phase margin [deg] | delay margin [ms] | disk alpha |"]
    out += ["| --- | ---: | ---: | ---: | ---: |"]
    out += [
        f"| {m.where} | {m.gain_margin:.3g} | {m.phase_margin_deg:.1f} | "
        f"{m.delay_margin_s * 1e3:.3g} | {m.disk_alpha:.3g} |"
        for m in rb.all_margins(ctrl)
    ]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="first 8 cases of each part only")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "robustness.md"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    lines = parts(load_params(args.params), args)
    lines += ["", f"total {time.perf_counter() - t0:.0f} s"]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
