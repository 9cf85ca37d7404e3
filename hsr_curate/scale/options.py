"""The ``--engine`` flags every scalable verb shares (cluster, retrieve, encode), defined once."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

EngineOpt = Annotated[
    str | None,
    typer.Option("--engine", help="local (default) or ray: where shard jobs run; results are identical."),
]
WorkersOpt = Annotated[
    int | None, typer.Option("--workers", help="ray: concurrent tasks (default: all CPUs).")
]
RayAddressOpt = Annotated[
    str | None, typer.Option("--ray-address", help="ray: existing cluster ('auto', 'ray://host:10001').")
]
ShardFramesOpt = Annotated[
    int | None, typer.Option("--shard-frames", help="Frames per shard (default 65536).")
]
RemoteBaseOpt = Annotated[
    str | None,
    typer.Option(
        "--remote-base", help="Workers read data files under this URL (hf://datasets/o/n@rev, s3://...)."
    ),
]


def engine_overrides(
    engine: str | None,
    workers: int | None,
    address: str | None,
    shard_frames: int | None,
    remote_base: str | None = None,
    features: Path | None = None,
) -> dict[str, Any]:
    """Dotted overrides for :func:`hsr_curate.config.resolve` (``engine.name`` etc.)."""
    return {
        "engine.name": engine,
        "engine.workers": workers,
        "engine.address": address,
        "engine.shard_frames": shard_frames,
        "engine.remote_base": remote_base,
        "engine.features": features,
    }
