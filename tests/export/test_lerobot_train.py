"""An exported subset trains with lerobot's own ``lerobot-train`` (ACT, CPU, 2 steps, offline).

The console script spends most of its time importing lerobot: 13 s on an idle 2-core machine,
34-59 s on a loaded one. ``accelerate`` (which lerobot-train needs) is a core dependency, so this
runs in the default suite.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

LEROBOT_TRAIN = Path(sys.executable).parent / "lerobot-train"


def test_lerobot_train_act_on_the_rerank_subset(retrieval_out, tmp_path):
    assert importlib.util.find_spec("accelerate") is not None, "lerobot-train needs accelerate"
    assert LEROBOT_TRAIN.exists(), f"{LEROBOT_TRAIN}: lerobot's console script is missing"
    subset = retrieval_out["out"] / "d_rerank"
    run_dir = tmp_path / "train"
    cmd = [
        str(LEROBOT_TRAIN),
        "--dataset.repo_id=local/d_rerank",
        f"--dataset.root={subset}",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--policy.dim_model=64",
        "--policy.n_heads=2",
        "--policy.dim_feedforward=128",
        "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1",
        "--policy.chunk_size=4",
        "--policy.n_action_steps=4",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--log_freq=1",
        "--save_freq=2",
        "--wandb.enable=false",
        f"--output_dir={run_dir}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "2", "OMP_WAIT_POLICY": "PASSIVE"}
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "End of training" in p.stdout + p.stderr
    assert "dataset.num_frames=33" in p.stdout + p.stderr
    model = run_dir / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors"
    assert model.is_file() and model.stat().st_size > 0
