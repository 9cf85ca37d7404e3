"""Config resolution: defaults (the paper's) → YAML → flags."""

from __future__ import annotations

from pathlib import Path

import pytest

from hsr_curate import config as C
from hsr_curate.errors import ConfigError


def test_paper_defaults_live_in_config():
    assert C.ClusterConfig().k == C.PAPER_K == 10
    s = C.ScoreConfig()
    assert (s.alpha, s.beta, s.val_fraction) == (0.6, 0.8, 0.2)
    r = C.RetrieveConfig()
    assert (r.top_episodes, r.keep_frames) == (0.10, 0.30)
    assert C.PlanConfig().candidates == 10


def test_yaml_section_then_flags(tmp_path: Path):
    f = tmp_path / "run.yaml"
    f.write_text("cluster:\n  k: 12\n  seed: 3\nscore:\n  alpha: 0.5\n")
    c = C.resolve(C.ClusterConfig, f, seed=None, k=None)
    assert (c.k, c.seed) == (12, 3)
    c = C.resolve(C.ClusterConfig, f, k=7)
    assert c.k == 7 and c.seed == 3
    assert C.resolve(C.ScoreConfig, f).alpha == 0.5
    c = C.resolve(C.ClusterConfig, None, **{"embedder.model": "/models/x"})
    assert c.embedder.model == "/models/x"


def test_flat_yaml_and_errors(tmp_path: Path):
    f = tmp_path / "flat.yaml"
    f.write_text("keep_frames: 0.5\nk: 4\n")
    assert C.resolve(C.RetrieveConfig, f).keep_frames == 0.5
    bad = tmp_path / "bad.yaml"
    bad.write_text("retrieve:\n  keep_frames: 2.0\n")
    with pytest.raises(ConfigError, match="keep_frames"):
        C.resolve(C.RetrieveConfig, bad)
    with pytest.raises(ConfigError, match="not found"):
        C.resolve(C.RetrieveConfig, tmp_path / "nope.yaml")
    typo = tmp_path / "typo.yaml"
    typo.write_text("cluster:\n  kk: 3\n")
    with pytest.raises(ConfigError, match="kk"):
        C.resolve(C.ClusterConfig, typo)
