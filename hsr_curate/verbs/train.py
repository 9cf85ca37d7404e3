"""``hsr-curate train``: train a policy on the target plus retrieved data (HSR §IV-C).

``two-stage`` pretrains on D_lang (``--pretrain-on rerank``: D_rerank), then finetunes on
D_target ∪ D_rerank (``--finetune-on target``: D_target only; ``target+lang``: D_target ∪ D_lang).
The paper's real-robot recipe is ``--pretrain-on rerank --finetune-on target``. ``cotrain`` trains
once on D_target ∪ D_retrieved; ``bc`` on D_target alone. All modes run ``pretrain + finetune``
steps in total. Re-running an interrupted command resumes from ``<out>.partial/checkpoints/last``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import TrainConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import config_options
from hsr_curate.verbs._options import JsonOpt


@config_options(TrainConfig)
def train(
    target: Annotated[str, typer.Option("--target", help="Target demos (LeRobot dataset root or repo id).")],
    out_dir: Annotated[
        Path, typer.Option("--out", help="Run dir to write (policy.json, model.safetensors, ...).")
    ],
    retrieved: Annotated[
        Path | None,
        typer.Option("--retrieved", help="Retrieval output dir (d_lang/, d_rerank/); optional for bc."),
    ] = None,
    config: Annotated[Path | None, typer.Option(help="run.yaml with a 'train' section.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing run dir / unfinished run.")] = False,
    json_: JsonOpt = False,
    *,
    cfg: TrainConfig,
) -> None:
    """Train the bundled policy (or a lerobot one) and write a checkpoint the sim can evaluate."""
    from hsr_curate.train.two_stage import train as run_train

    result = run_train(target, retrieved, cfg, out_dir, overwrite=overwrite, show_progress=not json_)
    if json_:
        print_json(result)
        return
    for st in result.stages:
        parts = ", ".join(
            f"{n} (weight {v['weight']:g}, {v['frames']} frames)" for n, v in st["datasets"].items()
        )
        out.print(f"{st['name']}: {st['steps']} steps on {parts}")
    resumed = f", resumed from step {result.resumed_from}" if result.resumed_from else ""
    loss = f"{result.final_loss:.4f}" if result.final_loss is not None else "n/a"
    out.print(
        f"trained {result.policy} ({result.mode}) for {result.total_steps} steps{resumed}: loss {loss}, "
        f"{result.samples_per_s:,.0f} samples/s, {result.seconds:.0f} s"
    )
    out.print(f"wrote {result.out}")


def register(app: typer.Typer) -> None:
    app.command("train")(train)
