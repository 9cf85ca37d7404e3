"""Frame-level subsets with their action chunks' labels from the source episode (``-source-actions``).

HSR's rerank and the frame-level baselines (BR, IWR, FR) keep prior frames, not episodes; on the
embedded benchmark their subsets are 1-2-frame segments (median). Trained as written, each
segment is an episode, so the lowdim policy's 8-action chunk is masked past the segment's end.
``train --retrieved-actions source`` reads the chunk's later actions from the prior episode the
segment was cut from instead. This prints, from bench results.csv files that together hold both
rows of each method (the record's, and a run of the variants in the record's bench dir, so that
they share its data, skills, plans and retrievals):

- per method, average success and subtask progress as recorded and with source labels, and the
  paired difference ``<method>-source-actions − <method>`` over (task, seed) with a 95 % bootstrap CI;
- HSR with source labels against the best baseline of the same table (each baseline at its best of
  the two labellings), the comparison issue #13 asks for.

    hsr-curate bench --preset paper-cpu --out runs/paper-cpu \\
        --methods hsr-source-actions,br-source-actions,iwr-source-actions,flow-source-actions
    .venv/bin/python benchmarks/source_actions.py docs/results/paper-cpu/results.csv \\
        docs/results/paper-cpu-source-actions/results.csv

It reads only the results table: nothing is tuned on it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from hsr_curate.bench.report import paired_difference, summarize
from hsr_curate.bench.variants import BASELINES, SOURCE_ACTIONS


def _avg(df: pd.DataFrame, method: str, metric: str) -> float:
    s = summarize(df[df["method"] == method], metric)
    return float(s[s["task"] == "average"]["mean"].iloc[0])


def _ci(d: dict) -> str:
    if d["ci_low"] is None:
        return f"{d['mean']:+.1f} (n={d['pairs']}, no CI)"
    return f"{d['mean']:+.1f} [{d['ci_low']:+.1f}, {d['ci_high']:+.1f}]"


def report(df: pd.DataFrame) -> str:
    methods = set(df["method"])
    pairs = sorted(m.removesuffix(SOURCE_ACTIONS) for m in methods if m.endswith(SOURCE_ACTIONS))
    pairs = [m for m in pairs if m in methods]
    if not pairs:
        raise SystemExit("no <method>-source-actions row beside its <method> row in this table")
    lines = [
        "| method | success: segment | success: source | Δ success [95 % CI] | progress: segment "
        "| progress: source | Δ progress [95 % CI] |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in pairs:
        s = m + SOURCE_ACTIONS
        ds, dp = paired_difference(df, s, m), paired_difference(df, s, m, metric="progress")
        lines.append(
            f"| {m} | {_avg(df, m, 'success_rate'):.1f} | {_avg(df, s, 'success_rate'):.1f} | {_ci(ds)} "
            f"| {_avg(df, m, 'progress'):.1f} | {_avg(df, s, 'progress'):.1f} | {_ci(dp)} |"
        )
    hsr = "hsr" + SOURCE_ACTIONS
    if hsr in methods:
        rows = []
        for b in BASELINES:
            best = max((c for c in (b, b + SOURCE_ACTIONS) if c in methods), default=None,
                       key=lambda c: _avg(df, c, "success_rate"))  # fmt: skip
            if best is not None:
                rows.append((_avg(df, best, "success_rate"), best))
        if rows:
            _, best = max(rows)
            d = paired_difference(df, hsr, best)
            lines += ["", f"{hsr} − best baseline ({best}): {_ci(d)} points success over {d['pairs']} pairs"]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path, nargs="+", help="bench results.csv files (a later one's cells win)")
    args = ap.parse_args()
    df = pd.concat([pd.read_csv(p) for p in args.results], ignore_index=True)
    df = df.drop_duplicates(["method", "task", "seed"], keep="last")
    df = df.assign(success_rate=100 * df["success_rate"], progress=100 * df["progress"])
    print(report(df))


if __name__ == "__main__":
    main()
