"""The report of ``cabledamp run``: one Markdown file with the PNGs beside it.

Each stage contributes a section (a function ``(params, outdir) -> str`` returning Markdown and
writing its figures into outdir); the report is assembled in the order of the data flow:
derivation and paper checks, controllers, generated C, and the table of the paper's numbers.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params
from cabledamp.derivation.parameters import to_toml
from cabledamp.reports.claims import all_claims

SectionFn = Callable[[Params, Path], str]

# (title, module, function): the stages of the main job in data-flow order
SECTIONS: tuple[tuple[str, str, str], ...] = (
    ("Paper checks and modes", "cabledamp.reports.checks", "checks_section"),
    ("Controllers and frequency analysis", "cabledamp.reports.control", "control_section"),
    ("Generated C", "cabledamp.reports.codegen", "codegen_section"),
    ("Robustness of the embedded controller", "cabledamp.reports.robustness", "robustness_section"),
)


@dataclass(frozen=True)
class SectionResult:
    """A rendered section and the wall time it took."""

    title: str
    markdown: str
    seconds: float


def run_section(
    title: str, module: str, function: str, params: Params, outdir: Path
) -> SectionResult:
    """Run one stage and time it."""
    fn: SectionFn = getattr(importlib.import_module(module), function)
    t0 = time.perf_counter()
    text = fn(params, outdir)
    return SectionResult(title, text, time.perf_counter() - t0)


def claims_markdown(params: Params) -> tuple[str, list[dict[str, object]]]:
    """The reproduce table as Markdown, and its rows."""
    claims = all_claims(params)
    lines = [
        "| where | quantity | paper | reproduced | unit | status |",
        "| --- | --- | ---: | ---: | --- | --- |",
    ]
    for c in claims:
        lines.append(
            f"| {c.where} | {c.quantity} | {c.paper} | {float(c.reproduced):.6g} "
            f"| {c.unit} | {c.status} |"
        )
    n = sum(c.status == "match" for c in claims)
    rows = [c.as_dict() for c in claims]
    lines.append(f"\n{n} of {len(rows)} stated numbers reproduced.")
    return "\n".join(lines), rows


def assemble(params: Params, sections: list[SectionResult], claims_md: str, source: str) -> str:
    """The whole report as Markdown."""
    parts = [
        "# cabledamp report",
        "",
        f"Parameter set: {source}. Equation numbers refer to Neusser et al. (2022).",
        "",
        "| stage | wall time [s] |",
        "| --- | ---: |",
    ]
    parts += [f"| {s.title} | {s.seconds:.1f} |" for s in sections]
    for s in sections:
        parts += ["", f"## {s.title}", "", s.markdown.strip()]
    parts += ["", "## The paper's numbers", "", claims_md]
    parts += ["", "## Parameter set", "", "```toml", to_toml(params).rstrip(), "```", ""]
    return "\n".join(parts)


def write_report(path: Path, text: str) -> None:
    """Write the report atomically."""
    write_atomic(path, text)
