"""Flags several verbs share: how to read a prior's labels (info, cluster, score, retrieve) and
``--json`` (every verb that prints a result)."""

from __future__ import annotations

from typing import Annotated

import typer

MappingOpt = Annotated[
    str | None,
    typer.Option("--mapping", help="Feature mapping: libero, droid, droid_cartesian, or a YAML file."),
]
InstructionKeysOpt = Annotated[
    str | None,
    typer.Option(
        "--instruction-keys",
        help="Instruction variant keys, comma-separated (droid: the three language_instruction* "
        "columns, falling back to task).",
    ),
]
SuccessKeyOpt = Annotated[
    str | None,
    typer.Option("--success-key", help="Per-episode success flag (droid: is_episode_successful)."),
]
IncludeFailuresOpt = Annotated[
    bool, typer.Option("--include-failures", help="Keep episodes whose success flag is false.")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]
