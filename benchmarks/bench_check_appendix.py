"""Wall time of `cabledamp check-appendix` (full check, fresh process) and of its parts.

Run: .venv/bin/python benchmarks/bench_check_appendix.py [--repeat N]
Prints a Markdown table (the README's paper-checks section quotes it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    out = os.path.join(tempfile.mkdtemp(), "c.json")
    rows = []
    cmd = [sys.executable, "-m", "cabledamp.cli", "check-appendix", "--json", out]
    times = [wall(cmd) for _ in range(args.repeat)]
    rows.append(("cabledamp check-appendix --json c.json (fresh process)", times))
    cmd = [sys.executable, "-c", "import cabledamp.derivation.appendix_check"]
    rows.append(
        (
            "import only (python start + sympy/casadi import)",
            [wall(cmd) for _ in range(args.repeat)],
        )
    )
    cmd = [sys.executable, "-m", "cabledamp.cli", "modes"]
    rows.append(("cabledamp modes", [wall(cmd) for _ in range(args.repeat)]))
    cmd = [sys.executable, "-m", "cabledamp.cli", "calibrate-geometry"]
    rows.append(("cabledamp calibrate-geometry", [wall(cmd) for _ in range(args.repeat)]))
    print(f"machine: {os.cpu_count()} cores; {args.repeat} runs each\n")
    print("| command | min [s] | median [s] | max [s] |")
    print("| --- | --- | --- | --- |")
    for name, t in rows:
        t = sorted(t)
        print(f"| {name} | {t[0]:.2f} | {t[len(t) // 2]:.2f} | {t[-1]:.2f} |")


if __name__ == "__main__":
    main()
