"""The main job: `cabledamp run` on the bundled defaults, from another directory."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures import strict_json

from cabledamp.reports.checks import TITLES


def _json_of(cwd: Path, command: str) -> dict:
    """``cabledamp COMMAND --json`` on the bundled defaults, in a process of its own."""
    out = cwd / f"{command}.json"
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", command, "--json", str(out)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return strict_json(out.read_text())


@pytest.mark.slow
def test_run_writes_a_report_with_every_stage_and_its_figures(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "run", "--out", "rep", "--json", "run.json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    report = (tmp_path / "rep" / "report.md").read_text()
    for title in ("Paper checks and modes", "Controllers and frequency analysis", "Generated C"):
        assert f"## {title}" in report
    # every figure the report links exists and is a PNG
    links = [line.split("](")[1].split(")")[0] for line in report.splitlines() if "![" in line]
    assert len(links) >= 4
    for link in links:
        data = (tmp_path / "rep" / link).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", link
    result = strict_json((tmp_path / "run.json").read_text())
    statuses = {c["quantity"]: c["status"] for c in result["claims"]}
    assert statuses["f_beam_d"] == "match"
    assert Path(result["report"]).name == "report.md"
    # the report's numbers are what the commands print on their own
    modes = _json_of(tmp_path, "modes")
    assert json.loads((tmp_path / "rep" / "modes.json").read_text()) == modes
    for key, title in TITLES.items():
        assert modes[key]
        for m in modes[key]:
            assert f"| {title} | {m['f_hz']:.4f} | {m['zeta']:.4g} |" in report, (key, m)
    summary = _json_of(tmp_path, "check-appendix")["summary"]
    assert (
        f"{summary['items']} printed items compared exactly with the derivation: "
        f"{summary['match']} match, {summary['mismatch']} mismatch."
    ) in report
    reproduced = _json_of(tmp_path, "reproduce")
    for c in reproduced["claims"]:
        row = f"| {c['quantity']} | {c['paper']} | {float(c['reproduced']):.6g} | {c['unit']} |"
        assert row in report, row
    assert {c["quantity"]: c["status"] for c in reproduced["claims"]} == statuses
    n = reproduced["summary"]
    assert f"{n['match']} of {n['total']} stated numbers reproduced." in report
