"""Table I of the paper from rollouts: ``results.csv`` → ``results.md`` + a bar chart.

Every number comes from the ``results.csv`` rows the runner wrote after evaluating policies in the
simulator; nothing here is typed in. Mean ± std is over seeds; the best mean per column is bold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

BOOTSTRAP_SAMPLES = 10_000
#: Fewer pairs give no CI: with n pairs a resample repeats one pair n times with probability
#: n^(1-n) (11 % for 3 pairs, 1.6 % for 4), so the 2.5 % tails would be single pairs, and one pair
#: gives a zero-width "CI" that always excludes 0 (the demo's first runs printed exactly that).
MIN_BOOTSTRAP_PAIRS = 4

# The paper's display names; unknown methods (ablations) keep their key.
DISPLAY = {
    "bc": "BC",
    "random": "Random",
    "all": "All",
    "language": "Language",
    "br": "BR",
    "iwr": "IWR",
    "strap": "STRAP",
    "flow": "FR",
    "hsr": "HSR",
    "hsr-plan-llm": "HSR, LLM-only plan",
    "hsr-plan-llm+skills": "HSR, LLM + skill-set plan",
    "hsr-plan-human": "HSR, human plan",
    "oracle": "Oracle",
    "oracle-first": "Oracle, first subtask only",
}
#: what a dagger next to a method means (rows whose ``oracle_input`` is true)
ORACLE_NOTE = (
    "† reads benchmark ground truth (`meta/hsr_sim.json` segments or the task's subtask list): "
    "a reference, not a method."
)


def summarize(df: pd.DataFrame, metric: str = "success_rate") -> pd.DataFrame:
    """Per method × task: mean and std of success over seeds; plus an ``average`` task.

    The average is taken per seed over tasks first, then mean ± std over seeds — the paper's
    "Avg." column.
    """
    if df.empty:
        raise ValueError("no results to summarise")
    per = df.groupby(["method", "task"])[metric].agg(["mean", "std", "count"]).reset_index()
    avg_seed = df.groupby(["method", "seed"])[metric].mean().reset_index()
    avg = avg_seed.groupby("method")[metric].agg(["mean", "std", "count"]).reset_index()
    avg["task"] = "average"
    out = pd.concat([per, avg[per.columns]], ignore_index=True)
    out["std"] = out["std"].fillna(0.0)
    return out


def _order(methods: list[str]) -> list[str]:
    known = [m for m in DISPLAY if m in methods]
    return known + sorted(m for m in methods if m not in DISPLAY)


TITLES = {
    "success_rate": "Success rate (%) on the embedded long-horizon targets",
    "progress": "Subtask progress (%): share of a target's subtasks completed in order",
}


def to_markdown(df: pd.DataFrame, metric: str = "success_rate", title: str | None = None) -> str:
    """Methods as rows, tasks as columns (+ average), ``mean ± std`` in percent, best bold."""
    title = title or TITLES.get(metric, metric)
    s = summarize(df, metric)
    methods = _order(sorted(s["method"].unique()))
    tasks = sorted(t for t in s["task"].unique() if t != "average") + ["average"]
    best = s.groupby("task")["mean"].max().to_dict()
    seeds = sorted(df["seed"].unique())
    eps = sorted(df["episodes"].unique()) if "episodes" in df else []
    oracle = set(df.loc[df["oracle_input"].astype(bool), "method"]) if "oracle_input" in df else set()
    lines = [f"## {title}", ""]
    lines.append(
        f"Seeds: {', '.join(map(str, seeds))}; evaluation episodes per task and seed: "
        f"{', '.join(map(str, eps)) or '?'}. Mean ± std over seeds; best per column in bold."
    )
    lines.append("")
    short = [t if len(t) <= 28 else t[:26] + "…" for t in tasks]
    lines.append("| method | " + " | ".join(short) + " |")
    lines.append("|---|" + "---|" * len(tasks))
    for m in methods:
        cells = []
        for t in tasks:
            row = s[(s["method"] == m) & (s["task"] == t)]
            if row.empty:
                cells.append("–")
                continue
            mu, sd = float(row["mean"].iloc[0]), float(row["std"].iloc[0])
            txt = f"{100 * mu:.1f} ± {100 * sd:.1f}"
            if np.isclose(mu, best[t]) and len(methods) > 1:
                txt = f"**{txt}**"
            cells.append(txt)
        dagger = " †" if m in oracle else ""
        lines.append(f"| {DISPLAY.get(m, m)}{dagger} | " + " | ".join(cells) + " |")
    lines.append("")
    if len(tasks) > 1:
        lines.append("Tasks: " + "; ".join(f"`{t}`" for t in tasks[:-1]))
    if oracle:
        lines += ["", ORACLE_NOTE]
    return "\n".join(lines) + "\n"


def best_baseline(df: pd.DataFrame, method: str = "hsr", metric: str = "success_rate") -> str | None:
    """The paper-baseline with the highest average ``metric`` (oracle-input rows never count)."""
    from hsr_curate.bench.variants import BASELINES

    s = summarize(df, metric)
    s = s[(s["task"] == "average") & s["method"].isin([b for b in BASELINES if b != method])]
    return (
        None if s.empty else str(s.sort_values(["mean", "method"], ascending=[False, True])["method"].iloc[0])
    )


def paired_difference(
    df: pd.DataFrame,
    a: str,
    b: str,
    metric: str = "success_rate",
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = 0,
) -> dict:
    """Mean of ``a − b`` over (task, seed) pairs and its 95 % percentile-bootstrap CI (pairs resampled);
    the CI and ``excludes_zero`` are None below :data:`MIN_BOOTSTRAP_PAIRS` pairs."""
    import numpy as np

    pa = df[df["method"] == a].set_index(["task", "seed"])[metric]
    pb = df[df["method"] == b].set_index(["task", "seed"])[metric]
    common = pa.index.intersection(pb.index)
    if len(common) == 0:
        raise ValueError(f"no (task, seed) pair has both '{a}' and '{b}'")
    d = (pa.loc[common] - pb.loc[common]).to_numpy(np.float64)
    if len(d) < MIN_BOOTSTRAP_PAIRS:
        return {"a": a, "b": b, "metric": metric, "pairs": len(d), "mean": float(d.mean()), "ci_low": None,
                "ci_high": None, "excludes_zero": None}  # fmt: skip
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, len(d), size=(samples, len(d)))].mean(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"a": a, "b": b, "metric": metric, "pairs": len(d), "mean": float(d.mean()), "ci_low": float(lo),
            "ci_high": float(hi), "excludes_zero": bool(lo > 0 or hi < 0)}  # fmt: skip


def difference_markdown(df: pd.DataFrame, method: str = "hsr") -> str:
    """HSR − best baseline (and − every baseline) with bootstrap CIs, in points of success rate."""
    from hsr_curate.bench.variants import BASELINES

    best = best_baseline(df, method)
    if best is None or method not in set(df["method"]):
        return ""
    others = [best] + [m for m in BASELINES if m in set(df["method"]) and m not in (best, method)]
    lines = [
        f"## Paired difference: {DISPLAY.get(method, method)} − baselines (success, points)",
        "",
        f"Over (task, seed) pairs; 95 % percentile bootstrap CI, {BOOTSTRAP_SAMPLES:,} resamples of "
        f"the pairs. Best baseline by average success: **{DISPLAY.get(best, best)}**.",
        "",
        "| versus | pairs | mean difference | 95 % CI | CI excludes 0 |",
        "|---|---|---|---|---|",
    ]
    for b in others:
        r = paired_difference(df, method, b)
        if r["excludes_zero"] is None:
            ci, verdict = "—", f"too few pairs (< {MIN_BOOTSTRAP_PAIRS})"
        else:
            ci = f"[{100 * r['ci_low']:+.1f}, {100 * r['ci_high']:+.1f}]"
            verdict = "yes" if r["excludes_zero"] else "no"
        lines.append(f"| {DISPLAY.get(b, b)}{' (best)' if b == best else ''} | {r['pairs']} | "
                     f"{100 * r['mean']:+.1f} | {ci} | {verdict} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def budget_caption(df: pd.DataFrame) -> str:
    """Training-data sizes per method (mean over tasks): retrieved frames and pretraining frames."""
    if "retrieved_frames" not in df:
        return ""
    g = df.groupby("method")[["retrieved_frames", "pretrain_frames"]].mean()
    parts = []
    for m in _order(list(g.index)):
        r, p = int(round(g.loc[m, "retrieved_frames"])), int(round(g.loc[m, "pretrain_frames"]))
        parts.append(f"{DISPLAY.get(m, m)} {r:,}" + (f" (+ {p:,} pretraining)" if p else ""))
    demos = sorted(df["target_demos"].unique()) if "target_demos" in df else []
    head = f"Target demos per task: {', '.join(map(str, demos))}. " if demos else ""
    return head + "Retrieved prior frames per target (mean over tasks): " + "; ".join(parts) + "."


def same_data_rows(df: pd.DataFrame) -> list[list[str]]:
    """Groups of methods (two or more) whose every (task, seed) cell trained on the same data
    (``training_data``): their rows are equal by construction, not by coincidence."""
    if "training_data" not in df:
        return []
    cells = df.sort_values(["task", "seed"]).groupby("method")["training_data"].apply(tuple)
    groups: dict[tuple, list[str]] = {}
    for m in _order(list(cells.index)):
        groups.setdefault(cells[m], []).append(m)
    return [g for g in groups.values() if len(g) > 1]


def same_data_caption(df: pd.DataFrame) -> str:
    parts = [" = ".join(DISPLAY.get(m, m) for m in g) for g in same_data_rows(df)]
    if not parts:
        return ""
    return (
        "Rows that trained on the same frames in every cell (equal by construction; the bench trains "
        "one and copies it): " + "; ".join(parts) + "."
    )


def base_caption(df: pd.DataFrame) -> str:
    """What every row started from, when it was not a policy trained from scratch."""
    if "base_policy" not in df or (df["base_policy"] == "none").all():
        return ""
    base = str(df["base_policy"].iloc[0])
    if base != "prior":
        return f"Every row finetunes the base policy `{base}` (`bench --base-policy {base}`)."
    return (
        "Every row finetunes one base policy, trained on the whole prior under its own instructions "
        "with no target demos (`bench --base-policy prior`; its steps are in `bench_config.json`)."
    )


def results_markdown(df: pd.DataFrame) -> str:
    """``results.md``: Table I (success, then subtask progress), budgets, rows that trained on the
    same data, what the rows started from, and the paired difference."""
    md = to_markdown(df)
    for cap in (budget_caption(df), same_data_caption(df), base_caption(df)):
        if cap:
            md += "\n" + cap + "\n"
    if "progress" in df:
        md += "\n" + to_markdown(df, "progress")
    diff = difference_markdown(df)
    if diff:
        md += "\n" + diff
    return md


def bar_chart(df: pd.DataFrame, out: Path) -> Path:
    """Average success per method (mean ± std over seeds) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summarize(df)
    s = s[s["task"] == "average"].set_index("method")
    methods = _order(list(s.index))
    fig, ax = plt.subplots(figsize=(max(4.8, 1.2 + 0.9 * len(methods)), 3.6), dpi=120)
    colors = ["#d62728" if m == "hsr" else "#7f7f7f" for m in methods]
    ax.bar(
        [DISPLAY.get(m, m) for m in methods],
        [100 * s.loc[m, "mean"] for m in methods],
        yerr=[100 * s.loc[m, "std"] for m in methods],
        color=colors,
        capsize=3,
    )
    ax.set_ylabel("average success (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Average success over targets (mean ± std over seeds)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def timings_table(record: dict):
    """A rich table of one bench run's times (a ``timings-history.jsonl`` line): seconds per stage,
    and how many of its steps ran and how many came from the cache (a cached stage takes ~0 s)."""
    from rich.table import Table

    ran, cached = record.get("ran", {}), record.get("cached", {})
    t = Table("stage", "seconds", "minutes", "steps run", "cached", title="bench time per stage (this run)")
    for name, s in record["seconds"].items():
        wall = name.endswith("(wall)")
        counts = ("", "") if wall else (str(ran.get(name, 0)), str(cached.get(name, 0)))
        t.add_row(name, f"{s:,.1f}", f"{s / 60:.1f}", *counts)
    return t


def preview_table(preview: dict):
    """A rich table of ``bench --dry-run``: per stage, the steps cached and to run, and the time
    they would take at the pace of the newest earlier run that computed them."""
    from rich.table import Table

    from hsr_curate.bench.runner import STEPS

    steps, cells, est = preview["steps"], preview["cells"], preview["estimate"] or {"seconds": {}}
    title = "bench --dry-run: nothing computed or written"
    t = Table("stage", "cached", "to run", "estimated minutes", title=title)
    for kind in (k for k in STEPS if k in steps["cached"] or k in steps["to_run"]):
        s = est["seconds"].get(kind)
        t.add_row(kind, str(steps["cached"].get(kind, 0)), str(steps["to_run"].get(kind, 0)),
                  "" if s is None else f"{s / 60:.1f}")  # fmt: skip
    s = est["seconds"].get("cells")
    minutes = "" if s is None else f"{s / 60:.1f}"
    t.add_row("cells (train + eval)", str(cells["cached"]), str(cells["to_run"]), minutes)
    return t


def preview_lines(preview: dict, history: Path) -> list[str]:
    """What the dry run's table cannot say: copies, cells waiting for a retrieval, the estimate's basis."""
    from hsr_curate.console import duration

    cells, est = preview["cells"], preview["estimate"]
    lines = [f"cells: {cells['total']} in all, {cells['cached']} cached, {cells['train']} to train"]
    if cells.get("evaluate"):
        lines[0] += f", {cells['evaluate']} to evaluate only (trained, not evaluated)"
    if cells["copy"]:
        lines[0] += f", {cells['copy']} to copy from a twin with the same training data"
    if cells["unknown"]:
        lines[0] += f", {cells['unknown']} waiting for a retrieval"
        lines.append(
            f"{cells['unknown']} cell(s) read a retrieval this run has still to make: the table counts "
            "them as to run (fewer train if some turn out to be twins)"
        )
    to_run = {k for k, n in preview["steps"]["to_run"].items() if n}
    if cells["to_run"]:
        to_run.add("cells")
    if not to_run:
        lines.append("nothing to run: every step is cached")
        return lines
    timed = set(est["seconds"]) if est else set()
    if timed:
        lines.append(
            f"estimate {duration(est['total'])} for {', '.join(sorted(timed))}: each at the pace of the "
            f"newest earlier run that computed it ({history}; cells at that run's --jobs)"
        )
    if untimed := sorted(to_run - timed):
        lines.append(f"no estimate for {', '.join(untimed)}: no earlier run in {history} computed it")
    return lines


#: the columns of a results.csv that ``--compare`` reads
RECORD_COLUMNS = ("method", "task", "seed", "success_rate")


def read_record(record_csv: Path) -> pd.DataFrame:
    """A results.csv on record, checked (a file, a CSV, :data:`RECORD_COLUMNS`, numeric success
    rates): ``bench --compare`` calls it before any step runs, so a wrong file costs nothing."""
    from hsr_curate.errors import DataError

    f = Path(record_csv)
    if not f.is_file():
        raise DataError(f"{f}: --compare file not found")
    try:
        rec = pd.read_csv(f)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as e:
        problem = " ".join(str(e).split()) or e.__class__.__name__
        raise DataError(f"{f}: not a readable CSV ({problem})") from e
    missing = [c for c in RECORD_COLUMNS if c not in rec.columns]
    if missing:
        raise DataError(
            f"{f}: column(s) {', '.join(missing)} missing (a results.csv from `hsr-curate bench` has "
            f"{', '.join(RECORD_COLUMNS)})"
        )
    if not pd.api.types.is_numeric_dtype(rec["success_rate"]):
        raise DataError(f"{f}: column 'success_rate' must be numeric")
    return rec


def compare_with_record(df: pd.DataFrame, record_csv: Path, rec: pd.DataFrame | None = None) -> dict:
    """This run's cells next to the same (method, task, seed) cells of a results.csv on record
    (``rec``: the record already read by :func:`read_record`; read here when None).

    The demo is a slice of the paper-cpu protocol with the same data and settings, so its cells
    should equal the recorded ones exactly; the record's averages over all its targets and seeds
    say where the slice sits in the whole run.
    """
    rec = read_record(record_csv) if rec is None else rec
    keys = ["method", "task", "seed"]
    both = df[keys + ["success_rate"]].merge(rec[keys + ["success_rate"]], on=keys, suffixes=("", "_record"))
    same = int((np.isclose(both["success_rate"], both["success_rate_record"])).sum())
    lines = [
        f"## Against the run on record (`{record_csv}`)",
        "",
        f"{len(both)} of this run's {len(df)} cells are in the record; {same} have exactly the recorded "
        "success rate.",
        "",
        "| method | this run (these cells) | record (these cells) | record (all its targets × seeds) |",
        "|---|---|---|---|",
    ]
    rec_avg = summarize(rec)
    rec_avg = rec_avg[rec_avg["task"] == "average"].set_index("method")["mean"]
    for m in _order(sorted(set(df["method"]))):
        mine = both[both["method"] == m]
        if mine.empty:
            continue
        full = f"{100 * rec_avg[m]:.1f}" if m in rec_avg else "–"
        lines.append(
            f"| {DISPLAY.get(m, m)} | {100 * mine['success_rate'].mean():.1f} | "
            f"{100 * mine['success_rate_record'].mean():.1f} | {full} |"
        )
    return {"cells": len(both), "identical": same, "markdown": "\n".join(lines) + "\n"}
