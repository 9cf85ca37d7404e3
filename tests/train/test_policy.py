"""The bundled policy: checkpoint round trip, the Policy protocol, chunk execution."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hsr_curate.errors import DataError
from hsr_curate.train.policy import (
    BundledConfig,
    BundledPolicy,
    Normalizer,
    build_model,
    chunk_loss,
    load_checkpoint,
    save_checkpoint,
)

CFG = dict(state_dim=8, action_dim=7, cameras=["images.image"], camera_keys=["observation.images.image"])


def _obs(size=16):
    return {
        "observation.state": np.ones(8, np.float32),
        "observation.images.image": np.zeros((size, size, 3), np.uint8),
    }


def _norm():
    rng = np.random.default_rng(0)
    return Normalizer.fit(rng.normal(size=(50, 8)), rng.normal(size=(50, 7)))


def test_checkpoint_round_trip(tmp_path):
    import torch

    cfg = BundledConfig(**CFG, image_size=16, chunk=4, text_dim=384)
    model = build_model(cfg)
    save_checkpoint(tmp_path, model, cfg, _norm())
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert meta["type"] == "bundled" and {p.name for p in tmp_path.iterdir()} == {
        "policy.json", "model.safetensors", "normalization.json"
    }  # fmt: skip
    pol = load_checkpoint(tmp_path)
    for k, v in model.state_dict().items():
        assert torch.equal(v, pol.model.state_dict()[k])
    a = pol.act(_obs(size=24), "pick up the red block")  # other sizes are resized
    assert a.shape == (7,) and a.dtype == np.float32 and np.isfinite(a).all()


def test_rejects_other_types(tmp_path):
    (tmp_path / "policy.json").write_text(json.dumps({"type": "lerobot"}))
    with pytest.raises(DataError, match="type"):
        load_checkpoint(tmp_path)


class _Counting(BundledPolicy):
    """Deterministic chunks: prediction ``n`` is ``n * 100 + step`` in every action dim."""

    def __init__(self, cfg):
        super().__init__(None, cfg, _norm())
        self.calls = 0

    def predict_chunk(self, obs, instruction):
        self.calls += 1
        return np.tile(((self.calls - 1) * 100 + np.arange(self.cfg.chunk))[:, None], (1, 7)).astype(
            np.float32
        )


def test_open_loop_executes_n_action_steps():
    pol = _Counting(BundledConfig(**CFG, chunk=4, n_action_steps=3))
    acts = [pol.act(_obs(), "x")[0] for _ in range(7)]
    assert acts == [0, 1, 2, 100, 101, 102, 200] and pol.calls == 3
    pol.reset()
    pol.act(_obs(), "x")
    assert pol.calls == 4


def test_temporal_ensemble_weights_older_first():
    pol = _Counting(BundledConfig(**CFG, chunk=4, temporal_ensemble=0.5))
    assert pol.act(_obs(), "x")[0] == 0
    # step 1: chunk 0 says 1 (weight 1), chunk 1 says 100 (weight e^-0.5)
    w = np.exp(-0.5)
    assert pol.act(_obs(), "x")[0] == pytest.approx((1 + 100 * w) / (1 + w))


def test_chunk_loss_ignores_padding():
    import torch

    pred = torch.zeros(1, 3, 2)
    target = torch.tensor([[[1.0, 1.0], [3.0, 3.0], [100.0, 100.0]]])
    valid = torch.tensor([[1.0, 1.0, 0.0]])
    assert chunk_loss(pred, target, valid, "l1").item() == pytest.approx(2.0)
    assert chunk_loss(pred, target, valid, "mse").item() == pytest.approx(5.0)
