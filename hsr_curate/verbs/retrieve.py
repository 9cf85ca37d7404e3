"""``hsr-curate retrieve``: HSR hybrid retrieval or a baseline, prior + target (+ plan) → OUT_DIR."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import RetrieveConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import ENGINE_FLAGS, config_flags, config_options
from hsr_curate.verbs._options import InstructionKeysOpt, JsonOpt, MappingOpt, SuccessKeyOpt


@config_options(RetrieveConfig, flags={"vision.camera": "--camera", **ENGINE_FLAGS})
def retrieve(
    prior: Annotated[str, typer.Option("--prior", help="Prior dataset: local root or Hub repo id.")],
    target: Annotated[str, typer.Option("--target", help="Target demos (LeRobot dataset).")],
    out_dir: Annotated[Path, typer.Option("--out", help="Output directory (written atomically).")],
    plan: Annotated[
        Path | None, typer.Option("--plan", help="PLAN.json (or a directory of <task-slug>/PLAN.json).")
    ] = None,
    target_task: Annotated[
        str | None, typer.Option("--target-task", help="Use the target episodes with this instruction.")
    ] = None,
    all_tasks: Annotated[
        bool, typer.Option("--all-tasks", help="One OUT/<task-slug>/ per target task.")
    ] = False,
    skills: Annotated[
        Path | None, typer.Option("--skills", help="Skills dir (default: the plan's skills_dir).")
    ] = None,
    mapping: MappingOpt = None,
    instruction_keys: InstructionKeysOpt = None,
    success_key: SuccessKeyOpt = None,
    revision: Annotated[str | None, typer.Option("--revision", help="Hub revision of the prior.")] = None,
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'retrieve').")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it exists.")] = False,
    report: Annotated[bool, typer.Option("--report", help="Also write the retrieved-data report.")] = False,
    json_: JsonOpt = False,
    *,
    cfg: RetrieveConfig,
) -> None:
    """Retrieve the slice of PRIOR that helps TARGET: d_lang/, d_rerank/, manifest.parquet, retrieval.json."""
    from hsr_curate.data.mapping import split_keys
    from hsr_curate.retrieve.outputs import pool_line
    from hsr_curate.retrieve.pipeline import retrieve as run

    res = run(
        prior,
        target,
        out_dir,
        cfg=cfg,
        plan=plan,
        target_task=target_task,
        all_tasks=all_tasks,
        mapping=mapping,
        overwrite=overwrite,
        prior_revision=revision,
        skills=skills,
        instruction_keys=split_keys(instruction_keys),
        success_key=success_key,
    )
    if report:
        from hsr_curate.report import Inputs, build_report

        built = build_report([out_dir], out_dir / "report", Inputs(skills=skills, mapping=mapping))
        res = dataclasses.replace(res, report=built)
    if json_:
        print_json(res)
        return
    for t in res.tasks:
        stages = ", ".join(
            f"{s['dir']}: {s['frames']} frames / {s['episodes']} episodes "
            f"({100 * s['prior_fraction']:.1f}% of prior)"
            for s in t["stages"].values()
        )
        out.print(f"[bold]{t['method']}[/bold] '{t['target']['task']}' → {t['dir']}  {stages}")
        out.print(f"  {pool_line(t['candidates'])}")
    if report:
        out.print(f"report: {res.report['html']}")


#: encode trains and applies the behaviour VAE: its flags are RetrieveConfig's VAE, seed and engine
#: fields; ``--epochs`` / ``--latent`` are encode's public spellings of ``vae_epochs`` / ``vae_latent``,
#: and retrieve's ``--vae-epochs`` / ``--vae-latent`` work too (the same setting of the same config)
_ENCODE_FLAGS = {
    "vae_epochs": ("--epochs", "--vae-epochs"),
    "vae_latent": ("--latent", "--vae-latent"),
    **ENGINE_FLAGS,
}
_ENCODE_EXCLUDED = {
    f.key: "a retrieval setting (retrieve's flag); encode only trains and applies the behaviour VAE"
    for f in config_flags(RetrieveConfig)
    if not (f.key == "seed" or f.key.startswith(("vae_", "engine.")))
}


@config_options(RetrieveConfig, flags=_ENCODE_FLAGS, exclude=_ENCODE_EXCLUDED)
def encode(
    prior: Annotated[str, typer.Argument(help="Prior dataset: local root or Hub repo id.")],
    cfg: RetrieveConfig,
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'retrieve').")] = None,
    mapping: MappingOpt = None,
    retrain: Annotated[bool, typer.Option("--retrain", help="Ignore a cached encoder.")] = False,
    json_: JsonOpt = False,
) -> None:
    """Train (or find in the cache) the behaviour VAE; with --features, encode the whole prior.

    The encoding runs shard by shard on the chosen engine; finished shards are kept, so a re-run
    after a failure resumes. Pass the same --features to retrieve to reuse the latents.
    """
    from hsr_curate.data import open_dataset
    from hsr_curate.latent.behavior import VAEParams
    from hsr_curate.retrieve.behavior import encoder_dir, get_encoder

    src = open_dataset(prior, mapping=mapping)
    params = VAEParams.from_config(cfg)
    d = encoder_dir(src, params)
    cached = (d / "encoder.json").is_file() and not retrain
    enc = get_encoder(src, params, retrain=retrain)
    res = {
        "encoder": str(d),
        "cached": cached,
        "frames": src.num_frames,
        "params": vars(params),
        "final_loss": enc.history_[-1] if enc.history_ else None,
    }
    features = cfg.engine.features
    if features is not None:
        from hsr_curate.scale.encode import encode_prior

        res["features"] = encode_prior(src, enc, cfg.engine)
    if json_:
        print_json(res)
        return
    out.print(f"behaviour encoder {'(cached) ' if cached else ''}at {d}; final loss {res['final_loss']}")
    if features is not None:
        f = res["features"]
        out.print(
            f"latents of {f['frames']} frames in {f['shards']} shards at {f['dir']} "
            f"({f['computed']} computed, {f['reused']} reused; {f['engine']} engine, "
            f"{f['frames_per_s']:.0f} frames/s)"
        )


def register(app: typer.Typer) -> None:
    app.command("retrieve")(retrieve)
    app.command("encode")(encode)
