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


def test_flat_yaml_typo_is_an_error_naming_file_and_key(tmp_path: Path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("keep_frame: 0.5\n")  # keep_frames misspelt: no stage has this field
    with pytest.raises(ConfigError, match=r"flat\.yaml: unknown key 'keep_frame'"):
        C.resolve(C.RetrieveConfig, flat)
    sections = tmp_path / "sections.yaml"
    sections.write_text("cluster:\n  k: 12\nretreive:\n  keep_frames: 0.5\n")  # a misspelt section
    with pytest.raises(ConfigError, match="unknown key 'retreive'"):
        C.resolve(C.ClusterConfig, sections)
    inside = tmp_path / "inside.yaml"
    inside.write_text("retrieve:\n  keep_frame: 0.5\n")
    with pytest.raises(ConfigError, match=r"inside\.yaml: unknown key 'keep_frame'"):
        C.resolve(C.RetrieveConfig, inside)


def test_precedence_defaults_preset_yaml_flags(tmp_path: Path):
    preset = {"episodes": 4, "seeds": [0], "jobs": 2}
    f = tmp_path / "run.yaml"
    f.write_text("bench:\n  episodes: 7\n  jobs: 3\n")
    assert C.BenchConfig().episodes == 50  # the default
    assert C.resolve(C.BenchConfig, None, preset=preset).episodes == 4  # preset > default
    cfg = C.resolve(C.BenchConfig, f, preset=preset, jobs=None)
    assert (cfg.episodes, cfg.jobs, cfg.seeds) == (7, 3, [0])  # YAML > preset, preset's other keys kept
    cfg = C.resolve(C.BenchConfig, f, preset=preset, jobs=5)
    assert (cfg.episodes, cfg.jobs) == (7, 5)  # flag > YAML


def test_bench_verb_applies_preset_then_yaml_then_flags(tmp_path: Path, monkeypatch):
    from _helpers import invoke

    import hsr_curate.bench.runner as runner

    seen = {}

    def fake_run_steps(cfg, out):
        seen["cfg"] = cfg
        raise KeyboardInterrupt  # stop before any work (the verb maps it to exit 130)

    monkeypatch.setattr(runner, "run_steps", fake_run_steps)
    f = tmp_path / "run.yaml"
    f.write_text("bench:\n  episodes: 7\n  seeds: [4, 5]\n")
    invoke("bench", "--preset", "tiny", "--config", str(f), "--seeds", "9", "--out", str(tmp_path / "b"))
    cfg = seen["cfg"]
    tiny = C.BENCH_PRESETS["tiny"]
    assert cfg.episodes == 7 != tiny["episodes"]  # YAML beats the preset
    assert cfg.seeds == [9]  # the flag beats YAML
    assert cfg.methods == tiny["methods"] and cfg.score_steps == tiny["score_steps"]  # preset beats defaults


def test_each_default_lives_once():
    from hsr_curate.latent.behavior import VAEParams
    from hsr_curate.latent.vision import FrameFeatures, ImageVAEParams
    from hsr_curate.retrieve.language import language_stage

    r = C.RetrieveConfig()
    assert VAEParams() == VAEParams.from_config(r)
    feats = FrameFeatures.from_config("flow", r.vision, fps=20)
    assert FrameFeatures("flow") == feats
    assert ImageVAEParams() == ImageVAEParams.from_config(feats, r)
    import inspect

    assert inspect.signature(language_stage).parameters["min_similarity"].default == r.min_similarity
    # the bench's score steps: None means the score stage's own default for the policy's inputs
    assert C.BenchConfig().score_steps is None
    assert C.ScoreConfig(obs="lowdim").steps == C.ScoreConfig().steps  # one steps default for both
    from hsr_curate.train.trainer import FitOptions

    t, o = C.TrainConfig(), FitOptions()
    assert (o.batch_size, o.lr, o.seed, o.augment, o.shift_pad, o.state_noise, o.save_every) == (
        t.batch_size, t.lr, t.seed, t.augment, t.shift_pad, t.state_noise, t.save_every
    )  # fmt: skip
    # functions callable without a config take their defaults from it (a changed default reaches them)
    from hsr_curate.export.sampler import cotraining_sampler
    from hsr_curate.latent.vision import flow_features
    from hsr_curate.skills.cluster import cluster_instructions

    def defaults(fn):
        return {k: p.default for k, p in inspect.signature(fn).parameters.items()}

    c, cl = defaults(cluster_instructions), C.ClusterConfig()
    assert (c["k"], c["seed"], c["restarts"], c["k_range"]) == (cl.k, cl.seed, cl.restarts, cl.k_range)
    assert defaults(cotraining_sampler)["target_ratio"] == t.target_ratio
    v = C.VisionConfig()
    assert (defaults(flow_features)["method"], defaults(flow_features)["grid"]) == (v.flow_method, v.grid)
    b = C.BenchConfig()
    assert (b.encoder, b.obs, b.planner) == (t.encoder, t.obs, C.PlanConfig().planner)


def test_yaml_syntax_error_is_one_line_with_line_and_column(tmp_path: Path):
    f = tmp_path / "broken.yaml"
    f.write_text("cluster:\n  k: [1, 2\n")
    with pytest.raises(ConfigError) as e:
        C.resolve(C.ClusterConfig, f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: not valid YAML (line 3, column 1: ") and "\n" not in msg, msg


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("cluster: {k: -1}\n", "cluster.k: must be at least 1 (got -1)"),
        ("cluster: {k: abc}\n", "cluster.k: must be an integer or 'auto' (got 'abc')"),
        ("k: 0\n", "k: must be at least 1 (got 0)"),  # a flat file: no section to name
        ("cluster: {engine: {workers: 0}}\n", "cluster.engine.workers: must be at least 1 (got 0)"),
        ("cluster: {k_range: [4, x]}\n", "cluster.k_range[1]: must be an integer (got 'x')"),
        ("cluster: {features: words}\n", "cluster.features: must be 'skill' or 'plain' (got 'words')"),
    ],
)
def test_a_bad_yaml_value_names_file_section_and_field(tmp_path: Path, text: str, line: str):
    f = tmp_path / "neg.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        C.resolve(C.ClusterConfig, f)
    assert str(e.value) == f"{f}: {line}"


def test_a_bad_flag_value_still_names_the_flag(tmp_path: Path):
    f = tmp_path / "ok.yaml"
    f.write_text("cluster: {k: 5}\n")
    with pytest.raises(ConfigError) as e:
        C.resolve(C.ClusterConfig, f, k=-1)
    assert str(e.value) == "--k: must be at least 1 (got -1)"
    with pytest.raises(ConfigError) as e:
        C.resolve(C.ClusterConfig, None, flag_names={"engine.workers": "--workers"}, **{"engine.workers": 0})
    assert str(e.value) == "--workers: must be at least 1 (got 0)"


def test_cluster_cli_names_the_config_file_before_reading_the_prior(tmp_path: Path):
    from _helpers import invoke

    f = tmp_path / "neg.yaml"
    f.write_text("cluster: {k: -1}\n")
    r = invoke("cluster", str(tmp_path / "no-prior"), "--out", str(tmp_path / "s"), "--config", str(f))
    assert r.exit_code == 2 and r.stderr.strip() == f"error: {f}: cluster.k: must be at least 1 (got -1)"


@pytest.mark.parametrize(
    ("text", "cls", "message"),
    [
        # a field of a nested model (retrieve.vision.grid) at top level: no stage reads it there
        ("grid: 8\n", C.RetrieveConfig, "unknown key 'grid'"),
        ("shard_frames: 5\n", C.ClusterConfig, "unknown key 'shard_frames'"),
        # a section that is not a mapping would be dropped
        ("train: [1, 2]\n", C.TrainConfig, "section 'train' must be a mapping"),
        ("cluster: 5\n", C.TrainConfig, "section 'cluster' must be a mapping"),
        # flat keys beside sections: the train stage would read only its section and drop seed
        ("seed: 3\ntrain:\n  lr: 0.01\n", C.TrainConfig, r"top-level key 'seed' beside section\(s\) train"),
        ("seed: 3\ntrain:\n  lr: 0.01\n", C.ClusterConfig, r"top-level key 'seed' beside section\(s\) train"),
        # bench builds every stage's config itself: another stage's section would be ignored
        ("bench:\n  episodes: 7\ntrain:\n  lr: 9.0\n", C.BenchConfig, "'train' is not read by bench"),
        ("k: 3\n", C.BenchConfig, "'k' is not read by bench"),
    ],
)
def test_a_config_key_no_stage_would_read_is_an_error(tmp_path: Path, text: str, cls, message: str):
    """Every key of a config file reaches a stage, or the file is refused naming the key: before,
    each of these loaded (exit 0) and the key was silently ignored."""
    f = tmp_path / "run.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message) as e:
        C.resolve(cls, config_file=f)
    assert str(e.value).startswith(f"{f}: ") and "\n" not in str(e.value)


def test_an_empty_section_is_the_stage_defaults(tmp_path: Path):
    f = tmp_path / "run.yaml"
    f.write_text("train:\ncluster:\n  k: 4\n")
    assert C.resolve(C.TrainConfig, config_file=f) == C.TrainConfig()
    assert C.resolve(C.ClusterConfig, config_file=f).k == 4
    f.write_text("bench:\n  episodes: 7\n")
    assert C.resolve(C.BenchConfig, config_file=f).episodes == 7
