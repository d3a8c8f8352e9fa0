"""Wall time of quick console commands in fresh processes, from a fresh clone with a fresh HOME.

.venv/bin/python benchmarks/bench_cli.py --repeat 5 [--name cli]

The committed state of the repository is cloned (``git clone``) into a temporary folder and run
from there with ``HOME`` set to an empty temporary folder (no ~/.cache, no configuration): the
clone's own sources are imported, through a path finder like the one of an editable install, in
a virtual environment that borrows the installed dependencies of this one.  When the clone's
generated/ is not up to date with its sources (a commit that changed them without
regenerating), it is regenerated in the clone first and the clone's __pycache__ folders are
removed, so that ``generate --check`` is timed on the up-to-date path.  The first run of each
command is the cold one (the clone's modules are compiled then); min / median / max are over
the later runs (``generate --check`` runs first, on a clone with no compiled module).  Writes
benchmarks/results/NAME.md with the machine it ran on.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FINDER = '''"""cabledamp from the clone at {clone} (like an editable install)."""
import importlib.util
import sys

ROOTS = {{"cabledamp": "{clone}/cabledamp", "cabledamp.templates": "{clone}/templates"}}


class CloneFinder:
    @classmethod
    def find_spec(cls, fullname, path=None, target=None):
        if fullname not in ROOTS:
            return None
        root = ROOTS[fullname]
        return importlib.util.spec_from_file_location(
            fullname, root + "/__init__.py", submodule_search_locations=[root]
        )


sys.meta_path.insert(0, CloneFinder)
'''


def machine() -> dict[str, str]:
    """CPU model, cores, load, Python and OS of this machine."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        load = "unknown"
    return {
        "CPU": model,
        "cores": str(os.cpu_count()),
        "load (1 min) before the runs": load,
        "Python": platform.python_version(),
        "OS": platform.platform(),
    }


def fresh_clone(tmp: Path) -> tuple[Path, Path, dict[str, str]]:
    """(clone, its Python, the environment with a fresh HOME) in ``tmp``."""
    clone = tmp / "clone"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    (site / "_cabledamp_clone.py").write_text(FINDER.format(clone=clone))
    (site / "_cabledamp_clone.pth").write_text("import _cabledamp_clone\n")
    (site / "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    version = tomllib.loads((clone / "pyproject.toml").read_text())["project"]["version"]
    info = site / f"cabledamp-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: cabledamp\nVersion: {version}\n")
    home = tmp / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XDG_", "PYTHON"))}
    env["HOME"] = str(home)
    return clone, python, env


def run(python: Path, args: list[str], clone: Path, env: dict[str, str]) -> tuple[float, int, str]:
    """(wall time, exit status, output) of ``cabledamp ARGS`` in the clone."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [str(python), "-m", "cabledamp.cli", *args],
        cwd=clone,
        env=env,
        check=False,
        capture_output=True,
        text=True,
    )
    return time.perf_counter() - t0, proc.returncode, proc.stdout + proc.stderr


def drop_bytecode(clone: Path) -> None:
    for cache in clone.rglob("__pycache__"):
        shutil.rmtree(cache, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per command after the cold one")
    parser.add_argument("--name", default="cli", help="writes benchmarks/results/NAME.md")
    opts = parser.parse_args()
    info = machine()
    with tempfile.TemporaryDirectory(prefix="cabledamp-bench-") as tmp_name:
        tmp = Path(tmp_name)
        clone, python, env = fresh_clone(tmp)
        commit = subprocess.run(
            ["git", "-C", str(clone), "rev-parse", "--short", "HEAD"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
        _, code, out = run(python, ["generate", "--check"], clone, env)
        state = "up to date as committed"
        if code != 0:
            state = "stale as committed; regenerated in the clone before timing"
            _, gen_code, gen_out = run(python, ["generate"], clone, env)
            if gen_code != 0:
                sys.exit(f"cabledamp generate failed in the clone:\n{gen_out}")
        drop_bytecode(clone)
        cases = [
            ("cabledamp generate --check (generated/ up to date)", ["generate", "--check"]),
            ("cabledamp --help", ["--help"]),
            ("cabledamp generate --help", ["generate", "--help"]),
            ("cabledamp params", ["params"]),
            ("cabledamp check-appendix --json", ["check-appendix", "--json", f"{tmp}/c.json"]),
        ]
        rows = []
        for k, (label, args) in enumerate(cases):
            home = tmp / f"home{k}"  # an empty HOME for each command
            home.mkdir()
            case_env = {**env, "HOME": str(home)}
            cold, code, out = run(python, args, clone, case_env)
            if code != 0:
                sys.exit(f"{label} exited {code}:\n{out}")
            warm = [run(python, args, clone, case_env)[0] for _ in range(opts.repeat)]
            left = ", ".join(sorted(p.name for p in home.iterdir())) or "nothing"
            rows.append((label, cold, warm, left))
    lines = [
        "# Console commands from a fresh clone with a fresh HOME",
        "",
        f"`.venv/bin/python benchmarks/bench_cli.py --repeat {opts.repeat} --name {opts.name}`, "
        f"commit {commit}; generated/ {state}. Fresh processes; the first run of each command "
        f"is the cold one (the clone's modules compiled then; `generate --check` runs first), "
        f"min / median / max over the "
        f"{opts.repeat} runs after it; each command has an empty HOME of its own.",
        "",
        "| machine | |",
        "| --- | --- |",
        *(f"| {k} | {v} |" for k, v in info.items()),
        "",
        "| command | cold [s] | min [s] | median [s] | max [s] | left in HOME |",
        "| --- | ---: | ---: | ---: | ---: | --- |",
    ]
    for label, cold, warm, left in rows:
        lines.append(
            f"| `{label}` | {cold:.3f} | {min(warm):.3f} | {statistics.median(warm):.3f} | "
            f"{max(warm):.3f} | {left} |"
        )
    text = "\n".join(lines) + "\n"
    out_dir = ROOT / "benchmarks" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{opts.name}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
