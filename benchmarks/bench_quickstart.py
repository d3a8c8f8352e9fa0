"""The README's quick start timed on a fresh clone: set-up and run, the run alone, the tests.

Run: .venv/bin/python benchmarks/bench_quickstart.py [--skip-tests]
Clones this repository's HEAD into a temporary folder (a fresh HOME too, so nothing cached
helps), runs `bash scripts/run.sh` (creates .venv, installs, `cabledamp run`), then
`.venv/bin/cabledamp run` once more (the run alone) and `bash scripts/test.sh` (the test
command), and writes benchmarks/results/quickstart.md with the wall times and the machine.
Needs the package index (pip) like the quick start itself.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import results_file

ROOT = results_file.ROOT


def timed(cmd: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, str]:
    """Wall time of a command and the last line of its output (it must succeed)."""
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    lines = (out.stdout.strip() or out.stderr.strip()).splitlines()
    last = lines[-1] if lines else ""
    if out.returncode != 0:
        print(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stdout[-3000:]}{out.stderr}")
        last = f"FAILED (exit {out.returncode}): {last}"
    return dt, last


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-tests", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="cabledamp-quickstart-"))
    clone, home = tmp / "clone", tmp / "home"
    home.mkdir()
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["HOME"] = str(home)
    rows = [
        (
            "bash scripts/run.sh (venv, install, cabledamp run)",
            *timed(["bash", "scripts/run.sh"], clone, env),
        )
    ]
    rows.append(("cabledamp run (installed)", *timed([".venv/bin/cabledamp", "run"], clone, env)))
    if not args.skip_tests:
        rows.append(
            (
                "bash scripts/test.sh (the test command)",
                *timed(["bash", "scripts/test.sh"], clone, env),
            )
        )
    lines = [
        "A fresh clone of this commit, a fresh HOME, one run each.",
        "",
        "| command | wall time [s] | last line |",
        "| --- | ---: | --- |",
    ]
    lines += [f"| `{cmd}` | {dt:.0f} | {last[:80]} |" for cmd, dt, last in rows]
    out = results_file.write("quickstart", "Quick start on a fresh clone", lines)
    print(out.read_text())


if __name__ == "__main__":
    main()
