"""Table I arithmetic and formatting from a results table."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from hsr_curate.bench.report import (
    MIN_BOOTSTRAP_PAIRS,
    bar_chart,
    best_baseline,
    difference_markdown,
    paired_difference,
    summarize,
    to_markdown,
)
from hsr_curate.bench.variants import variant, variants
from hsr_curate.errors import ConfigError


def _df() -> pd.DataFrame:
    rows = []
    for seed, (a, b) in enumerate([(0.2, 0.4), (0.4, 0.6)]):
        rows += [
            {"method": "bc", "task": "t1", "seed": seed, "success_rate": a, "episodes": 10},
            {"method": "bc", "task": "t2", "seed": seed, "success_rate": 0.0, "episodes": 10},
            {"method": "hsr", "task": "t1", "seed": seed, "success_rate": b, "episodes": 10},
            {"method": "hsr", "task": "t2", "seed": seed, "success_rate": 0.2, "episodes": 10},
        ]
    return pd.DataFrame(rows)


def test_summary_mean_std_and_average():
    s = summarize(_df()).set_index(["method", "task"])
    assert abs(s.loc[("bc", "t1"), "mean"] - 0.3) < 1e-9
    assert abs(s.loc[("bc", "t1"), "std"] - pd.Series([0.2, 0.4]).std()) < 1e-9
    # average: per seed over tasks (bc: 0.1, 0.2), then over seeds
    assert abs(s.loc[("bc", "average"), "mean"] - 0.15) < 1e-9
    assert abs(s.loc[("hsr", "average"), "mean"] - 0.35) < 1e-9


def test_markdown_bolds_best_and_orders_methods(tmp_path: Path):
    md = to_markdown(_df())
    lines = [x for x in md.splitlines() if x.startswith("| ")]
    assert lines[0].startswith("| method | t1 | t2 | average |")
    assert lines[1].startswith("| BC |") and lines[2].startswith("| HSR |")
    assert "**50.0 ± 14.1**" in lines[2] and "**35.0 ± 7.1**" in lines[2]
    assert "**" not in lines[1]
    png = bar_chart(_df(), tmp_path / "r.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_variants_train_modes():
    vs = {v.name: v for v in variants(["bc", "language", "hsr"], ablations=True)}
    assert vs["bc"].method is None and vs["bc"].train_mode == "bc"
    assert vs["language"].train_mode == "cotrain" and vs["hsr"].train_mode == "two-stage"
    assert vs["hsr-no-rerank"].retrieve == {"rerank": False} and vs["hsr-plan-human"].human_plan
    assert vs["hsr-plan-llm"].plan_mode == "llm" and vs["hsr-no-skill-gate"].retrieve == {"skill_gate": False}
    assert vs["hsr-plan-human"].oracle_input and not vs["hsr"].oracle_input


def test_sweep_and_unknown_variant_names():
    assert variant("hsr-F0.5").retrieve == {"keep_frames": 0.5}
    assert variant("hsr-M20").retrieve == {"top_episodes": 20.0}
    assert variant("oracle").oracle_input
    with pytest.raises(ConfigError, match="unknown method 'hsr-X1'"):
        variant("hsr-X1")
    m = variant("br-matched")
    assert (m.method, m.train_mode, m.retrieve) == ("br", "cotrain", {"budget": "matched"})
    with pytest.raises(ConfigError, match="unknown method 'random-matched'"):
        variant("random-matched")  # only the frame-level baselines have one


def test_paired_difference_bootstrap_ci():
    rows = []
    for t in range(5):
        for seed in range(3):
            rows.append({"method": "hsr", "task": f"t{t}", "seed": seed, "success_rate": 0.5 + 0.02 * seed})
            rows.append({"method": "br", "task": f"t{t}", "seed": seed, "success_rate": 0.3})
            rows.append({"method": "bc", "task": f"t{t}", "seed": seed, "success_rate": 0.1 * (t % 2)})
    df = pd.DataFrame(rows)
    assert best_baseline(df) == "br"
    r = paired_difference(df, "hsr", "br")
    assert r["pairs"] == 15 and abs(r["mean"] - 0.22) < 1e-9
    assert r["ci_low"] <= 0.22 <= r["ci_high"] and r["excludes_zero"]
    tie = paired_difference(df, "br", "br")
    assert tie["mean"] == 0 and not tie["excludes_zero"]
    md = difference_markdown(df)
    assert "Best baseline by average success: **BR**" in md and "| BR (best) | 15 | +22.0 |" in md


def test_paired_difference_gives_no_ci_for_too_few_pairs():
    """One pair used to print a zero-width CI that 'excludes 0'; below the minimum there is no CI."""
    pair = (("hsr", 0.1), ("language", 0.5))

    def rows(tasks):
        return [{"method": m, "task": t, "seed": 0, "success_rate": v} for t in tasks for m, v in pair]

    df = pd.DataFrame(rows([f"t{t}" for t in range(MIN_BOOTSTRAP_PAIRS - 1)]))
    r = paired_difference(df, "hsr", "language")
    assert r["pairs"] == MIN_BOOTSTRAP_PAIRS - 1 and abs(r["mean"] + 0.4) < 1e-9
    assert r["excludes_zero"] is None and r["ci_low"] is None
    md = difference_markdown(df)
    assert f"too few pairs (< {MIN_BOOTSTRAP_PAIRS})" in md and "| -40.0 | — |" in md
    more = pd.concat([df, pd.DataFrame(rows(["extra"]))])
    assert paired_difference(more, "hsr", "language")["excludes_zero"] is True


def test_rows_that_trained_on_the_same_data_are_named() -> None:
    """Rows equal by construction (same ``training_data`` in every cell) get a caption; rows that
    share data in only some cells do not."""
    from hsr_curate.bench.report import results_markdown, same_data_rows

    rows = []
    for task in ("a", "b"):
        for seed in (0, 1):
            for method, key in [("hsr", f"{task}{seed}"), ("hsr-plan-human", f"{task}{seed}"),
                                ("bc", f"bc{task}{seed}"),
                                ("hsr-plan-llm", f"{task}{seed}" if task == "a" else "other")]:  # fmt: skip
                rows.append({"method": method, "task": task, "seed": seed, "success_rate": 0.1,
                             "progress": 0.2, "episodes": 50, "training_data": key})  # fmt: skip
    df = pd.DataFrame(rows)
    assert same_data_rows(df) == [["hsr", "hsr-plan-human"]]
    md = results_markdown(df)
    assert "same frames in every cell" in md and "HSR = HSR, human plan" in md
    assert "LLM-only" not in md.split("same frames in every cell")[1].split("\n")[0]
    assert "same frames" not in results_markdown(df.drop(columns="training_data"))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("a,b\n1,2\n", "column(s) method, task, seed, success_rate missing"),
        ("method,task,seed\nhsr,t,0\n", "column(s) success_rate missing"),
        ("method,task,seed,success_rate\nhsr,t,0,high\n", "column 'success_rate' must be numeric"),
        ("", "not a readable CSV"),
    ],
)
def test_compare_file_is_checked_before_any_step_runs(tmp_path: Path, monkeypatch, text, needle):
    from _helpers import invoke

    import hsr_curate.bench.runner as runner

    ran = []
    monkeypatch.setattr(runner, "run_steps", lambda cfg, out: ran.append(out))
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    r = invoke("bench", "--preset", "tiny", "--out", str(tmp_path / "b"), "--compare", str(bad))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and not ran, r.stderr
    assert lines[0].startswith(f"error: {bad}: ") and needle in lines[0], lines[0]


def test_read_record_reads_a_results_csv(tmp_path: Path):
    from hsr_curate.bench.report import read_record
    from hsr_curate.errors import DataError

    f = tmp_path / "results.csv"
    f.write_text("method,task,seed,success_rate,progress\nhsr,t,0,0.5,0.7\n")
    assert list(read_record(f)["success_rate"]) == [0.5]
    with pytest.raises(DataError, match="--compare file not found"):
        read_record(tmp_path / "nope.csv")


def test_dry_run_lines_account_for_every_cell(tmp_path):
    """The first line's counts add up to the cells in all: those waiting for a retrieval this run
    still has to make are named there, not only on a later line."""
    from hsr_curate.bench.report import preview_lines

    cells = {"total": 4, "cached": 1, "train": 1, "evaluate": 0, "copy": 1, "unknown": 1, "to_run": 2}
    lines = preview_lines({"cells": cells, "estimate": None, "steps": {"to_run": {}}}, tmp_path / "h.jsonl")
    assert lines[0] == (
        "cells: 4 in all, 1 cached, 1 to train, 1 to copy from a twin with the same training data, "
        "1 waiting for a retrieval"
    )
    assert "no estimate for cells" in lines[-1]


def test_source_actions_variants_are_the_method_trained_with_source_labels():
    from hsr_curate.bench.variants import variant
    from hsr_curate.errors import ConfigError

    for base in ("hsr", "br", "iwr", "strap", "flow"):
        v, b = variant(f"{base}-source-actions"), variant(base)
        assert (v.method, v.train_mode, v.retrieve, v.plan_tag) == (
            b.method,
            b.train_mode,
            b.retrieve,
            b.plan_tag,
        )
        assert v.train == {"retrieved_actions": "source"} and b.train == {}
    with pytest.raises(ConfigError, match="unknown method 'language-source-actions'"):
        variant("language-source-actions")  # whole episodes: nothing is cut, so nothing to read past
