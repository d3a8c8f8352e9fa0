"""Timing, calibration and a confusion matrix of `cabledamp diagnose`.

Run:
  .venv/bin/python benchmarks/bench_diagnose.py                 # wall time, 40 s record at 1 kHz
  .venv/bin/python benchmarks/bench_diagnose.py --calibrate 4   # thresholds, unexplained ratio
  .venv/bin/python benchmarks/bench_diagnose.py --confusion 4   # 4 records per hidden effect
  .venv/bin/python benchmarks/bench_diagnose.py --simulation    # the fits' simulation: VM, C

Each writes its Markdown tables to benchmarks/results/NAME.md (--name; default diagnose-speed,
diagnose-calibration, diagnose-confusion, diagnose-simulation).

Timing: `cabledamp diagnose` in a fresh process (Python start, imports, CSV read, the whole
workflow; --report adds the plots) on records written by `cabledamp simulate-experiment`.
Calibration: records of the hidden-effect family (`stands.cases`, our own
simulate-experiment, seeds other than the tests'); for each candidate the largest held-out
improvement it reached on noise alone, and the final model's gap over the record's noise floor
where the right effects were named (what UNEXPLAINED_RATIO must stay above).  Prints Markdown.
The independent records of `benchmarks/bench_independent.py` are never used here.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from results_file import write

TABLES: list[str] = []  # the Markdown this run writes into its results file


def out(text: str = "") -> None:
    """Print a line of the results and keep it for the results file."""
    print(text)
    TABLES.extend(text.splitlines() or [""])


def wall(cmd: list[str]) -> tuple[float, float]:
    """Wall and child CPU seconds of a command."""
    c0 = os.times()
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    c1 = os.times()
    return time.perf_counter() - t0, (c1.children_user - c0.children_user) + (
        c1.children_system - c0.children_system
    )


def timing(repeat: int) -> None:
    from cabledamp.derivation.parameters import load_params, to_toml

    tmp = tempfile.mkdtemp()
    py = [sys.executable, "-m", "cabledamp.cli"]
    rows = []
    for effect, extra in (("none", {}), ("measurement_delay", {"tau_d": 3e-3})):
        params = load_params()
        params.update(extra)
        pfile = os.path.join(tmp, f"{effect}.toml")
        with open(pfile, "w") as fh:
            fh.write(to_toml(params))
        rec = os.path.join(tmp, f"{effect}.csv")
        subprocess.run(
            py
            + ["simulate-experiment", "--params", pfile, "--experiment", "drive1"]
            + ["--duration", "40", "--out", rec],
            check=True,
            capture_output=True,
        )
        cmd = py + ["diagnose", "--data", rec, "--json", os.path.join(tmp, "d.json")]
        runs = [wall(cmd) for _ in range(repeat)]
        rows.append((f"`cabledamp diagnose` 40 s record, hidden: {effect}", runs))
        cmd_r = cmd + ["--report", os.path.join(tmp, "rep")]
        rows.append((f"same with `--report` (3 PNGs), hidden: {effect}", [wall(cmd_r)]))
    out(f"| step | wall [s] (best of {repeat}) | CPU [s] |")
    out("| --- | ---: | ---: |")
    for name, runs in rows:
        best = min(runs)
        out(f"| {name} | {best[0]:.1f} | {best[1]:.1f} |")
    out(f"\n{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end")


def calibrate(n: int, seed: int) -> None:
    """Thresholds and the unexplained ratio from records of the calibration family
    (`stands.cases`): n effect-free records and n per named effect."""
    from cabledamp.derivation.effects import FIT
    from cabledamp.diagnosis import candidates
    from cabledamp.diagnosis.locate import ratio_limit
    from cabledamp.diagnosis.workflow import diagnose
    from stands.cases import calibration_cases

    threshold = candidates.ENCODER_THRESHOLD
    candidates.ENCODER_THRESHOLD = float("inf")  # the encoders' improvements on x_n's selection
    best: dict[str, list[tuple[float, float]]] = {}
    encoders: dict[str, list[float]] = {}
    wrong: dict[str, list[tuple[float, float]]] = {}
    right_encoders: dict[str, list[float]] = {}
    ratios: dict[str, list[float]] = {}
    for case in calibration_cases(n, seed):
        effect = case.effect
        diag = diagnose(case.columns, case.start)
        if effect == "none":
            for c in diag.ranking:
                raw = 1.0 - c.gap / diag.gap_before
                best.setdefault(c.name, []).append((raw, c.improvement))
        for st in diag.steps:
            right = [c for c in st.ranking if c.name == effect and c.status == "ok"]
            if not st.effects and right and np.isfinite(right[0].encoder_improvement):
                right_encoders.setdefault(effect, []).append(right[0].encoder_improvement)
            # wrong candidates against a model that lacks nothing
            if set(st.effects) != ({effect} - {"none"}):
                continue
            for c in st.ranking:
                if c.name != effect and c.status != "failed" and np.isfinite(c.improvement):
                    wrong.setdefault(c.name, []).append(
                        (c.improvement, c.improvement if c.status == "ok" else -np.inf)
                    )
                finite = np.isfinite(c.encoder_improvement)
                if c.name != effect and c.status == "ok" and c.x_n_not_worse and finite:
                    encoders.setdefault(c.name, []).append(c.encoder_improvement)
        ratio = diag.noise.final_gap_over_floor
        right = diag.named == ([] if effect == "none" else [effect])
        if right:
            ratios.setdefault(effect, []).append(ratio)
        print(
            f"{effect:<18} -> {','.join(diag.missing_effects) or '[]':<30} gap "
            f"{diag.gap_before:.4f} -> {diag.gap_after:.4f}, final gap / floor {ratio:.2f}",
            flush=True,
        )
    out(
        f"\n| candidate | largest 1 - gap/gap_before on {n} clean records | largest penalized "
        "improvement | threshold |"
    )
    out("| --- | ---: | ---: | ---: |")
    for name, vals in best.items():
        raw = max(v[0] for v in vals if np.isfinite(v[0]))
        pen = max(v[1] for v in vals if np.isfinite(v[1]))
        out(f"| `{name}` | {raw:+.4f} | {pen:+.4f} | {FIT[name].threshold:.2f} |")
    out(
        "\n| candidate (not hidden), against a model lacking nothing (effect-free records and "
        "the round after the hidden effect) | refits | largest penalized improvement | of those "
        "distinguishable from absent | threshold |\n| --- | ---: | ---: | ---: | ---: |"
    )
    for name, vals in sorted(wrong.items()):
        ok = max(v[1] for v in vals)
        out(
            f"| `{name}` | {len(vals)} | {max(v[0] for v in vals):+.4f} | "
            f"{ok:+.4f} | {FIT[name].threshold:.2f} |".replace("-inf", "none")
        )
    out(
        "\n| candidate (not hidden, the model lacking nothing) | refits with x_n not worse | "
        "largest encoder improvement | ENCODER_THRESHOLD |\n| --- | ---: | ---: | ---: |"
    )
    for name, vals in sorted(encoders.items()):
        out(f"| `{name}` | {len(vals)} | {max(vals):+.4f} | {threshold:.2f} |")
    out(
        "\n| hidden effect, refit against the paper model | records | smallest encoder "
        "improvement |\n| --- | ---: | ---: |"
    )
    for name, vals in right_encoders.items():
        out(f"| `{name}` | {len(vals)} | {min(vals):+.4f} |")
    out(
        "\n| hidden (named right) | records | final gap / noise floor: median | largest | "
        "limit (`ratio_limit`) |\n| --- | ---: | ---: | ---: | ---: |"
    )
    for name, vals in ratios.items():
        out(
            f"| `{name}` | {len(vals)} | {np.median(vals):.2f} | {max(vals):.2f} | "
            f"{ratio_limit((name,)):.2f} |"
        )


def confusion(n: int, seed: int) -> None:
    from cabledamp.derivation.effects import EFFECT_NAMES
    from cabledamp.diagnosis.workflow import diagnose
    from stands.cases import confusion_matrix, format_confusion, make_case

    rng = np.random.default_rng(seed)
    pairs = []
    t0 = time.perf_counter()
    for _ in range(n):
        for effect in ("none", *EFFECT_NAMES):
            case = make_case(effect, rng)
            diag = diagnose(case.columns, case.start)
            pairs.append((effect, diag.named[0] if diag.named else "none"))
            print(
                f"{effect:<18} -> {diag.missing_effect:<18} gap {diag.gap_before:.4f} -> "
                f"{diag.gap_after:.4f}",
                flush=True,
            )
    out(f"\n{len(pairs)} records, {time.perf_counter() - t0:.0f} s\n")
    out("```text")
    out(format_confusion(*confusion_matrix(pairs)))
    out("```")


def simulation_speed(repeat: int) -> None:
    """One 40 s record's simulation as the fits run it: CasADi's virtual machine against the
    compiled chunks, without and with the sensitivities of a friction candidate's groups."""
    from cabledamp.derivation.parameters import load_params
    from cabledamp.diagnosis import outputs, record, refit
    from cabledamp.numerics import simulate as sim
    from cabledamp.numerics.experiments import sweep_experiment

    params = load_params()
    cols = sweep_experiment(params, 1, duration=40.0, seed=1)
    data = record.prepare(cols)
    p = dict(params)
    p.update(tau_c1=0.01, tau_c2=0.01)
    effects = ("coulomb_friction",)
    groups = refit.model_groups(effects, data)
    original = sim.simulate_sensitivities
    out("| simulation of a 40 s record | virtual machine [s] | compiled [s] |")
    out("| --- | ---: | ---: |")
    for label, g in (("outputs", ()), (f"outputs and {len(groups)} sensitivity groups", groups)):
        row = []
        for native in (False, True):

            def run(*a: object, _native: bool = native, **k: object):  # type: ignore[no-untyped-def]
                k["native"] = _native
                return original(*a, **k)  # type: ignore[arg-type]

            outputs.simulate_sensitivities = run  # type: ignore[assignment]
            outputs.simulate_outputs(effects, p, data, g)  # builds (and compiles) once
            t0 = time.perf_counter()
            for _ in range(repeat):
                outputs.simulate_outputs(effects, p, data, g)
            row.append((time.perf_counter() - t0) / repeat)
        outputs.simulate_sensitivities = original
        out(f"| {label} | {row[0]:.3f} | {row[1]:.3f} |")
    out(f"\nload average {os.getloadavg()[0]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--calibrate", type=int, metavar="N", help="N clean records")
    ap.add_argument("--confusion", type=int, metavar="N", help="N records per hidden effect")
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--simulation", action="store_true", help="time the fits' simulation")
    ap.add_argument("--name", help="writes benchmarks/results/NAME.md (default: by the mode)")
    args = ap.parse_args()
    if args.simulation:
        simulation_speed(max(args.repeat, 3))
        name, title = "diagnose-simulation", "The fits' simulation of a 40 s record"
    elif args.calibrate:
        calibrate(args.calibrate, args.seed)
        name = "diagnose-calibration"
        title = f"Calibration of `cabledamp diagnose` on its own simulator, seed {args.seed}"
    elif args.confusion:
        confusion(args.confusion, args.seed)
        name = "diagnose-confusion"
        title = f"Confusion matrix of `cabledamp diagnose` on its own simulator, seed {args.seed}"
    else:
        timing(args.repeat)
        name, title = "diagnose-speed", "Wall time of `cabledamp diagnose`"
    while TABLES and not TABLES[0]:
        TABLES.pop(0)
    print(f"written {write(args.name or name, title, TABLES)}")


if __name__ == "__main__":
    main()
