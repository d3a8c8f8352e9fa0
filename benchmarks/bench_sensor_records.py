"""`identify` and `diagnose` (open loop) on records read through encoders of 2^14 to 2^20 counts.

Run:
  .venv/bin/python benchmarks/bench_sensor_records.py --seeds 3

Writes benchmarks/results/NAME.md (default: sensor_records).

* identify (Sec. 2.1.3, Eqs. (14)-(23)): the drive-1 and drive-2 sweeps of ``cabledamp
  simulate-experiment`` (60 s at 1 kHz, noise x1) of a stand unlike the parameter file's
  (k_L x1.2, I_1 x0.8), read through ``enc_counts_1 = enc_counts_2 = N`` (the other sensor
  keys at their defaults: 1e-5 rad encoder noise, 2 um tracker noise in 1 um steps), identified
  from the file's values; the errors [%] against the stand's.  A continuous row (N = 0) is the
  reference.
* diagnose: records of the independent stand (`stands.independent_stand`: 16 s,
  its own drawn stand, excitation and noise levels) with no effect, dry friction or a current
  lag hidden, read through encoders of N counts and the default tracker; a seed's stand and
  noise are the same for every N (`make_record` draws them whatever the sensors), so only the
  readings' steps differ.
"""

from __future__ import annotations

import argparse
import math
import re
import time
from dataclasses import replace

import numpy as np
from results_file import write

from cabledamp.core.records import Record
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.parameters import load_params
from cabledamp.diagnosis.workflow import diagnose
from cabledamp.identification.cable_drive import identify
from cabledamp.numerics.experiments import sweep_experiment
from stands.independent_stand import make_record

COUNTS = (2**14, 2**16, 2**20)
REPORTED = ("k_L", "b_L", "I_1", "I_2", "k_t1", "k_t2")
EFFECTS: tuple[tuple[str, ...], ...] = ((), ("coulomb_friction",), ("actuator_lag",))


def counts_name(counts: int) -> str:
    """2^14, ..., or continuous."""
    return f"2^{round(math.log2(counts))}" if counts > 0 else "continuous"


def identify_rows(seeds: int, duration: float, out: list[str]) -> None:
    """The identification errors per encoder resolution and seed, and their RMS."""
    params = load_params()
    true = {**params, "k_L": 1.2 * params["k_L"], "I_1": 0.8 * params["I_1"]}
    out.append(f"## identify: two {duration:g} s sweeps, errors [%] against the stand's values")
    out.append("")
    out.append("| encoders [counts/rev] | seed | " + " | ".join(REPORTED) + " | time [s] |")
    out.append("| --- | ---: | " + " | ".join("---:" for _ in REPORTED) + " | ---: |")
    for counts in (0, *COUNTS):
        stand = {**true, "enc_counts_1": float(counts), "enc_counts_2": float(counts)}
        errors = []
        for seed in range(seeds):
            t0 = time.perf_counter()
            recs = [
                Record(f"drive{d}", sweep_experiment(stand, d, duration, seed=10 * seed + d))
                for d in (1, 2)
            ]
            got = identify(recs, params).parameters
            err = [100.0 * (got[k] / true[k] - 1.0) for k in REPORTED]
            errors.append(err)
            cells = " | ".join(f"{e:+.2f}" for e in err)
            line = f"| {counts_name(counts)} | {seed} | {cells} | {time.perf_counter() - t0:.1f} |"
            print(line, flush=True)
            out.append(line)
        rms = np.sqrt(np.mean(np.square(errors), axis=0))
        out.append(
            f"| {counts_name(counts)} | RMS | " + " | ".join(f"{e:.2f}" for e in rms) + " | |"
        )


def diagnose_rows(seeds: int, seed0: int, duration: float, out: list[str]) -> None:
    """diagnose's answers per hidden effect, seed and encoder resolution, and the counts."""
    defaults = Sensors.of(load_params())
    right = dict.fromkeys(COUNTS, 0)
    out += ["", f"## diagnose: independent-stand records of {duration:g} s", ""]
    head = " | ".join(f"{counts_name(c)}: answer (gap / floor)" for c in COUNTS)
    out.append(f"| hidden | seed | {head} | record |")
    out.append("| --- | ---: | " + " | ".join("---" for _ in COUNTS) + " | --- |")
    seconds = []
    for labels in EFFECTS:
        for k in range(seeds):
            seed = seed0 + k
            cells, acted = [], labels
            for counts in COUNTS:
                sensors = replace(defaults, enc_counts=(float(counts), float(counts)))
                rec = make_record(labels, np.random.default_rng(seed), duration, sensors=sensors)
                t0 = time.perf_counter()
                d = diagnose(rec.columns, rec.start)
                seconds.append(time.perf_counter() - t0)
                answer = list(d.missing_effects)
                acted = rec.labels
                right[counts] += [a for a in answer if a != "unexplained"] == list(rec.labels)
                ratio = d.gap_after / max(d.noise.gap_floor, 1e-30)
                cells.append(f"{', '.join(answer) or 'none'} ({ratio:.2f})")
                print(f"{labels} {seed} {counts_name(counts)}: {cells[-1]}", flush=True)
            desc = re.sub(r"[\w/-]+ encoders, ", "", rec.description.split("; effects")[0])
            hidden = " + ".join(acted) or "none"
            out.append(f"| {hidden} | {seed} | " + " | ".join(cells) + f" | {desc} |")
    n = len(EFFECTS) * seeds
    out.append("")
    out.append(
        "right answers (the named effects, 'unexplained' aside, exactly the hidden ones): "
        + ", ".join(f"{counts_name(c)} {right[c]}/{n}" for c in COUNTS)
        + f"; diagnose median {np.median(seconds):.1f} s, max {np.max(seconds):.1f} s a record"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per row")
    ap.add_argument("--seed", type=int, default=2718, help="first independent-stand seed")
    ap.add_argument("--identify-duration", type=float, default=60.0)
    ap.add_argument("--duration", type=float, default=16.0, help="diagnose records, s")
    ap.add_argument("--name", default="sensor_records", help="benchmarks/results/NAME.md")
    args = ap.parse_args()
    t0 = time.perf_counter()
    body: list[str] = []
    identify_rows(args.seeds, args.identify_duration, body)
    diagnose_rows(args.seeds, args.seed, args.duration, body)
    body += ["", f"{time.perf_counter() - t0:.0f} s in all."]
    title = "`identify` and `diagnose` on records of encoders of 2^14, 2^16 and 2^20 counts"
    print(f"written {write(args.name, title, body)}")


if __name__ == "__main__":
    main()
