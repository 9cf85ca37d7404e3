"""The bench's cached steps: a re-run runs none, a change reruns exactly what is downstream of it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

TASK = "white_mug_in_microwave_and_close"
EVERY_STEP = {"generate", "cluster+score", "plan", "retrieve", "train", "eval", "report"}


def _ran(bench) -> list[tuple[str, str]]:
    return [(s.kind, s.output) for s in bench.ran]


def test_steps_rerun_only_downstream_of_a_change(sim_prior: Path, tmp_path: Path, monkeypatch) -> None:
    from hsr_curate.bench import runner
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc", "random"]})
    first = runner.run_steps(cfg, tmp_path)
    assert {k for k, _ in _ran(first)} == EVERY_STEP  # the prior is given: only the target is generated
    assert list(first.results.columns) == list(pd.read_csv(tmp_path / "results.csv").columns)

    again = runner.run_steps(cfg, tmp_path)
    assert _ran(again) == []
    pd.testing.assert_frame_equal(again.results, first.results)

    # the evaluation's rollouts: every evaluation reruns (and the table), no checkpoint is retrained
    fewer = cfg.model_copy(update={"episodes": 2})
    ev = runner.run_steps(fewer, tmp_path)
    assert _ran(ev) == [
        ("eval", f"runs/bc/{TASK}/seed0"),
        ("eval", f"runs/random/{TASK}/seed0"),
        ("report", "results.csv"),
    ]
    assert ev.results["episodes"].tolist() == [2, 2]

    # a retrieval parameter of one method: its retrieval and its cell; not generate/cluster/plan,
    # nor the cell that reads no retrieval
    variants = runner.variants

    def more_random(methods, ablations=False):
        return [
            dataclasses.replace(v, retrieve={"random_fraction": 0.5}) if v.name == "random" else v
            for v in variants(methods, ablations)
        ]

    monkeypatch.setattr(runner, "variants", more_random)
    rv = runner.run_steps(fewer, tmp_path)
    assert _ran(rv) == [
        ("retrieve", f"retrieved/random/{TASK}"),
        ("train", f"runs/random/{TASK}/seed0"),
        ("eval", f"runs/random/{TASK}/seed0"),
        ("report", "results.csv"),
    ]
    bc = rv.results[rv.results["method"] == "bc"].reset_index(drop=True)
    pd.testing.assert_frame_equal(bc, ev.results[ev.results["method"] == "bc"].reset_index(drop=True))
    rand = rv.results.set_index("method").loc["random"]
    assert rand["retrieved_frames"] > ev.results.set_index("method").loc["random", "retrieved_frames"]
