"""The README and the guide in docs/: short front page, working links, and numbers the tool prints.

Each number below is recomputed with the functions behind the command the page names beside it
and formatted as the page writes it; a change that moves a number fails here until the page is
updated with the command's new output.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cabledamp.cli import COMMANDS, build_parser
from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control import robustness as rb
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.derivation.appendix_check import check
from cabledamp.derivation.modes import modal_table
from cabledamp.derivation.parameters import load_params
from cabledamp.reports.claims import all_claims

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
# pages of the guide that other parts of the project write (linked from the README and nav)
OTHER_PAGES = {"diagnose.md", "robustness.md"}


def _norm(text: str) -> str:
    """Whitespace and line breaks collapsed: a page may wrap a stated number anywhere."""
    return " ".join(text.split())


def _text(name: str) -> str:
    return _norm((ROOT / name).read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def designs(params):
    return cd.all_designs(params)


def test_readme_commands_are_the_console_commands():
    """The README's command table lists exactly the console's commands, every option it shows
    is one that command takes, and the scripts of the quick start exist."""
    text = README.read_text(encoding="utf-8")
    rows = re.findall(r"^\| `cabledamp ([a-z-]+)([^`]*)` \|", text, flags=re.M)
    assert {name for name, _ in rows} == {name for name, _, _ in COMMANDS}
    sub = build_parser(all_commands=True)._subparsers._group_actions[0].choices
    for name, usage in rows:
        flags = {flag for action in sub[name]._actions for flag in action.option_strings}
        for flag in re.findall(r"--[A-Za-z][\w-]*", usage):
            assert flag in flags, (name, flag)
    scripts = re.findall(r"^bash (scripts/\S+)", text, flags=re.M)
    assert scripts
    for script in scripts:
        assert (ROOT / script).is_file(), script


def _links(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8")
    return [m for m in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text) if "://" not in m]


def test_links_and_nav_resolve():
    pages = [README, ROOT / "CONTRIBUTING.md", *sorted(DOCS.glob("*.md"))]
    for page in pages:
        for link in _links(page):
            target = (page.parent / link).resolve()
            assert target.exists() or target.name in OTHER_PAGES, (page.name, link)
    nav = re.findall(r":\s*([\w.-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), flags=re.M)
    assert "index.md" in nav
    for name in nav:
        assert (DOCS / name).is_file() or name in OTHER_PAGES, name
    listed = {p.name for p in DOCS.glob("*.md")}
    assert listed <= set(nav), listed - set(nav)
    in_index = set(_links(DOCS / "index.md"))
    assert listed - {"index.md"} <= in_index, listed - {"index.md"} - in_index


def test_the_guide_builds_strictly(tmp_path):
    """`mkdocs build --strict`: every page in the nav, no link the site cannot resolve."""
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr


def test_modes_as_stated(params):
    table = modal_table(params)
    beam, pos, tor = table["beam"][0], table["position_mode"][0], table["torque_mode"]
    readme = _text("README.md")
    assert f"{beam['f_hz']:.4f} Hz, ζ {beam['zeta']:.4g}" in readme
    assert f"{pos['f_hz']:.4f} Hz, ζ {pos['zeta']:.4g}" in readme
    f = " / ".join(f"{m['f_hz']:.4f}" for m in tor)
    z = " / ".join(f"{m['zeta']:.4g}" for m in tor)
    assert f"{f} Hz, ζ {z}" in readme
    checks = _text("docs/paper-checks.md")
    stated = (
        f"beam {beam['f_hz']:.3f} Hz / {beam['zeta']:.3g}; position mode {pos['f_hz']:.3f} / "
        f"{pos['zeta']:.3g}; torque mode "
        + ", ".join(f"{m['f_hz']:.3f} / {m['zeta']:.3g}" for m in tor)
    )
    assert stated in checks


def test_appendix_verdicts_as_stated(params):
    result = check(params).as_dict()
    s = result["summary"]
    line = f"{s['items']} items: {s['match']} match, {s['mismatch']} mismatch"
    assert line in _text("README.md")
    checks = _text("docs/paper-checks.md")
    assert f"{s['items']} of them" in checks
    assert f"Result: {s['match']} match, {s['mismatch']} mismatch" in checks
    wrong = sorted(k for k, c in result["coefficients"].items() if c["status"] == "mismatch")
    assert f"mismatch ({', '.join(wrong)}," in _text("README.md")
    derived = result["effects_at_parameters"]["torque_mode_derived"]
    assert (
        "the derived " + ", ".join(f"{m['f_hz']:.2f} / {m['zeta']:.3g}" for m in derived)
    ) in checks


def test_reproduced_claims_as_stated(params):
    rows = [c.as_dict() for c in all_claims(params)]
    n = sum(r["status"] == "match" for r in rows)
    assert f"| {n} of {len(rows)} |" in _text("README.md")


def test_current_demand_as_stated(params, designs):
    readme = _text("README.md")
    control = _text("docs/control.md")
    peaks, forces = [], []
    for name in ("K_place1", "K_place2", "experiment"):
        c = fr.cost(params, designs[name])
        a, b = c["peak_A_per_N"]
        peaks.append(f"{a:.3g} / {b:.3g}")
        forces.append(f"{c['force_at_i_max_N']:.3g}")
        row = (
            f"{a:.3g}, {b:.3g} | {c['force_at_i_max_N']:.3g} N | "
            f"{c['force_at_tension_floor_N']:.3g} N |"
        )
        assert row in control, (name, row)
    assert ", ".join(peaks) + " A/N" in readme
    assert ", ".join(forces) + " N" in readme
    exp = fr.cost(params, designs["experiment"])["peak_A_per_N"]
    assert f"peak demand of {exp[0]:.3g} / {exp[1]:.3g} A/N" in control


def test_placement_traps_and_observer_as_stated(params, designs):
    control = _text("docs/control.md")
    B = designs["K_place1"].model.B
    sv = np.linalg.svd(B, compute_uv=False)
    assert f"singular values {sv[0]:.3g}, " in control
    exps = np.log2(designs["K_place2"].placement.scaling).round().astype(int)
    assert "exponents " + ", ".join(f"{k}".replace("-", "−") for k in exps) in control
    assert f"‖K‖ = {np.linalg.norm(designs['K_place2'].K, 2):.1e}".replace("e+0", "e") in control


def _minus(text: str) -> str:
    return text.replace("-", "−")


def test_embedded_controller_as_stated(params):
    """The default embedded design (LQG with the I/O delay): observer and feedback poles, the
    gain, the margins (`cabledamp robustness`) and its −20 dB row (`cabledamp run`)."""
    control = _text("docs/control.md")
    ctrl = design_embedded_controller(params)
    info = ctrl.info
    assert info.design == "lqg" and f"default {info.n_delay}" in control
    poles = ", ".join(f"{m['f_hz']:.1f}" for m in info.observer_modes)
    assert f"observer poles {poles} Hz" in control
    fb = ", ".join(f"{m['f_hz']:.2f} Hz / {m['zeta']:.3f}" for m in info.feedback_modes)
    assert f"feedback poles {fb};" in control
    kd = np.asarray(info.K_d)
    assert kd.shape == (2, 8)
    rows = "; ".join("[" + ", ".join(f"{v:.4g}" for v in row) + "]" for row in kd)
    assert f"K_d = [{rows}]" in control
    m = rb.all_margins(ctrl)
    gms = ", ".join(f"{x.gain_margin:.3g}" for x in m)
    alphas = ", ".join(f"{x.disk_alpha:.3g}" for x in m)
    assert f"gain margins {gms} and disk margins α {alphas}" in control
    red = fr.reduction(params, lambda f: fr.sampled_loop_frf(ctrl, f))
    row = (
        f"| embedded ({info.design}, {ctrl.Ts * 1e3:g} ms), `cabledamp run` | "
        f"{red['worst_db']:.1f} dB (at {red['f_worst_hz']:.3g} Hz) | "
        f"{red['at_resonance_db']:.1f} dB | band: "
        f"{'met' if red['meets_20db_band'] else 'not met'} |"
    )
    assert _minus(row) in control
    readme = _text("README.md")
    emb = f"{red['worst_db']:.1f} dB / {red['at_resonance_db']:.1f} dB | `cabledamp run`"
    assert _minus(emb) in readme
    assert f"at drive 1, drive 2, x_n | {gms} |" in readme


def test_design_command_as_stated(params):
    """`cabledamp design` on the defaults: its K_d (with the delay) and current demand."""
    from cabledamp.commands.design import embedded_design

    control = _text("docs/control.md")
    des = embedded_design(params)
    row = ", ".join(f"{v:.4g}" for v in des.K_d[0])
    assert f"K_d (i1) = {row} and a peak demand" in control
    a, b = des.current_demand["peak_A_per_N"]
    assert f"peak demand of {a:.3g} / {b:.3g} A/N" in control


def test_the_python_api_page_runs():
    text = (DOCS / "python-api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    scope: dict[str, object] = {}
    exec(compile(blocks[0], "python-api.md", "exec"), scope)  # noqa: S102
    loop, joined = scope["loop"], scope["joined"]
    key = lambda p: (round(p.real, 8), round(p.imag, 8))  # noqa: E731
    np.testing.assert_allclose(
        sorted(loop.poles(), key=key), sorted(joined.poles(), key=key), atol=1e-8
    )


RESULTS = ROOT / "benchmarks" / "results"
UNSEEN_SEEDS = (70117, 80429, 61403, 52919)  # never used before their first run
SCORES = {
    "single": r"single effects named exactly: (\d+)/(\d+)",
    "pairs": r"pairs with both named and nothing else listed: (\d+)/(\d+)",
    "unlisted": r"unlisted effects answered only 'unexplained': (\d+)/(\d+)",
    "clean": r"effect-free records with nothing named: (\d+)/(\d+)",
}


def _independent_runs() -> dict[int, dict[str, tuple[int, int]]]:
    """{seed: {score: (right, records)}} of every 16 s run of bench_independent.py whose
    summary is in benchmarks/results/."""
    runs = {}
    for path in sorted(RESULTS.glob("independent-*.md")):
        text = path.read_text(encoding="utf-8")
        head = re.search(r"^\d+ records of 16 s, .*, seed (\d+)$", text, flags=re.M)
        if head is None:
            continue
        scores = {}
        for key, pattern in SCORES.items():
            right, n = re.search(pattern, text).groups()
            scores[key] = (int(right), int(n))
        runs[int(head.group(1))] = scores
    return runs


def _total(runs: dict, seeds) -> dict[str, tuple[int, int]]:
    return {k: tuple(sum(runs[s][k][j] for s in seeds) for j in (0, 1)) for k in SCORES}


def test_diagnose_accuracy_is_what_the_results_files_hold():
    """The accuracy table of the diagnose page and the README's headline are the sums of the
    benchmark's results files (one per seed)."""
    runs = _independent_runs()
    assert len(runs) >= 9 and set(UNSEEN_SEEDS) <= set(runs)
    total = _total(runs, runs)
    page = _text("docs/diagnose.md")
    (s, ns), (p, np_), (u, nu), (c, nc) = (total[k] for k in SCORES)
    assert f"| one listed effect | {s} of {ns} ({100 * s / ns:.1f} %) |" in page
    assert f"| two listed effects | {p} of {np_} |" in page
    assert f"| an effect outside the list | {u} of {nu} | `unexplained` and no listed name" in page
    assert f"(the other {nu - u}: `[]`)" in page
    assert f"| nothing | {c} of {nc} |" in page
    assert f"{len(runs)} seeds of the independent simulator" in page
    us, nus = _total(runs, UNSEEN_SEEDS)["single"]
    seeds = ", ".join(str(seed) for seed in UNSEEN_SEEDS)
    assert f"({seeds}) single effects are {us} of {nus} ({100 * us / nus:.1f} %)" in page
    readme = _text("README.md")
    assert f"in {s} of {ns} records of 16 s ({100 * s / ns:.1f} %, {len(runs)} seeds)" in readme
    assert f"nothing in {c} of {nc} effect-free ones" in readme


def _commands(block: str) -> list[list[str]]:
    """The command lines of a ```sh block (continuations joined, comments dropped)."""
    lines = block.replace("\\\n", " ").splitlines()
    return [shlex.split(ln) for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]


def _cabledamp(argv: list[str], cwd: Path) -> str:
    assert argv[0] == "cabledamp", argv
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", *argv[1:]],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.slow
def test_the_diagnose_example_prints_what_the_page_shows(tmp_path):
    """The worked example of the diagnose page, run: its output line for line (but the time),
    and the numbers the page reads from result.json."""
    section = (DOCS / "diagnose.md").read_text(encoding="utf-8")
    section = section.split("## Worked example", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    shown = re.search(r"```text\n(.*?)```", section, flags=re.S).group(1)
    printed = "".join(_cabledamp(argv, tmp_path) for argv in _commands(blocks[0]))
    seconds = re.compile(r"^\(\d+\.\d s\)$")
    got = [ln.rstrip() for ln in printed.splitlines() if not seconds.match(ln)]
    assert got == [ln.rstrip() for ln in shown.splitlines() if not seconds.match(ln)]
    result = json.loads((tmp_path / "result.json").read_text())
    text = _norm(section)
    tau = result["effect_parameters"]
    assert f"its torques {tau['tau_c1']:.3g} and {tau['tau_c2']:.3g} N m" in text
    ratio = result["noise_floor"]["final_gap_over_floor"]
    assert f"{ratio:.2f} times what the record's noise alone leaves" in text
    (generate,) = _commands(blocks[1])
    files = re.search(r"(\d+) files written", blocks[1]).group(0)
    assert files in _cabledamp(generate, tmp_path)
