"""The verdicts of check-appendix as Markdown (the command's ``--report`` and the run report)."""

from __future__ import annotations

from cabledamp.derivation.appendix_check import CheckResult


def format_number(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


SHORT = 60  # characters of a form shown in a table cell


def _short(expr: object) -> str:
    text = str(expr)
    return f"`{text}`" if len(text) <= SHORT else f"`{text[: SHORT - 3]}...`"


def appendix_markdown(result: CheckResult, show_all: bool = False, level: int = 2) -> str:
    """The verdicts as Markdown: a table of every item (forms cut to `SHORT` characters), then
    each mismatch in full (printed, derived, difference, relative error).  ``level`` is the
    heading level of the title (2 on its own page, 3 inside the run report)."""
    h = "#" * level
    d = result.as_dict()
    summ = d["summary"]
    lines = [
        f"{h} Paper check (check-appendix)",
        "",
        f"{summ['items']} printed items compared exactly with the derivation: "
        f"{summ['match']} match, {summ['mismatch']} mismatch.",
        "",
        "| item | where | status | printed | rel. error |",
        "| --- | --- | --- | --- | --- |",
    ]
    for v in result.coefficients + result.matrices + result.equations:
        if v.match and not show_all and v not in result.coefficients:
            continue
        lines.append(
            f"| {v.item} | {v.where} | {'match' if v.match else '**mismatch**'} | "
            f"{_short(v.printed)} | {'' if v.match else format_number(v.relative_error)} |"
        )
    lines += ["", f"{h}# Mismatches in full", ""]
    for v in result.mismatches():
        lines += [
            f"**{v.item}** ({v.where}), relative error {format_number(v.relative_error)}:",
            "",
            "```text",
            f"printed:    {v.printed}",
            f"derived:    {v.derived}",
            f"difference: {v.difference}",
            "```",
            "",
        ]
    notes = [f"- {v.where} {v.item}: {v.note}" for v in result.mismatches() if v.note]
    if notes:
        lines += ["", *notes]
    ident = d["identification"]
    cols16 = ", ".join(f"{k} {c['status']}" for k, c in ident["eq16"]["columns"].items())
    lines += [
        "",
        f"{h}# Identification matrices",
        "",
        f"- Eq. (16): columns U, V1, V2 "
        f"{cols16}; "
        f"rank printed {ident['eq16']['rank_printed']}, derived {ident['eq16']['rank_derived']}.",
        "- Eq. (21): "
        + "; ".join(
            f"{k} {c['status']}"
            + (
                ""
                if c["status"] == "match"
                else f" (printed {c['printed']}, derived {c['derived']})"
            )
            for k, c in ident["eq21"]["columns"].items()
        )
        + f"; rank printed {ident['eq21']['rank_printed']}, derived "
        f"{ident['eq21']['rank_derived']}. {ident['eq21']['note']}.",
        "",
        f"{h}# Sign convention of Eq. (3)",
        "",
        d["linearization"]["finding"],
        "",
    ]
    eff = d["effects_at_parameters"]
    lines += [f"{h}# Effect on the torque-mode modes at the parameters", ""]
    lines += ["| source | modes (f_hz / zeta) |", "| --- | --- |"]
    for k, modes in eff.items():
        txt = ", ".join(f"{m['f_hz']:.2f} / {m['zeta']:.3f}" for m in modes)
        lines.append(f"| {k} | {txt} |")
    return "\n".join(lines) + "\n"
