"""`cabledamp commission` on stands of the independent simulator, each with one hidden effect
or none: the identified keys against the truth, the effect named, and the generated C run on
the *true* stand (`independent_loop.sine_reduction`) against the report's prediction at 5 Hz,
the resonance and 15 Hz.

Run: .venv/bin/python benchmarks/bench_commission.py [--stands 3] [--seed 1]
Writes benchmarks/results/commission.md.  Each stand: one 12 s record (a sweep on drive 1 then
drive 2; stands whose drawn excitation is another are skipped), the SIL and PIL left out.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import results_file

from cabledamp import api
from cabledamp.core.records import write_record
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.parameters import load_params, to_toml
from stands import independent_loop as il
from stands.independent_stand import Stand, make_record

EFFECTS = ((), ("actuator_lag",), ("coulomb_friction",))
AMPLITUDE = 2.0


def _stand(labels: tuple[str, ...], seed: int) -> tuple[object, int]:
    """The first record from ``seed`` on that sweeps both drives (and a smooth friction)."""
    while True:
        rec = make_record(labels, np.random.default_rng(seed), duration=12.0)
        fr = rec.effects.get("coulomb_friction")
        if rec.description.startswith("sweep both") and (fr is None or fr["form"] == "tanh"):
            return rec, seed
        seed += 1


def one(labels: tuple[str, ...], seed: int, work: Path) -> list[str]:
    """The row of one stand."""
    rec, seed = _stand(labels, seed)
    write_record(work / "rec.csv", rec.columns)
    (work / "stand.toml").write_text(to_toml(rec.start), encoding="utf-8")
    t0 = time.perf_counter()
    c = api.commission(
        [work / "rec.csv"], load_params(work / "stand.toml"), work / "out", sil=False, pil=False
    )
    seconds = time.perf_counter() - t0
    kl = 100 * (c.merged.params["k_L"] / rec.truth["k_L"] - 1)
    bl = 100 * (c.merged.params["b_L"] / rec.truth["b_L"] - 1)
    stand = Stand(dict(rec.truth), rec.effects)
    stand.reference()
    ctrl = il.CController(work / "out" / "generated")
    steps = Sensors.of(load_params(work / "out" / "parameters.toml")).steps
    p = c.prediction
    cells = []
    for f in (5.0, p.f_resonance_hz, 15.0):
        true_db = il.sine_reduction(stand, ctrl, f, AMPLITUDE, steps)
        cells.append(f"{p.at(f):.1f} / {true_db:.1f}")
    named = ", ".join(c.merged.effects) or "none"
    return [
        f"| {seed} | {', '.join(labels) or 'none'} | {named} | {kl:+.2f} | {bl:+.2f} | "
        + " | ".join(cells)
        + f" | {c.verdict} | {seconds:.0f} |"
    ]


def main() -> None:
    """Commission the stands and write the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stands", type=int, default=3, help="stands, cycling over the effects")
    ap.add_argument("--seed", type=int, default=1, help="first seed")
    args = ap.parse_args()
    rows = [
        "| seed | hidden | named | k_L err % | b_L err % | 5 Hz pred / true [dB] | "
        "resonance pred / true [dB] | 15 Hz pred / true [dB] | verdict | s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for k in range(args.stands):
        with tempfile.TemporaryDirectory(prefix="bench-commission-") as tmp:
            rows += one(EFFECTS[k % len(EFFECTS)], args.seed + 100 * k, Path(tmp))
            print(rows[-1], flush=True)
    body = [
        "Independent-simulator stands, one 12 s record each (a sweep on drive 1 then drive 2), "
        f"{AMPLITUDE:g} N sine tip force. pred: the report's prediction (the corrected model in "
        "closed loop); true: the generated C on the true stand. Time: the commissioning alone "
        "(no SIL, PIL).",
        "",
        *rows,
    ]
    print(results_file.write("commission", "commission on independent stands", body))


if __name__ == "__main__":
    main()
