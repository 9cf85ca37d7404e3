"""``hsr-curate bench``: the paper's experiment on the embedded benchmark, end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def _csv(v: str | None, cast=str) -> list | None:
    return None if v is None else [cast(x.strip()) for x in v.split(",") if x.strip()]


def bench(
    out: Annotated[Path, typer.Option("--out", help="Bench directory (stages are cached inside it).")],
    preset: Annotated[str | None, typer.Option(help="Sizes: 'demo' (make demo, ~20 min) or 'full'.")] = None,
    suite: Annotated[str | None, typer.Option(help="Target suite.")] = None,
    tasks: Annotated[
        str | None, typer.Option(help="Comma-separated target task names (default: all).")
    ] = None,
    methods: Annotated[
        str | None, typer.Option(help="Comma-separated: bc,random,all,language,br,iwr,strap,hsr")
    ] = None,
    seeds: Annotated[
        str | None, typer.Option(help="Comma-separated training/eval seeds, e.g. 0,1,2.")
    ] = None,
    episodes: Annotated[int | None, typer.Option(help="Evaluation rollouts per task and seed.")] = None,
    prior: Annotated[
        Path | None, typer.Option(help="Use this prior dataset instead of generating one.")
    ] = None,
    prior_episodes: Annotated[int | None, typer.Option(help="Generated prior demos per task.")] = None,
    pretrain_steps: Annotated[int | None, typer.Option()] = None,
    finetune_steps: Annotated[int | None, typer.Option()] = None,
    score_steps: Annotated[int | None, typer.Option()] = None,
    max_targets: Annotated[int | None, typer.Option(help="Keep only the first N targets.")] = None,
    workers: Annotated[int | None, typer.Option(help="Processes for data generation.")] = None,
    planner: Annotated[str | None, typer.Option(help="rules | openai | local")] = None,
    encoder: Annotated[
        str | None, typer.Option(help="Bundled policy image encoder: film | spatial_softmax.")
    ] = None,
    ablations: Annotated[bool, typer.Option("--ablations", help="Also run the paper's ablations.")] = False,
    config: Annotated[Path | None, typer.Option("--config", help="YAML config (section 'bench').")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
) -> None:
    """Generate → cluster → score → plan → retrieve → train → eval for every method and target.

    Writes results.csv (method, task, seed, success_rate, ...), results.md (Table I) and results.png.
    """
    from rich.markdown import Markdown

    from hsr_curate.bench.runner import run_bench
    from hsr_curate.config import BENCH_PRESETS, BenchConfig, resolve
    from hsr_curate.console import out as console
    from hsr_curate.console import print_json
    from hsr_curate.errors import ConfigError

    base: dict = {}
    if preset is not None:
        if preset not in BENCH_PRESETS:
            raise ConfigError(f"--preset: unknown '{preset}' (expected one of {', '.join(BENCH_PRESETS)})")
        base = dict(BENCH_PRESETS[preset])
    flags = {
        "suite": suite, "tasks": _csv(tasks), "methods": _csv(methods), "seeds": _csv(seeds, int),
        "episodes": episodes, "prior": prior, "prior_episodes_per_task": prior_episodes,
        "pretrain_steps": pretrain_steps, "finetune_steps": finetune_steps, "score_steps": score_steps,
        "max_targets": max_targets, "workers": workers, "planner": planner, "ablations": ablations or None,
        "encoder": encoder,
    }  # fmt: skip
    cfg = resolve(BenchConfig, config, **{**base, **{k: v for k, v in flags.items() if v is not None}})
    df = run_bench(cfg, out)
    if json_:
        print_json({"out": str(out), "results": df.to_dict(orient="records")})
        return
    console.print(Markdown((out / "results.md").read_text()))
    console.print(f"results: {out / 'results.md'}, {out / 'results.csv'}, {out / 'results.png'}")


def register(app: typer.Typer) -> None:
    app.command("bench")(bench)
