"""Wall time of quick console commands in fresh processes: min / median / max of N runs.

.venv/bin/python benchmarks/bench_cli.py --repeat 5
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(args: list[str], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "cabledamp.cli", *args],
            cwd=ROOT,
            check=False,
            capture_output=True,
        )
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    n = parser.parse_args().repeat
    with tempfile.TemporaryDirectory() as tmp:
        cases = [
            ("cabledamp --help", ["--help"]),
            ("cabledamp generate --help", ["generate", "--help"]),
            ("cabledamp generate --check (generated/ up to date)", ["generate", "--check"]),
            ("cabledamp params", ["params"]),
            ("cabledamp check-appendix --json", ["check-appendix", "--json", f"{tmp}/c.json"]),
        ]
        print("| command | min [s] | median [s] | max [s] |")
        print("| --- | ---: | ---: | ---: |")
        for label, args in cases:
            t = timed(args, n)
            print(f"| `{label}` | {min(t):.3f} | {statistics.median(t):.3f} | {max(t):.3f} |")


if __name__ == "__main__":
    main()
