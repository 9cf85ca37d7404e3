"""``hsr-curate info``: what a LeRobot dataset holds, without decoding a frame.

Besides the features it prints what the feature mapping resolves to (``--mapping droid``: each
canonical name's dataset keys, dtype and shape) and the labels the pipeline filters on: episodes
without an instruction, failed episodes, distinct instruction variants. A mapping that cannot be
read (a missing state/action key, a non-string instruction key) ends in one error line, exit 2.
"""

from __future__ import annotations

import time
from typing import Annotated

import typer

from hsr_curate.console import out, print_json
from hsr_curate.verbs._options import InstructionKeysOpt, JsonOpt, MappingOpt, SuccessKeyOpt


def info(
    dataset: Annotated[str, typer.Argument(help="Local dataset root or Hub repo id.")],
    revision: Annotated[str | None, typer.Option(help="Hub revision (branch, tag or commit).")] = None,
    mapping: MappingOpt = None,
    instruction_keys: InstructionKeysOpt = None,
    success_key: SuccessKeyOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Print episodes, frames, fps, features, tasks, the mapping and the episode labels."""
    from hsr_curate.data import open_dataset
    from hsr_curate.data.mapping import describe_mapping, split_keys
    from hsr_curate.errors import DataError

    t0 = time.perf_counter()
    src = open_dataset(
        dataset, revision=revision, mapping=mapping, instruction_keys=split_keys(instruction_keys),
        success_key=success_key,
    )  # fmt: skip
    d = src.describe()
    eps = src.episodes
    d["episode_length"] = {
        "min": int(eps["length"].min()),
        "mean": float(eps["length"].mean()),
        "max": int(eps["length"].max()),
    }
    d["task_list"] = src.tasks[:50]
    timing = {"open_s": time.perf_counter() - t0}  # includes importing lerobot
    t0 = time.perf_counter()
    d["mapping_check"] = describe_mapping(src)
    d["labels"], d["labels_error"] = None, None
    if d["mapping_check"]["ok"]:
        try:
            d["labels"] = src.labels.counts()
        except DataError as e:  # e.g. a Hub dataset whose data files are not downloaded
            d["labels_error"] = str(e)
    timing["labels_s"] = time.perf_counter() - t0
    d["timing_s"] = {k: round(v, 3) for k, v in timing.items()}
    if json_:
        print_json(d)
    else:
        _print(d, src)
    if not d["mapping_check"]["ok"]:
        raise DataError(d["mapping_check"]["problems"][0])


def _print(d: dict, src) -> None:
    from rich.table import Table

    out.print(f"[bold]{d['repo_id']}[/bold]  ({d['root']})")
    out.print(
        f"codebase {d['codebase_version']} · robot {d['robot_type']} · {d['fps']} fps · "
        f"{d['episodes']} episodes · {d['frames']} frames · {d['tasks']} tasks · "
        f"episode length {d['episode_length']['min']}–{d['episode_length']['max']} "
        f"(mean {d['episode_length']['mean']:.1f})"
    )
    t = Table("feature", "dtype", "shape", title="features")
    for k, ft in d["features"].items():
        t.add_row(k, str(ft["dtype"]), str(tuple(ft["shape"])))
    out.print(t)
    tasks = src.tasks
    out.print(f"tasks ({len(tasks)}): " + "; ".join(tasks[:8]) + (" …" if len(tasks) > 8 else ""))
    m = d["mapping_check"]
    t = Table(title=f"mapping '{m['name']}'")
    for col in ("canonical", "dataset key", "dtype", "shape", "status"):
        t.add_column(col, no_wrap=col == "dataset key")
    for r in m["rows"]:
        for i, k in enumerate(r["keys"] or [{"key": "—", "present": False}]):
            used = k["key"] in r["used"]
            status = "used" if used else ("absent" if not k["present"] else "not used")
            if not r["keys"]:
                status = "not mapped"
            if r["canonical"] in ("state", "action") and not k["present"]:
                status = "[red]MISSING[/red]"
            t.add_row(
                r["canonical"] if i == 0 else "", k["key"], str(k.get("dtype", "")),
                str(tuple(k["shape"])) if "shape" in k else "", status,
            )  # fmt: skip
        fallback = r["canonical"] == "instruction" and r["used"] == ["task"]
        if fallback and "task" not in [k["key"] for k in r["keys"]]:
            t.add_row("", "task", "task", "(1,)", "used (fallback)")
    out.print(t)
    for r in m["rows"]:
        if r["canonical"] in ("state", "action"):
            out.print(f"{r['canonical']}: {r['dims']} dims = " + " + ".join(r["used"]))
    lab = d["labels"]
    if d["labels_error"]:
        out.print(f"labels: not read ({d['labels_error']})", markup=False)
    if lab is not None:
        failed = (
            f"{lab['failed']} failed ({lab['success_key']} false)"
            if lab["success_key"]
            else "no success flag (every episode counts as successful)"
        )
        out.print(
            f"labels: {lab['distinct_instructions']} distinct instructions over "
            f"{', '.join(lab['instruction_keys'])}; {lab['without_instruction']} of {lab['episodes']} "
            f"episodes without an instruction; {failed}"
        )
    out.print("time: " + ", ".join(f"{k.removesuffix('_s')} {v:.2f} s" for k, v in d["timing_s"].items()))


def register(app: typer.Typer) -> None:
    app.command("info")(info)
