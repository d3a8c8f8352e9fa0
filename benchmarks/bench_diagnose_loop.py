"""`cabledamp diagnose --controller` on closed-loop shaker records (Sec. 4) of the independent
simulator, with the checked-in generated C controller in the loop.

Run:
  .venv/bin/python benchmarks/bench_diagnose_loop.py --seeds 2

Writes benchmarks/results/diagnose_closed_loop.md (--name): one row per record -- the hidden
effect and its form, what `diagnose` named, the held-out gap before -> after, right or wrong,
and the seconds of the record's simulation and of `diagnose` (a fresh process each).

The records come from `stands.independent_loop` (the hand-written stand of
`independent_stand`, its effects in their own forms, the stand's parameters +-10 % around the
parameter file, the generated C through ctypes, quantized encoders inside the loop), never from
cabledamp's own closed-loop simulation.  Scoring: right when the named effects are exactly the
hidden one ("none": nothing named; "unexplained" counts as named).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import results_file

from cabledamp.core.records import write_record
from cabledamp.derivation.parameters import to_toml
from stands.independent_loop import (
    ENCODER_BITS,
    CController,
    ClosedLoopRecord,
    make_loop_record,
)

CASES = ("none", "coulomb_friction", "actuator_lag", "measurement_delay", "second_beam_mode")
SEED = 2323  # never used to tune the diagnosis


def effect_form(rec_effects: dict[str, dict]) -> str:
    """The hidden effect's form and magnitude, short."""
    out = []
    for name, e in rec_effects.items():
        if name == "coulomb_friction":
            out.append(
                f"{e['form']} (v_s {e['v_s']:.3g} rad/s), "
                f"{1e3 * e['tau1']:.1f} / {1e3 * e['tau2']:.1f} mN m"
            )
        elif name == "actuator_lag":
            out.append(f"order {e['order']}, {1e3 * e['T1']:.2f} / {1e3 * e['T2']:.2f} ms")
        elif name == "measurement_delay":
            out.append(f"{1e3 * e['tau']:.2f} ms")
        elif name == "second_beam_mode":
            out.append(f"{e['form']}, {e['f2']:.1f} Hz")
        else:
            out.append(str(e.get("form", "")))
    return "; ".join(out) or "-"


def diagnose(rec_path: Path, controller: Path, out: Path, params: Path | None) -> dict:
    """`cabledamp diagnose --data REC --controller DIR --json OUT` in a fresh process."""
    cmd = [sys.executable, "-m", "cabledamp.cli", "diagnose", "--data", str(rec_path)]
    cmd += ["--controller", str(controller), "--json", str(out)]
    if params is not None:
        cmd += ["--params", str(params)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        return {"error": f"exit {done.returncode}: {last}", "seconds": seconds}
    result = json.loads(out.read_text())
    result["seconds"] = seconds
    return result


def supports_controller() -> bool:
    """Whether this `cabledamp diagnose` has --controller."""
    cmd = [sys.executable, "-m", "cabledamp.cli", "diagnose", "--help"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    return done.returncode == 0 and "--controller" in done.stdout


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=1, help="records per case")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--duration", type=float, default=24.0)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--controller", default=str(results_file.ROOT / "generated"))
    ap.add_argument(
        "--given-params",
        action="store_true",
        help="pass --params: the file's values with the beam as measured (default: the "
        "controller folder's parameter set)",
    )
    ap.add_argument("--keep", metavar="DIR", help="keep the records (CSV, TOML, JSON) in DIR")
    ap.add_argument("--name", default="diagnose_closed_loop")
    ap.add_argument(
        "--bits",
        default=None,
        help="LO,HI: encoders of 2^b counts, b drawn in [LO, HI] (default: the record "
        "generator's range)",
    )
    args = ap.parse_args()
    args.bits = tuple(int(b) for b in args.bits.split(",")) if args.bits else ENCODER_BITS
    return args


def row(case: str, rec: ClosedLoopRecord, r: dict, record_s: float) -> tuple[str, bool]:
    """One table row and whether the answer is right."""
    hidden = list(rec.labels)
    if "error" in r:
        named, gaps, right = r["error"], "-", False
    else:
        right = sorted(r["missing_effects"]) == sorted(hidden)
        named = ", ".join(r["missing_effects"]) or "none"
        gaps = f"{r['gap_before']:.4f} -> {r['gap_after']:.4f}"
    cells = [
        case,
        effect_form(rec.effects),
        named,
        gaps,
        "right" if right else "wrong",
        f"{int(np.count_nonzero(rec.fault_flags))}",
        f"{record_s:.1f}",
        f"{r['seconds']:.1f}",
    ]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |", right


def main() -> None:
    args = parse_args()
    ctrl = CController(Path(args.controller))
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-loop-"))
    folder.mkdir(parents=True, exist_ok=True)
    can_diagnose = supports_controller()
    if not can_diagnose:
        print("this cabledamp diagnose has no --controller: writing the records only")
    lines = [
        f"Records: {args.duration:g} s, seed {args.seed}, {args.seeds} per case; controller "
        f"`{Path(args.controller).name}/` (generated C through ctypes, Ts {1e3 * ctrl.Ts:g} ms, "
        f"I/O delay {ctrl.io_delay}); encoders of 2^{args.bits[0]} to 2^{args.bits[1]} counts; "
        "`diagnose --controller` "
        + (
            "with `--params` (beam as measured)." if args.given_params else "with its folder's set."
        ),
        "",
        "| hidden | form | missing_effects | gap before -> after | answer | faulty samples "
        "| record [s] | diagnose [s] |",
        "| --- | --- | --- | --- | --- | ---: | ---: | ---: |",
    ]
    n_right = n_all = 0
    for i, case in enumerate(args.cases):
        for s in range(args.seeds):
            rng = np.random.default_rng([args.seed, i, s])
            labels = () if case == "none" else (case,)
            t0 = time.perf_counter()
            rec = make_loop_record(labels, rng, ctrl, duration=args.duration, bits=args.bits)
            record_s = time.perf_counter() - t0
            stem = folder / f"{case}-{s}"
            write_record(stem.with_suffix(".csv"), rec.columns)
            stem.with_suffix(".toml").write_text(to_toml(rec.start))
            print(f"{case} {s}: {rec.description} ({record_s:.1f} s)", flush=True)
            if not can_diagnose:
                continue
            params = stem.with_suffix(".toml") if args.given_params else None
            r = diagnose(
                stem.with_suffix(".csv"), Path(args.controller), stem.with_suffix(".json"), params
            )
            text, right = row(case, rec, r, record_s)
            n_right += right
            n_all += 1
            lines.append(text)
            print(text, flush=True)
    if not can_diagnose:
        print(f"records in {folder}")
        sys.exit(2)
    lines += ["", f"Right: {n_right} of {n_all}."]
    out = results_file.write(
        args.name, "`cabledamp diagnose --controller` on closed-loop records", lines
    )
    print(f"written {out}")


if __name__ == "__main__":
    main()
