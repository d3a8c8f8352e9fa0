"""The verdicts of check-appendix as Markdown (the command's ``--report`` and the run report)."""

from __future__ import annotations

from cabledamp.derivation.appendix_check import CheckResult


def format_number(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def appendix_markdown(result: CheckResult, show_all: bool = False) -> str:
    """The verdicts as Markdown (mismatches with printed, derived, difference, relative error)."""
    d = result.as_dict()
    summ = d["summary"]
    lines = [
        "## Paper check (check-appendix)",
        "",
        f"{summ['items']} printed items compared exactly with the derivation: "
        f"{summ['match']} match, {summ['mismatch']} mismatch.",
        "",
        "| item | where | status | printed | derived | difference | rel. error |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in result.coefficients + result.matrices + result.equations:
        if v.match and not show_all and v not in result.coefficients:
            continue
        diff = "" if v.match else f"`{v.difference}`"
        lines.append(
            f"| {v.item} | {v.where} | {'match' if v.match else '**mismatch**'} | "
            f"`{v.printed}` | `{v.derived}` | {diff} | "
            f"{'' if v.match else format_number(v.relative_error)} |"
        )
    notes = [f"- {v.where} {v.item}: {v.note}" for v in result.mismatches() if v.note]
    if notes:
        lines += ["", *notes]
    ident = d["identification"]
    cols16 = ", ".join(f"{k} {c['status']}" for k, c in ident["eq16"]["columns"].items())
    lines += [
        "",
        "### Identification matrices",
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
        "### Sign convention of Eq. (3)",
        "",
        d["linearization"]["finding"],
        "",
    ]
    eff = d["effects_at_parameters"]
    lines += ["### Effect on the torque-mode modes at the parameters", ""]
    lines += ["| source | modes (f_hz / zeta) |", "| --- | --- |"]
    for k, modes in eff.items():
        txt = ", ".join(f"{m['f_hz']:.2f} / {m['zeta']:.3f}" for m in modes)
        lines.append(f"| {k} | {txt} |")
    return "\n".join(lines) + "\n"
