"""The main job: `cabledamp run` on the bundled defaults, from another directory."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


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
    result = json.loads((tmp_path / "run.json").read_text())
    statuses = {c["quantity"]: c["status"] for c in result["claims"]}
    assert statuses["f_beam_d"] == "match"
    assert Path(result["report"]).name == "report.md"
