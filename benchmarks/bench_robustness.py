"""The embedded controller over the whole uncertainty box, and the friction answers compared.

    .venv/bin/python benchmarks/bench_robustness.py [--params P] [--draws 100] [--quick]

On the nonlinear model (`control.robustness.nonlinear_check`: Eqs. (1)-(6) with actuator_lag
and coulomb_friction as each case needs, the stand's delay beyond the design's):

1. the default controller in every corner of the default box with the drives' I and k_t
   errors independent (2^8 = 256 corners), and ``--draws`` uniform random draws;
2. the same controller at the corners (drives' errors together, 64) with a 1 N sine instead
   of the 2 N of the criteria (friction matters more at small amplitude);
3. the friction answers at the 64 corners: none (default), a leak on the tip-force estimate
   (10 ms), dry-friction compensation with tau_c = 7.5 mN m and with 15 mN m;
4. the delay-free design of the paper's experiment (30/35/40 Hz) with the fast observer
   (sigma_i = 0.05 A), for comparison.

Prints Markdown tables (docs/robustness.md) with the wall time of each part.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cabledamp.control import embedded as em
from cabledamp.control import robustness as rb
from cabledamp.derivation.parameters import load_params


def summarize(name: str, outs: list[rb.Outcome], seconds: float) -> str:
    """One row: cases met, worst of each criterion."""
    fin = [o for o in outs if np.isfinite(o.ripple_m)]
    worst_ripple = max((o.ripple_m for o in fin), default=float("inf")) * 1e6
    worst_res = max(o.resonance_db for o in outs)
    worst_band = max(o.band_db for o in outs)
    i_peak = max(o.i_peak for o in outs)
    faults = sum(o.faults for o in outs)
    n_ok = sum(o.passed for o in outs)
    return (
        f"| {name} | {n_ok} / {len(outs)} | {worst_ripple:.3g} | {worst_res:.1f} | "
        f"{worst_band:.1f} | {i_peak:.3g} | {faults} | {seconds:.0f} |"
    )


def run(ctrl: em.EmbeddedController, params: dict, cases: list[rb.Case], **kw) -> tuple:
    t0 = time.perf_counter()
    outs = [rb.nonlinear_check(ctrl, params, c, **kw) for c in cases]
    return outs, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="first 8 cases of each part only")
    args = ap.parse_args()
    params = load_params(args.params)
    box = rb.Box()
    cut = slice(0, 8) if args.quick else slice(None)
    ctrl = em.design_embedded_controller(params)
    print(
        "| controller / cases | met | worst ripple [um] | worst resonance [dB] | "
        "worst 2-15 Hz [dB] | peak current at rest [A] | false faults | time [s] |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    corners8 = rb.corners(box, per_drive=True)[cut]
    outs, sec = run(ctrl, params, corners8)
    print(summarize(f"default, {len(corners8)} corners (drives independent)", outs, sec))
    failed = [o.row() for o in outs if not o.passed]
    draws = rb.draws(box, args.draws)[cut]
    outs_d, sec = run(ctrl, params, draws)
    print(summarize(f"default, {len(draws)} random draws", outs_d, sec))
    failed += [o.row() for o in outs_d if not o.passed]
    corners = rb.corners(box)[cut]
    outs, sec = run(ctrl, params, corners, sine_amp=1.0)
    print(summarize(f"default, {len(corners)} corners, 1 N sine", outs, sec))
    failed_1n = [o.row() for o in outs if not o.passed]
    variants = {
        "leak on the force estimate, 10 ms": {"force_leak_s": 0.01},
        "friction compensation 7.5 mN m": {"friction_comp": (0.0075, 0.0075)},
        "friction compensation 15 mN m": {"friction_comp": (0.015, 0.015)},
    }
    for name, kw in variants.items():
        c = em.design_embedded_controller(params, **kw)  # type: ignore[arg-type]
        outs, sec = run(c, params, corners)
        print(summarize(f"{name}, {len(corners)} corners", outs, sec))
    old = em.design_embedded_controller(
        dict(params, n_delay=0), design="experiment", noise={"sigma_i": 0.05}
    )
    outs, sec = run(old, params, corners)
    print(summarize(f"delay-free experiment design, {len(corners)} corners", outs, sec))
    print()
    print(f"default controller, cases missing a criterion (2 N): {len(failed)}")
    for r in failed:
        print(f"- {r}")
    print(f"default controller, corners missing a criterion with a 1 N sine: {len(failed_1n)}")
    for r in failed_1n:
        print(f"- {r['case']}: band {r['band_db']:.2f} dB, ripple {r['ripple_um']:.2f} um")
    print()
    print("| break | gain margin | phase margin [deg] | delay margin [ms] | disk alpha |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for m in rb.all_margins(ctrl):
        print(
            f"| {m.where} | {m.gain_margin:.3g} | {m.phase_margin_deg:.1f} | "
            f"{m.delay_margin_s * 1e3:.3g} | {m.disk_alpha:.3g} |"
        )


if __name__ == "__main__":
    main()
