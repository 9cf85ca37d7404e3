"""Training modes, determinism, resume, refusal to overwrite, and the ``train`` verb."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.train.two_stage import plan_stages, train, work_dir_for


def _weights(run):
    from safetensors.numpy import load_file

    return load_file(str(run / "model.safetensors"))


@pytest.mark.parametrize(
    ("mode", "available", "expect"),
    [
        ("bc", {"target"}, [("bc", 8, [("target", 1.0)])]),
        ("cotrain", {"target", "d_lang", "d_rerank"}, [("cotrain", 8, [("target", 0.5), ("d_rerank", 0.5)])]),
        ("cotrain", {"target", "d_lang"}, [("cotrain", 8, [("target", 0.5), ("d_lang", 0.5)])]),
        (
            "two-stage",
            {"target", "d_lang", "d_rerank"},
            [("pretrain", 4, [("d_lang", 1.0)]), ("finetune", 4, [("target", 0.5), ("d_rerank", 0.5)])],
        ),
        (
            "two-stage",
            {"target", "d_lang"},
            [("pretrain", 4, [("d_lang", 1.0)]), ("finetune", 4, [("target", 1.0)])],
        ),
    ],
)
def test_plan_stages(tiny_config, mode, available, expect):
    plans = plan_stages(tiny_config(mode=mode), available)
    assert [(p.name, p.steps, p.parts) for p in plans] == expect
    assert sum(p.steps for p in plans) == 8  # same total in every mode


def test_plan_stages_errors_and_target_only(tiny_config):
    with pytest.raises(HsrError, match="d_lang"):
        plan_stages(tiny_config(mode="two-stage"), {"target"})
    with pytest.raises(HsrError, match="cotrain"):
        plan_stages(tiny_config(mode="cotrain"), {"target"})
    plans = plan_stages(tiny_config(finetune_on="target"), {"target", "d_lang", "d_rerank"})
    assert plans[1].parts == [("target", 1.0)]


def test_two_stage_is_deterministic_and_resumable(tiny_config, target_root, retrieved_dir, tmp_path):
    from hsr_curate.train.policy import load_checkpoint

    cfg = tiny_config()
    a = train(target_root, retrieved_dir, cfg, tmp_path / "a", show_progress=False)
    assert a.total_steps == 8 and [s["name"] for s in a.stages] == ["pretrain", "finetune"]
    assert a.stages[1]["datasets"]["d_rerank"]["frames"] == 16
    assert json.loads((tmp_path / "a" / "run.json").read_text())["mode"] == "two-stage"
    assert not work_dir_for(tmp_path / "a").exists()
    train(target_root, retrieved_dir, cfg, tmp_path / "b", show_progress=False)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)
    # interrupted after 5 steps (inside the finetune stage), then resumed: same weights as uninterrupted
    part = train(target_root, retrieved_dir, cfg, tmp_path / "c", show_progress=False, stop_after=5)
    assert part.total_steps == 5 and not (tmp_path / "c").exists()
    assert (work_dir_for(tmp_path / "c") / "checkpoints" / "last" / "trainer.pt").is_file()
    c = train(target_root, retrieved_dir, cfg, tmp_path / "c", show_progress=False)
    assert c.resumed_from == 5 and c.total_steps == 8
    wc = _weights(tmp_path / "c")
    assert all(np.array_equal(wa[k], wc[k]) for k in wa)
    other = train(target_root, retrieved_dir, tiny_config(seed=1), tmp_path / "d", show_progress=False)
    assert other.total_steps == 8 and not all(np.array_equal(wa[k], _weights(tmp_path / "d")[k]) for k in wa)
    pol = load_checkpoint(tmp_path / "a")
    obs = {"observation.state": np.zeros(8, np.float32)}
    obs |= {f"observation.images.{c}": np.zeros((16, 16, 3), np.uint8) for c in ("image", "wrist_image")}
    assert pol.act(obs, "pick up the red block").shape == (7,)
    with pytest.raises(HsrError, match="exists"):
        train(target_root, retrieved_dir, cfg, tmp_path / "a", show_progress=False)


def test_bc_needs_no_retrieval_but_cotrain_does(tiny_config, target_root, tmp_path):
    r = train(
        target_root, None, tiny_config(mode="bc", use_images=False), tmp_path / "bc", show_progress=False
    )
    assert r.stages == [
        {"name": "bc", "steps": 8, "datasets": {"target": {"weight": 1.0, "frames": 36, "episodes": 3}}}
    ]
    with pytest.raises(HsrError, match="--retrieved"):
        train(target_root, None, tiny_config(mode="cotrain"), tmp_path / "co", show_progress=False)


def test_changed_config_does_not_resume_silently(tiny_config, target_root, retrieved_dir, tmp_path):
    cfg = tiny_config(mode="cotrain", use_images=False)
    train(target_root, retrieved_dir, cfg, tmp_path / "r", show_progress=False, stop_after=2)
    with pytest.raises(HsrError, match="unfinished run"):
        train(
            target_root, retrieved_dir, tiny_config(mode="cotrain", use_images=False, seed=3), tmp_path / "r"
        )
    r = train(target_root, retrieved_dir, cfg.model_copy(update={"seed": 3}), tmp_path / "r", overwrite=True)
    assert r.resumed_from is None and r.total_steps == 8


def test_train_verb_json(tiny_config, target_root, retrieved_dir, tmp_path):
    from typer.testing import CliRunner

    from hsr_curate.cli import app

    yaml_cfg = tmp_path / "run.yaml"
    yaml_cfg.write_text("train:\n  batch_size: 8\n  chunk: 4\n  image_size: 16\n  use_images: false\n")
    args = ["train", "--target", str(target_root), "--retrieved", str(retrieved_dir), "--mode", "cotrain"]
    args += [
        "--pretrain-steps",
        "2",
        "--finetune-steps",
        "2",
        "--target-ratio",
        "0.75",
        "--config",
        str(yaml_cfg),
    ]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["mode"] == "cotrain" and doc["total_steps"] == 4 and doc["config"]["target_ratio"] == 0.75
    assert doc["stages"][0]["datasets"]["d_rerank"]["weight"] == 0.25
    assert (tmp_path / "run" / "policy.json").is_file()


def test_spatial_softmax_run_is_deterministic_and_finetunes_with_its_encoder(
    tiny_config, target_root, retrieved_dir, tmp_path
):
    """``encoder`` reaches the checkpoint; a run is bit-identical per seed; ``--pretrained`` keeps it."""
    cfg = tiny_config(mode="bc", encoder="spatial_softmax", coord_conv=True)
    train(target_root, None, cfg, tmp_path / "a", show_progress=False)
    train(target_root, None, cfg, tmp_path / "b", show_progress=False)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert any(k.endswith("log_temp") for k in wa) and all(np.array_equal(wa[k], wb[k]) for k in wa)
    saved = json.loads((tmp_path / "a" / "policy.json").read_text())["config"]
    assert saved["encoder"] == "spatial_softmax" and saved["coord_conv"] is True
    # finetuning from it (the encoder flag of the new config is ignored: the checkpoint decides)
    fine = tiny_config(mode="bc", pretrained=str(tmp_path / "a"), pretrain_steps=0, finetune_steps=2)
    train(target_root, None, fine, tmp_path / "c", show_progress=False)
    assert json.loads((tmp_path / "c" / "policy.json").read_text())["config"]["encoder"] == "spatial_softmax"
