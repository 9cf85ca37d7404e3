"""``hsr-curate bench``: the paper's experiment on the embedded benchmark, end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import BenchConfig
from hsr_curate.verbs._config_options import config_options


def _preset(kwargs: dict) -> dict | None:
    """The ``--preset`` layer (below --config and flags)."""
    from hsr_curate.config import BENCH_PRESETS
    from hsr_curate.errors import ConfigError

    name = kwargs.get("preset")
    if name is None:
        return None
    if name not in BENCH_PRESETS:
        raise ConfigError(f"--preset: unknown '{name}' (expected one of {', '.join(BENCH_PRESETS)})")
    return dict(BENCH_PRESETS[name])


@config_options(BenchConfig, flags={"prior_episodes_per_task": "--prior-episodes"}, preset=_preset)
def bench(
    out: Annotated[Path, typer.Option("--out", help="Bench directory (stages are cached inside it).")],
    preset: Annotated[
        str | None,
        typer.Option(
            help="Sizes: 'paper-cpu' (the full protocol on object state, ~2 h on 2 cores), 'demo' (make "
            "demo's slice of it), 'tiny' (one target, a minute), 'full' (the image policy, the GPU path)."
        ),
    ] = None,
    compare: Annotated[
        Path | None,
        typer.Option(
            help="A results.csv on record (e.g. docs/results/paper-cpu/results.csv) to compare cells with."
        ),
    ] = None,
    config: Annotated[Path | None, typer.Option("--config", help="YAML config (section 'bench').")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run",
            help="Say which steps are cached and which would run, with a time estimate from earlier runs "
            "in --out; compute and write nothing.",
        ),
    ] = False,
    *,
    cfg: BenchConfig,
) -> None:
    """Generate → cluster → score → plan → retrieve → train → eval for every method and target.

    Writes results.csv (method, task, seed, success_rate, progress, retrieved_frames, ...), results.md
    (Table I, budgets, the paired difference HSR − best baseline with a bootstrap CI), results.png,
    timings.json (this run's seconds per stage) and timings-history.jsonl (a line per run: its times,
    and how many steps of each stage it computed or found cached).
    --dry-run reads --out and says what a run would compute, without computing or writing anything.
    Precedence: defaults < --preset < --config < flags.
    """
    from rich.markdown import Markdown

    from hsr_curate.bench.report import compare_with_record, read_record, timings_table
    from hsr_curate.bench.runner import HISTORY, run_steps
    from hsr_curate.console import out as console
    from hsr_curate.console import print_json

    record = read_record(compare) if compare is not None else None  # before hours of steps
    if dry_run:
        _print_preview(cfg, out, json_)
        return
    b = run_steps(cfg, out)
    df, timings = b.results, b.timings_record
    comparison = compare_with_record(df, compare, record) if compare is not None else None
    if json_:
        print_json({"out": str(out), "results": df.to_dict(orient="records"), "timings": timings["seconds"],
                    "steps": {"ran": timings["ran"], "cached": timings["cached"]},
                    "comparison": comparison})  # fmt: skip
        return
    console.print(Markdown((out / "results.md").read_text()))
    console.print(timings_table(timings))
    console.print(f"every run's times: {out / HISTORY}")
    if comparison is not None:
        console.print(Markdown(comparison["markdown"]))
    console.print(f"results: {out / 'results.md'}, {out / 'results.csv'}, {out / 'results.png'}")


def _print_preview(cfg: BenchConfig, out: Path, json_: bool) -> None:
    from hsr_curate.bench.report import preview_lines, preview_table
    from hsr_curate.bench.runner import HISTORY, preview_steps
    from hsr_curate.console import out as console
    from hsr_curate.console import print_json

    preview = preview_steps(cfg, out)
    if json_:
        print_json({"out": str(out), "dry_run": True, **preview})
        return
    console.print(preview_table(preview))
    for line in preview_lines(preview, out / HISTORY):
        console.print(line)


def register(app: typer.Typer) -> None:
    app.command("bench")(bench)
