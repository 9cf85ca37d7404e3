"""The paper's real-robot recipe: pretrain on D_rerank, then finetune on the target alone."""

from __future__ import annotations

import json

import pytest

from hsr_curate.errors import HsrError
from hsr_curate.train.two_stage import plan_phases

ALL = {"target", "d_lang", "d_rerank"}


@pytest.mark.parametrize(
    ("pretrain_on", "finetune_on", "pre", "fine"),
    [
        ("rerank", "target", [("d_rerank", 1.0)], [("target", 1.0)]),
        ("lang", "target+lang", [("d_lang", 1.0)], [("target", 0.5), ("d_lang", 0.5)]),
        ("lang", "target+rerank", [("d_lang", 1.0)], [("target", 0.5), ("d_rerank", 0.5)]),
    ],
)
def test_pretrain_and_finetune_sets(tiny_config, pretrain_on, finetune_on, pre, fine):
    plans = plan_phases(tiny_config(pretrain_on=pretrain_on, finetune_on=finetune_on), ALL)
    assert [(p.name, p.steps, p.parts) for p in plans] == [("pretrain", 4, pre), ("finetune", 4, fine)]


def test_pretrain_on_rerank_needs_d_rerank(tiny_config):
    with pytest.raises(HsrError, match="--pretrain-on rerank.*d_rerank"):
        plan_phases(tiny_config(pretrain_on="rerank"), {"target", "d_lang"})


def test_train_verb_runs_the_real_robot_recipe(target_root, retrieved_dir, tmp_path):
    from _helpers import invoke

    cfg = tmp_path / "run.yaml"
    cfg.write_text("train:\n  batch_size: 8\n  chunk: 4\n  image_size: 16\n  use_images: false\n")
    res = invoke(
        "train", "--target", str(target_root), "--retrieved", str(retrieved_dir), "--pretrain-on", "rerank",
        "--finetune-on", "target", "--pretrain-steps", "2", "--finetune-steps", "2", "--config", str(cfg),
        "--out", str(tmp_path / "run"), "--json",
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    assert [list(s["datasets"]) for s in doc["stages"]] == [["d_rerank"], ["target"]]
    assert doc["stages"][0]["datasets"]["d_rerank"]["frames"] == 16  # 2 episodes x 8 frames
    assert doc["config"]["pretrain_on"] == "rerank" and doc["config"]["finetune_on"] == "target"
