"""Confusion matrices of `cabledamp diagnose` on records of the independent stand simulator.

Run:
  .venv/bin/python benchmarks/bench_independent.py --single 8 --pairs 2 --unlisted 3 --clean 10

Writes benchmarks/results/NAME.md (default: independent-SEED): the summary as printed and one
row per record.

The records come from `stands.independent_stand` (hand-written right-hand side, scipy
solve_ivp, other effect forms, excitations and noise), never from the generator the thresholds
were calibrated on; the seed (default 90210) was never used for calibration.  Scoring:

* single effect: right when the named effects (without "unexplained") are exactly the hidden one;
* pair: right when both are named and nothing else listed;
* a hidden cable_slack whose cables never slacken in the record is not hidden: the record is
  scored by the effects that act;
* unlisted effect: right when the answer is "unexplained" and no listed effect is named;
* effect-free: right when nothing is named (``missing_effects == []``).
"""

from __future__ import annotations

import argparse
import time
import traceback
from collections.abc import Callable

import numpy as np
from results_file import write

from stands.cases import SHORT_NAMES
from stands.independent_stand import LISTED, PAIRS, UNLISTED, make_record

SHORT = SHORT_NAMES


def run_one(labels: tuple[str, ...], rng: np.random.Generator, duration: float) -> dict:
    from cabledamp.diagnosis.workflow import diagnose

    rec = make_record(labels, rng, duration=duration)
    t0 = time.perf_counter()
    try:
        d = diagnose(rec.columns, rec.start)
        out = {
            "named": list(d.missing_effects),
            "gaps": [float(g["gap"]) for g in d.gap_sequence()],
            "floor": d.noise.gap_floor,
            "rest": d.rest.equation if d.rest is not None else "",
            "discovered": [
                f"{t.equation}: {t.expression} (gap {t.gap_after:.4f})"
                for t in d.discovered
                if not t.failed
            ],
        }
    except Exception as err:  # noqa: BLE001 - a crash is a result of the benchmark
        traceback.print_exc()
        out = {"named": ["crash"], "gaps": [], "floor": float("nan"), "rest": str(err)}
    out["seconds"] = time.perf_counter() - t0
    out["labels"] = list(rec.labels)  # the effects that act (a cable that never slackens: not)
    out["description"] = rec.description
    return out


def matrix(rows: list[tuple[str, str]], row_labels: list[str]) -> str:
    cols = ["none", *LISTED, "unexplained", "crash"]
    head = f"{'hidden / first named':<24}" + "".join(f"{SHORT[c]:>8}" for c in cols)
    lines = [head]
    for r in row_labels:
        counts = [sum(1 for h, n in rows if h == r and n == c) for c in cols]
        if sum(counts):
            lines.append(f"{SHORT.get(r, r):<24}" + "".join(f"{k:>8d}" for k in counts))
    return "\n".join(lines)


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    ap.add_argument("--single", type=int, default=8, help="records per listed effect")
    ap.add_argument("--pairs", type=int, default=2, help="records per pair")
    ap.add_argument("--unlisted", type=int, default=3, help="records per unlisted effect")
    ap.add_argument("--clean", type=int, default=10, help="effect-free records")
    ap.add_argument("--duration", type=float, default=16.0)
    ap.add_argument("--seed", type=int, default=90210)
    ap.add_argument("--name", help="writes benchmarks/results/NAME.md (default: independent-SEED)")
    return ap.parse_args()


def make_plan(args: argparse.Namespace) -> list[tuple[str, tuple[str, ...]]]:
    """(kind, hidden effects) per record, in the order they are simulated."""
    plan: list[tuple[str, tuple[str, ...]]] = []
    plan += [("clean", ())] * args.clean
    for _ in range(args.single):
        plan += [("single", (e,)) for e in LISTED]
    for _ in range(args.pairs):
        plan += [("pair", p) for p in PAIRS]
    for _ in range(args.unlisted):
        plan += [("unlisted", (e,)) for e in UNLISTED]
    return plan


def record_row(kind: str, labels: tuple[str, ...], r: dict, gaps: str) -> str:
    """One row of the records table."""
    cells = [
        kind,
        " + ".join(labels) or "none",
        ", ".join(r["named"]) or "[]",
        gaps,
        f"{r['floor']:.4f}",
        "; ".join([str(r["rest"]), *(f"discovered: {t}" for t in r.get("discovered", []))]),
        f"{r['seconds']:.1f}",
        str(r["description"]),
    ]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def run_plan(
    plan: list[tuple[str, tuple[str, ...]]], rng: np.random.Generator, duration: float
) -> tuple[list[tuple[str, dict]], list[str], float]:
    """Diagnose every record of the plan, printing a line each: (results, table rows, seconds)."""
    results: list[tuple[str, dict]] = []
    rows = [
        "| kind | hidden | answer | held-out gaps | noise floor | rest | time [s] | record |",
        "| --- | --- | --- | --- | ---: | --- | ---: | --- |",
    ]
    t0 = time.perf_counter()
    for kind, labels in plan:
        r = run_one(labels, rng, duration)
        if len(r["labels"]) < len(labels):  # an effect that never acted: scored as what is left
            kind = {0: "clean", 1: "single"}[len(r["labels"])]
        results.append((kind, r))
        gaps = " -> ".join(f"{g:.4f}" for g in r["gaps"])
        print(
            f"{kind:<8} {'+'.join(labels) or 'none':<36} -> {','.join(r['named']) or '[]':<40} "
            f"gap {gaps} floor {r['floor']:.4f} {r['rest']} ({r['seconds']:.1f} s) "
            f"| {r['description']}",
            flush=True,
        )
        for term in r.get("discovered", []):
            print(f"         discovered: {term}", flush=True)
        rows.append(record_row(kind, labels, r, gaps))
    return results, rows, time.perf_counter() - t0


def named(r: dict) -> list[str]:
    """The effects a record's answer names ('unexplained' left out)."""
    return [n for n in r["named"] if n != "unexplained"]


def first_answers(results: list[tuple[str, dict]], kind: str) -> list[tuple[str, str]]:
    """(hidden, first answer) of the records of one kind."""
    return [
        ("none" if kind == "clean" else r["labels"][0], r["named"][0] if r["named"] else "none")
        for k, r in results
        if k == kind
    ]


def summarize_single(results: list[tuple[str, dict]], say: Callable[[str], None]) -> None:
    """Single effects and effect-free records: the matrix and the counts."""
    say("\nsingle effects and effect-free records (rows: hidden; columns: first answer)")
    rows = first_answers(results, "single") + first_answers(results, "clean")
    say(matrix(rows, ["none", *LISTED]))
    ok_s = sum(named(r) == r["labels"] for k, r in results if k == "single")
    n_s = sum(k == "single" for k, _ in results)
    extra = sum(
        named(r) == r["labels"] and "unexplained" in r["named"] for k, r in results if k == "single"
    )
    ok_c = sum(r["named"] == [] for k, r in results if k == "clean")
    n_c = sum(k == "clean" for k, _ in results)
    say(f"\nsingle effects named exactly: {ok_s}/{n_s} ({extra} of them with 'unexplained' added)")
    say(f"effect-free records with nothing named: {ok_c}/{n_c}")


def summarize_pairs(results: list[tuple[str, dict]], say: Callable[[str], None]) -> None:
    """Pairs: the answers per record and the count."""
    say("\npairs (hidden -> answers)")
    ok_p = 0
    n_p = 0
    for k, r in results:
        if k != "pair":
            continue
        n_p += 1
        good = set(named(r)) == set(r["labels"])
        ok_p += good
        say(
            f"  {' + '.join(SHORT[x] for x in r['labels']):<18} -> {', '.join(r['named']) or '[]'}"
            f"{'' if good else '   (wrong)'}"
        )
    say(f"pairs with both named and nothing else listed: {ok_p}/{n_p}")


def summarize_unlisted(results: list[tuple[str, dict]], say: Callable[[str], None]) -> None:
    """Unlisted effects, crashes and time per record."""
    say("\nunlisted effects (rows: hidden; columns: first answer)")
    say(matrix(first_answers(results, "unlisted"), list(UNLISTED)))
    ok_u = sum(r["named"] == ["unexplained"] for k, r in results if k == "unlisted")
    n_u = sum(k == "unlisted" for k, _ in results)
    say(f"unlisted effects answered only 'unexplained': {ok_u}/{n_u}")
    crashes = sum("crash" in r["named"] for _, r in results)
    secs = [r["seconds"] for _, r in results]
    say(
        f"crashes: {crashes}; diagnose time per record: median {np.median(secs):.1f} s, "
        f"max {np.max(secs):.1f} s"
    )


def summary_lines(
    results: list[tuple[str, dict]], duration: float, total: float, seed: int
) -> list[str]:
    """Print the summary; its lines (leading blank lines dropped) for the results file."""
    summary: list[str] = []

    def say(text: str = "") -> None:
        print(text)
        summary.extend(text.splitlines() or [""])

    say(f"\n{len(results)} records of {duration:g} s, {total:.0f} s in all, seed {seed}")
    summarize_single(results, say)
    summarize_pairs(results, say)
    summarize_unlisted(results, say)
    while summary and not summary[0]:
        summary.pop(0)
    return summary


def main() -> None:
    args = parse_args()
    rng = np.random.default_rng(args.seed)
    results, rows, total = run_plan(make_plan(args), rng, args.duration)
    summary = summary_lines(results, args.duration, total, args.seed)
    path = write(
        args.name or f"independent-{args.seed}",
        f"`cabledamp diagnose` on records of the independent stand, seed {args.seed}",
        ["## Summary", "", "```text", *summary, "```", "", "## Records", "", *rows],
    )
    print(f"written {path}")


if __name__ == "__main__":
    main()
