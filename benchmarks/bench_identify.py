"""Time to identify from a 60 s, 1 kHz record (the paper's experiment length and rate).

    .venv/bin/python benchmarks/bench_identify.py [--params P] [--duration 60] [--repeat 3]

Simulates the drive-1 and drive-2 sweep records (`cabledamp simulate-experiment`, noise x1) for
the parameter set, then times, best of ``--repeat``:

* ``identify`` on one record and on both (filtering, derivatives, exact geometry through
  CasADi, the three least-squares problems with HAC standard errors, the Eq. (21) rank check);
* ``verify`` on both (the sub-model and whole-model simulations of Figs. 6-11);
* the plots of ``--report``.

Prints a Markdown table (the README's) and the identification errors against the true values.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable

from cabledamp.core.records import Record
from cabledamp.derivation.parameters import load_params
from cabledamp.identification.cable_drive import IDENTIFIED, identify, verify
from cabledamp.numerics.experiments import sweep_experiment
from cabledamp.reports.identification import write_plots


def best_of(repeat: int, fn: Callable[[], object]) -> tuple[float, object]:
    """Smallest wall time of ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter file (default: bundled)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    params = load_params(args.params)
    true = {**params, "k_L": 1.2 * params["k_L"], "I_1": 0.8 * params["I_1"]}
    records = [
        Record(f"drive{d}", sweep_experiment(true, d, args.duration, noise=1.0, seed=d))
        for d in (1, 2)
    ]
    n = len(records[0])
    rows = []
    t1, _ = best_of(args.repeat, lambda: identify(records[:1], params))
    rows.append(("identify, one record", t1))
    t2, result = best_of(args.repeat, lambda: identify(records, params))
    rows.append(("identify, both records", t2))
    t3, ver = best_of(args.repeat, lambda: verify(params, result, records))  # type: ignore[arg-type]
    rows.append(("verify (Figs. 6-11 simulations), both records", t3))
    with tempfile.TemporaryDirectory() as tmp:
        t4, _ = best_of(1, lambda: write_plots(tmp, ver))  # type: ignore[arg-type]
    rows.append(("plots (6 PNG)", t4))
    print(f"records: 2 x {n} samples ({args.duration:g} s at {records[0].fs:g} Hz)\n")
    print("| step | wall time [s] |")
    print("| --- | ---: |")
    for name, sec in rows:
        print(f"| {name} | {sec:.2f} |")
    print("\n| parameter | true | identified | error |")
    print("| --- | ---: | ---: | ---: |")
    for key in IDENTIFIED:
        got = result.parameters[key]  # type: ignore[attr-defined]
        print(f"| {key} | {true[key]:.5g} | {got:.5g} | {100 * (got / true[key] - 1):+.2f} % |")


if __name__ == "__main__":
    main()
