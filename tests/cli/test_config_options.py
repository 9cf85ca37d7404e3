"""Each verb's config flags are derived from its stage config (hsr_curate.verbs._config_options)."""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import pytest
import typer
from _helpers import invoke
from pydantic import BaseModel, Field
from typer.testing import CliRunner

from hsr_curate import config as C
from hsr_curate.cli import app
from hsr_curate.errors import ConfigError
from hsr_curate.verbs import bench, cluster, plan, publish, retrieve, score, sim, train
from hsr_curate.verbs._config_options import config_options

VERBS = {
    "cluster": (cluster.cluster, C.ClusterConfig),
    "score": (score.score, C.ScoreConfig),
    "plan": (plan.plan, C.PlanConfig),
    "retrieve": (retrieve.retrieve, C.RetrieveConfig),
    "encode": (retrieve.encode, C.RetrieveConfig),
    "train": (train.train, C.TrainConfig),
    "bench": (bench.bench, C.BenchConfig),
    "sim generate": (sim.generate_cmd, C.GenerateConfig),
    "sim eval": (sim.eval_cmd, C.SimEvalConfig),
    "sim show": (sim.show_cmd, C.SimShowConfig),
    "publish": (publish.publish, C.PublishConfig),
}


def _leaves(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, field in model.model_fields.items():
        if name == "section":
            continue
        tp = field.annotation
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            out += _leaves(tp, f"{prefix}{name}.")
        else:
            out.append(prefix + name)
    return out


def _options(verb: str) -> set[str]:
    """The options of ``verb`` ("sim eval": a subcommand)."""
    cmd = typer.main.get_command(app)
    for name in verb.split():
        cmd = cmd.commands[name]
    return {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_config_field_has_a_flag_on_its_verb(verb):
    fn, cls = VERBS[verb]
    opts = _options(verb)
    excluded = fn.config_excluded
    assert all(why.strip() for why in excluded.values())  # every exclusion says why
    for key in _leaves(cls):
        if any(key == e or key.startswith(e + ".") for e in excluded):
            continue
        assert fn.config_flags.get(key) in opts, f"{verb}: config field '{key}' has no flag"
        help_ = cls.model_fields[key.split(".")[0]].description if "." not in key else "nested"
        assert help_, f"{cls.__name__}.{key}: no Field(description=...) for its --help"


def test_public_flag_names_are_kept():
    """The spellings README and scripts use, where they differ from the field name."""
    assert {"--k", "--model", "--engine", "--workers", "--ray-address", "--weight-by-episodes"} <= _options(
        "cluster"
    )
    assert {"--no-copy", "--no-decompose", "--no-rerank", "--no-skill-gate", "--camera", "--features"} <= (
        _options("retrieve")
    )
    encode = _options("encode")
    assert {
        "--epochs",
        "--latent",
        "--seed",
        "--features",
        "--engine",
        "--shard-frames",
        "--remote-base",
    } <= encode
    assert not encode & {"--method", "--top-episodes", "--camera"}  # retrieve's, not encode's
    assert {"--include-failures", "--budget-frames", "--strap-features", "--seed"} <= _options("retrieve")
    assert {"--prior-episodes", "--methods", "--seeds", "--tasks", "--ablations", "--preset"} <= _options(
        "bench"
    )
    assert {"--skills", "--out", "--steps", "--alpha", "--beta", "--include-failures"} <= _options("score")
    assert {
        "--out", "--suite", "--episodes-per-task", "--seed", "--image-size", "--video", "--no-video",
        "--cameras", "--workers", "--tasks", "--repo-id", "--overwrite", "--json",
    } <= _options("sim generate")  # fmt: skip
    assert {
        "--policy", "--suite", "--task", "--episodes", "--seeds", "--image-size", "--max-steps",
        "--num-envs", "--json",
    } <= _options("sim eval")  # fmt: skip
    assert {"--task", "--out", "--suite", "--frames", "--seed", "--image-size", "--overwrite", "--json"} <= (
        _options("sim show")
    )
    assert {"--repo-id", "--private", "--branch", "--tag", "--license", "--dry-run", "--endpoint"} <= (
        _options("publish")
    )


# ---- a field added to a config appears on the CLI with no second edit ------------------------------
class DemoConfig(C.StageConfig):
    section: str = Field(default="demo_stage", exclude=True, repr=False)
    demo_steps: int = Field(default=3, ge=1, description="How many demo steps.")
    demo_mode: Literal["fast", "slow"] = Field(default="fast", description="Speed.")
    demo_dims: tuple[int, ...] = Field(default=(0, 1), description="Dimensions.")
    demo_on: bool = Field(default=True, description="Switch.")
    demo_k: int | Literal["auto"] = Field(default=2, description="A number or auto.")
    demo_extra: dict[str, Any] = Field(default_factory=dict, description="Extra fields.")
    engine: C.EngineConfig = Field(default_factory=C.EngineConfig)


def _demo_app(cls: type[C.StageConfig], seen: dict) -> typer.Typer:
    demo = typer.Typer()

    @demo.command()
    @config_options(cls)
    def run(
        out: Annotated[Path, typer.Option("--out")],
        config: Annotated[Path | None, typer.Option("--config")] = None,
        *,
        cfg: C.StageConfig,
    ) -> None:
        seen["cfg"], seen["out"] = cfg, out

    return demo


def test_generated_flags_parse_and_keep_the_precedence(tmp_path):
    seen: dict = {}
    demo = _demo_app(DemoConfig, seen)
    helptext = CliRunner().invoke(demo, ["--help"], terminal_width=200).stdout
    for text in ("--demo-steps", "How many demo steps", "--no-demo-on", "--demo-mode", "--engine-workers"):
        assert text in helptext
    args = ["--out", "o", "--demo-steps", "7", "--demo-mode", "slow", "--demo-dims", "2,3", "--no-demo-on"]
    args += ["--demo-k", "auto", "--demo-extra", "{heads: 4}", "--engine-workers", "2"]
    res = CliRunner().invoke(demo, args)
    assert res.exit_code == 0, res.output
    cfg = seen["cfg"]
    assert (cfg.demo_steps, cfg.demo_mode, cfg.demo_dims, cfg.demo_on) == (7, "slow", (2, 3), False)
    assert (cfg.demo_k, cfg.demo_extra, cfg.engine.workers, seen["out"]) == (
        "auto",
        {"heads": 4},
        2,
        Path("o"),
    )
    # not given: the YAML's value stays (defaults < YAML < flags)
    f = tmp_path / "run.yaml"
    f.write_text("demo_stage:\n  demo_steps: 5\n  demo_k: 9\n")
    assert CliRunner().invoke(demo, ["--out", "o", "--config", str(f)]).exit_code == 0
    assert (seen["cfg"].demo_steps, seen["cfg"].demo_k, seen["cfg"].demo_on) == (5, 9, True)
    assert CliRunner().invoke(demo, ["--out", "o", "--config", str(f), "--demo-steps", "8"]).exit_code == 0
    assert seen["cfg"].demo_steps == 8
    # a bad value is one config line naming the flag
    res = CliRunner().invoke(demo, ["--out", "o", "--demo-steps", "0"])
    assert isinstance(res.exception, ConfigError) and str(res.exception).startswith("--demo-steps:")
    res = CliRunner().invoke(demo, ["--out", "o", "--demo-dims", "1,x"])
    assert isinstance(res.exception, ConfigError) and "--demo-dims" in str(res.exception)


def test_a_field_added_to_a_config_needs_no_second_edit():
    class Grown(DemoConfig):
        demo_added: float = Field(default=0.5, gt=0, description="Added later.")

    seen: dict = {}
    demo = _demo_app(Grown, seen)
    helptext = CliRunner().invoke(demo, ["--help"], terminal_width=200).stdout
    assert "--demo-added" in helptext and "Added later." in helptext and "Default: 0.5" in helptext
    assert CliRunner().invoke(demo, ["--out", "o", "--demo-added", "2.5"]).exit_code == 0
    assert seen["cfg"].demo_added == 2.5


def test_a_field_without_a_command_line_form_fails_at_import():
    class Odd(C.StageConfig):
        demo_odd: set[int] = Field(default_factory=set)

    with pytest.raises(TypeError, match="demo_odd"):
        config_options(Odd)


def test_flags_and_exclusions_must_name_fields():
    with pytest.raises(TypeError, match="demo_typo"):
        config_options(DemoConfig, exclude={"demo_typo": "no such field"})
    with pytest.raises(TypeError, match="demo_typo"):
        config_options(DemoConfig, flags={"demo_typo": "--x"})


def test_verb_options_may_not_shadow_config_flags():
    with pytest.raises(TypeError, match="shadow"):

        @config_options(DemoConfig)
        def run(demo_steps: Annotated[int, typer.Option("--demo-steps")] = 1, *, cfg: Any) -> None: ...


def test_train_flags_reach_the_config(monkeypatch, tmp_path):
    import hsr_curate.train.two_stage as two_stage

    seen = {}

    def fake(target, retrieved, cfg, out, **kw):
        seen["cfg"] = cfg
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(two_stage, "train", fake)
    args = ["train", "--target", "T", "--out", str(tmp_path / "run"), "--obs", "lowdim", "--lr", "0.01"]
    invoke(*args, "--no-augment", "--lerobot-overrides", "{n_heads: 4}", "--threads", "3")
    cfg = seen["cfg"]
    assert (cfg.lr, cfg.augment, cfg.lerobot_overrides, cfg.threads) == (0.01, False, {"n_heads": 4}, 3)
    assert cfg.batch_size == C.LOWDIM_TRAIN_DEFAULTS["batch_size"]  # an unset flag keeps obs's default
    assert typing.get_type_hints(train.train)["json_"] is not None


def test_bench_help_names_every_preset():
    from hsr_curate.cli import app
    from hsr_curate.config import BENCH_PRESETS

    helptext = CliRunner().invoke(app, ["bench", "--help"], terminal_width=400).stdout
    assert all(f"'{name}'" in helptext for name in BENCH_PRESETS), helptext


def test_a_flag_may_have_aliases_and_encode_takes_retrieves_vae_spellings():
    """encode keeps its public ``--epochs`` and also takes retrieve's ``--vae-epochs``: the same field
    of the same config, so a user who reads one verb's help can type it on the other."""
    import typer.main

    from hsr_curate.cli import app

    seen: dict = {}
    demo = typer.Typer()

    @demo.command()
    @config_options(DemoConfig, flags={"demo_steps": ("--steps", "--demo-steps")})
    def run(
        out: Annotated[Path, typer.Option("--out")],
        config: Annotated[Path | None, typer.Option("--config")] = None,
        *,
        cfg: C.StageConfig,
    ) -> None:
        seen["cfg"] = cfg

    for flag in ("--steps", "--demo-steps"):
        res = CliRunner().invoke(demo, ["--out", "o", flag, "9"])
        assert res.exit_code == 0, res.output
        assert seen.pop("cfg").demo_steps == 9
    bad = CliRunner().invoke(demo, ["--out", "o", "--demo-steps", "0"])
    assert str(bad.exception) == "--steps: must be at least 1 (got 0)"  # the verb's own spelling
    encode = typer.main.get_command(app).commands["encode"]
    opts = {o for p in encode.params for o in p.opts}
    assert {"--epochs", "--vae-epochs", "--latent", "--vae-latent"} <= opts


@pytest.mark.parametrize("cls", [C.TrainConfig, C.ScoreConfig])
def test_help_prints_each_lowdim_default_from_the_one_table(cls):
    """The lowdim defaults live in one table (``obs_defaults``); each flag's help prints its
    default there beside the field's, instead of prose that restated it (``--layers`` printed
    ``Default: 2``, which never applies: lowdim, the only kind it affects, uses 3)."""
    from hsr_curate.verbs._config_options import _fmt, config_flags

    table = cls.obs_defaults["lowdim"]
    helps = {f.key: f.help for f in config_flags(cls)}
    assert table and set(table) <= set(helps)
    for key, value in table.items():
        assert f"(lowdim: {_fmt(value)})." in helps[key], (key, helps[key])
    assert cls(obs="lowdim").model_dump(include=set(table)) == table  # and that table is what applies
