"""Confusion matrices of `cabledamp diagnose` on records of the independent stand simulator.

Run:
  .venv/bin/python benchmarks/bench_independent.py --single 8 --pairs 2 --unlisted 3 --clean 10

The records come from `cabledamp.diagnosis.independent_stand` (hand-written right-hand side, scipy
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

import numpy as np

from cabledamp.diagnosis.cases import SHORT_NAMES
from cabledamp.diagnosis.independent_stand import LISTED, PAIRS, UNLISTED, make_record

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--single", type=int, default=8, help="records per listed effect")
    ap.add_argument("--pairs", type=int, default=2, help="records per pair")
    ap.add_argument("--unlisted", type=int, default=3, help="records per unlisted effect")
    ap.add_argument("--clean", type=int, default=10, help="effect-free records")
    ap.add_argument("--duration", type=float, default=16.0)
    ap.add_argument("--seed", type=int, default=90210)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    plan: list[tuple[str, tuple[str, ...]]] = []
    plan += [("clean", ())] * args.clean
    for _ in range(args.single):
        plan += [("single", (e,)) for e in LISTED]
    for _ in range(args.pairs):
        plan += [("pair", p) for p in PAIRS]
    for _ in range(args.unlisted):
        plan += [("unlisted", (e,)) for e in UNLISTED]
    results: list[tuple[str, dict]] = []
    t0 = time.perf_counter()
    for kind, labels in plan:
        r = run_one(labels, rng, args.duration)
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
    total = time.perf_counter() - t0

    def named(r: dict) -> list[str]:
        return [n for n in r["named"] if n != "unexplained"]

    print(
        f"\n{len(results)} records of {args.duration:g} s, {total:.0f} s in all, seed {args.seed}"
    )
    sing = [
        (r["labels"][0], r["named"][0] if r["named"] else "none")
        for k, r in results
        if k == "single"
    ]
    clean = [("none", r["named"][0] if r["named"] else "none") for k, r in results if k == "clean"]
    unl = [
        (r["labels"][0], r["named"][0] if r["named"] else "none")
        for k, r in results
        if k == "unlisted"
    ]
    print("\nsingle effects and effect-free records (rows: hidden; columns: first answer)")
    print(matrix(sing + clean, ["none", *LISTED]))
    ok_s = sum(named(r) == r["labels"] for k, r in results if k == "single")
    n_s = sum(k == "single" for k, _ in results)
    extra = sum(
        named(r) == r["labels"] and "unexplained" in r["named"] for k, r in results if k == "single"
    )
    ok_c = sum(r["named"] == [] for k, r in results if k == "clean")
    n_c = sum(k == "clean" for k, _ in results)
    print(
        f"\nsingle effects named exactly: {ok_s}/{n_s} ({extra} of them with 'unexplained' added)"
    )
    print(f"effect-free records with nothing named: {ok_c}/{n_c}")
    print("\npairs (hidden -> answers)")
    ok_p = 0
    n_p = 0
    for k, r in results:
        if k != "pair":
            continue
        n_p += 1
        good = set(named(r)) == set(r["labels"])
        ok_p += good
        print(
            f"  {' + '.join(SHORT[x] for x in r['labels']):<18} -> {', '.join(r['named']) or '[]'}"
            f"{'' if good else '   (wrong)'}"
        )
    print(f"pairs with both named and nothing else listed: {ok_p}/{n_p}")
    print("\nunlisted effects (rows: hidden; columns: first answer)")
    print(matrix(unl, list(UNLISTED)))
    ok_u = sum(r["named"] == ["unexplained"] for k, r in results if k == "unlisted")
    n_u = sum(k == "unlisted" for k, _ in results)
    print(f"unlisted effects answered only 'unexplained': {ok_u}/{n_u}")
    crashes = sum("crash" in r["named"] for _, r in results)
    secs = [r["seconds"] for _, r in results]
    print(
        f"crashes: {crashes}; diagnose time per record: median {np.median(secs):.1f} s, "
        f"max {np.max(secs):.1f} s"
    )


if __name__ == "__main__":
    main()
