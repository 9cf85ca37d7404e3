"""Table I of the paper from rollouts: ``results.csv`` → ``results.md`` + a bar chart.

Every number comes from the ``results.csv`` rows the runner wrote after evaluating policies in the
simulator; nothing here is typed in. Mean ± std is over seeds; the best mean per column is bold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

RESULT_COLUMNS = [
    "method", "task", "seed", "success_rate", "progress", "episodes", "retrieved_frames", "train_steps",
]  # fmt: skip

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
}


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
        lines.append(f"| {DISPLAY.get(m, m)} | " + " | ".join(cells) + " |")
    lines.append("")
    if len(tasks) > 1:
        lines.append("Tasks: " + "; ".join(f"`{t}`" for t in tasks[:-1]))
    return "\n".join(lines) + "\n"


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
