"""``hsr-curate sim``: the embedded MuJoCo benchmark — generate demos, evaluate policies, show tasks."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hsr_curate.config import GenerateConfig, SimEvalConfig, SimShowConfig, config_default
from hsr_curate.console import out, print_json
from hsr_curate.errors import HsrError
from hsr_curate.verbs._config_options import config_options
from hsr_curate.verbs._options import JsonOpt

if TYPE_CHECKING:
    from hsr_curate.sim.eval import EvalResult

sim_app = typer.Typer(
    help="The embedded MuJoCo tabletop benchmark (prior / targets suites).", no_args_is_help=True
)

Suite = Annotated[str, typer.Option("--suite", help="prior or targets.")]


@sim_app.command("generate")
@config_options(GenerateConfig)
def generate_cmd(
    out_dir: Annotated[Path, typer.Option("--out", help="Output dataset directory.")],
    cfg: GenerateConfig,
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'generate').")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output.")] = False,
    json_: JsonOpt = False,
) -> None:
    """Roll out the scripted experts and write a LeRobot v3 dataset (libero layout)."""
    from dataclasses import asdict

    from hsr_curate.sim.generate import generate

    r = generate(
        cfg.suite,
        out_dir,
        cfg.episodes_per_task,
        seed=cfg.seed,
        image_size=cfg.image_size,
        video=cfg.video,
        workers=cfg.workers,
        tasks=cfg.tasks,
        cameras=cfg.cameras,
        overwrite=overwrite,
        repo_id=cfg.repo_id,
        max_attempts=cfg.max_attempts,
    )
    if json_:
        print_json(asdict(r))
        return
    out.print(
        f"wrote {r.path}: {r.n_episodes} episodes ({r.n_tasks} tasks), {r.n_frames} frames, "
        f"{r.retries} expert retries, {r.seconds:.1f} s ({r.frames_per_s:.0f} frames/s)"
    )


@sim_app.command("eval")
@config_options(SimEvalConfig, flags={"tasks": "--task"})
def eval_cmd(
    policy: Annotated[str, typer.Option(help="Checkpoint dir with policy.json, or 'expert' / 'noop'.")],
    cfg: SimEvalConfig,
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'eval').")] = None,
    json_: JsonOpt = False,
) -> None:
    """Closed-loop success rate per task (mean ± std over seeds)."""
    from rich.table import Table

    from hsr_curate.console import progress
    from hsr_curate.sim.policy import NoopPolicy, load_policy

    suite, names, episodes, seed_list = cfg.suite, cfg.tasks, cfg.episodes, cfg.seeds
    if suite.startswith("libero_"):  # the real LIBERO scenes (hsr_curate.sim.libero, optional extra)
        from hsr_curate.sim.libero import evaluate_libero, libero_tasks

        if policy == "expert":
            raise HsrError("--policy: LIBERO ships no scripted expert; pass a checkpoint dir or 'noop'")
        pol = NoopPolicy() if policy == "noop" else load_policy(policy)
        n_tasks = len(libero_tasks(suite, names)[1])

        def run(tick: Callable[[], None]) -> EvalResult:
            return evaluate_libero(
                pol, suite, names, episodes, seed_list, cfg.image_size or 256, cfg.max_steps, tick
            )
    else:
        from hsr_curate.sim.eval import ExpertPolicy, evaluate
        from hsr_curate.sim.tasks import select_tasks

        pol = {"expert": ExpertPolicy, "noop": NoopPolicy()}.get(policy) or load_policy(policy)
        n_tasks = len(select_tasks(suite, names))
        size = cfg.image_size or config_default(GenerateConfig, "image_size")

        def run(tick: Callable[[], None]) -> EvalResult:
            return evaluate(
                pol, suite, names, episodes, seed_list, size, cfg.max_steps, tick, num_envs=cfg.num_envs
            )

    with progress() as p:
        bar = p.add_task(f"eval {suite}", total=n_tasks * episodes * len(seed_list), status="")
        res = run(lambda: p.advance(bar))
    if json_:
        print_json(res.to_dict() | {"policy": policy})
        return
    seeds = ",".join(map(str, seed_list))
    title = f"{policy} on {suite} ({episodes} episodes x seeds {seeds})"
    t = Table("task", "success", "± std", "subtasks done", title=title)
    for name, v in res.per_task().items():
        t.add_row(name, f"{100 * v['mean']:.1f}%", f"{100 * v['std']:.1f}", f"{100 * v['progress']:.0f}%")
    t.add_row("[bold]average[/bold]", f"[bold]{100 * res.mean:.1f}%[/bold]", f"{100 * res.std:.1f}", "")
    out.print(t)
    n = sum(r.episodes for r in res.results)
    out.print(f"{n} rollouts in {res.seconds:.1f} s: {res.rollouts_per_s:.1f} rollouts/s")


@sim_app.command("show")
@config_options(SimShowConfig)
def show_cmd(
    task: Annotated[str, typer.Option(help="Task name (see 'hsr-curate sim tasks').")],
    cfg: SimShowConfig,
    out_png: Annotated[Path, typer.Option("--out", help="Output PNG.")] = Path("task.png"),
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'show').")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output.")] = False,
    json_: JsonOpt = False,
) -> None:
    """Save a strip of frames from one expert rollout of TASK."""
    from hsr_curate.sim.show import show

    r = show(cfg.suite, task, out_png, cfg.frames, cfg.seed, cfg.image_size, overwrite)
    if json_:
        print_json(r)
        return
    out.print(f"wrote {r['out']} ({r['steps']} steps, {'success' if r['success'] else 'expert FAILED'})")


@sim_app.command("tasks")
def tasks_cmd(suite: Suite = "prior", json_: JsonOpt = False) -> None:
    """List a suite's tasks: name, scene, skills, instruction."""
    from rich.table import Table

    from hsr_curate.sim.tasks import get_suite

    specs = get_suite(suite)
    if json_:
        print_json([t.to_dict() for t in specs])
        return
    t = Table("name", "scene", "skills", "instruction", title=f"{suite}: {len(specs)} tasks")
    for s in specs:
        t.add_row(s.name, s.scene, ",".join(s.skills), s.instruction)
    out.print(t)


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
