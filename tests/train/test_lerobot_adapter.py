"""lerobot policies through lerobot's own machinery: ACT for a few steps on CPU, SmolVLA's offline error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.train.two_stage import train

SMALL_ACT = {
    "dim_model": 32,
    "n_heads": 2,
    "dim_feedforward": 64,
    "n_encoder_layers": 1,
    "n_vae_encoder_layers": 1,
}


def test_act_two_stage_trains_and_acts(tiny_config, target_root, retrieved_dir, tmp_path):
    from hsr_curate.train.lerobot_adapter import load_checkpoint

    cfg = tiny_config(
        policy="lerobot:act", pretrain_steps=1, finetune_steps=1, batch_size=2, lerobot_overrides=SMALL_ACT
    )
    r = train(target_root, retrieved_dir, cfg, tmp_path / "act", show_progress=False)
    assert r.total_steps == 2 and np.isfinite(r.final_loss)
    meta = json.loads((tmp_path / "act" / "policy.json").read_text())
    assert meta["type"] == "lerobot" and meta["policy_type"] == "act"
    pol = load_checkpoint(tmp_path / "act")
    pol.reset()
    obs = {"observation.state": np.zeros(8, np.float32)}
    obs |= {f"observation.images.{c}": np.zeros((16, 16, 3), np.uint8) for c in ("image", "wrist_image")}
    a = pol.act(obs, "pick up the red block")
    assert a.shape == (7,) and np.isfinite(a).all()


def test_smolvla_says_why_it_cannot_run_offline(tiny_config, target_root, retrieved_dir, tmp_path):
    with pytest.raises(HsrError, match="smolvla.*--pretrained"):
        train(
            target_root,
            retrieved_dir,
            tiny_config(policy="lerobot:smolvla"),
            tmp_path / "s",
            show_progress=False,
        )


def test_missing_optional_package_is_one_clear_error(tiny_config, target_root, retrieved_dir, tmp_path):
    import importlib.util

    if importlib.util.find_spec("diffusers") is not None:
        pytest.skip("diffusers is installed: lerobot:diffusion can be built")
    with pytest.raises(HsrError, match="diffusers"):
        cfg = tiny_config(policy="lerobot:diffusion")
        train(target_root, retrieved_dir, cfg, tmp_path / "d", show_progress=False)
