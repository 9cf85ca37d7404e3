"""Speed of the embedded benchmark: CPU ms per control step (physics vs rendering) and end-to-end
generation frames/s (rollout + both 64x64 cameras + LeRobot writing), with an estimate of the full
prior (every task x 20 episodes).

    MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE python benchmarks/sim_speed.py [--episodes 2] [--workers 1]

Numbers depend on machine load; run it on an idle machine before quoting them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")


def step_costs(image_size: int, steps_per_task: int = 60) -> dict[str, float]:
    """Mean CPU ms per 20 Hz step: physics (expert + mujoco) and rendering one camera frame."""
    from hsr_curate.sim.env import TabletopEnv
    from hsr_curate.sim.experts import ScriptedExpert
    from hsr_curate.sim.tasks import get_suite

    tasks = {t.scene: t for t in get_suite("prior")}  # one task per scene
    phys = rend = 0.0
    n = 0
    for task in tasks.values():
        env = TabletopEnv(task.scene, image_size=image_size)
        env.reset(task, 0)
        expert = ScriptedExpert(env, task, 0)
        for _ in range(steps_per_task):
            t0 = time.process_time()
            env.step(expert.act(), images=False)
            t1 = time.process_time()
            env.render("image")
            env.render("wrist_image")
            t2 = time.process_time()
            phys += t1 - t0
            rend += (t2 - t1) / 2
            n += 1
        env.close()
    return {"physics_ms": 1000 * phys / n, "render_ms_per_camera": 1000 * rend / n}


def _cpu() -> float:
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2, help="episodes per prior task to generate")
    ap.add_argument("--tasks", type=int, default=8, help="prior tasks to generate (spread over scenes)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--image-size", type=int, default=64)
    args = ap.parse_args()

    from hsr_curate.sim.generate import generate
    from hsr_curate.sim.tasks import get_suite

    c = step_costs(args.image_size)
    size = f"{args.image_size}x{args.image_size}"
    print(f"physics + expert : {c['physics_ms']:.2f} ms/step (CPU)")
    print(f"render           : {c['render_ms_per_camera']:.2f} ms/camera frame at {size} (CPU)")
    prior = get_suite("prior")
    pick = [prior[i].name for i in range(0, len(prior), max(1, len(prior) // args.tasks))][: args.tasks]
    cpu0 = _cpu()
    with tempfile.TemporaryDirectory() as d:
        r = generate(
            "prior",
            Path(d) / "ds",
            args.episodes,
            image_size=args.image_size,
            workers=args.workers,
            tasks=pick,
            progress=False,
        )
    cpu_ms = 1000 * (_cpu() - cpu0) / r.n_frames
    per_frame = r.seconds / r.n_frames
    mean_len = r.n_frames / r.n_episodes
    full = len(prior) * 20 * mean_len * per_frame
    print(
        f"generate         : {r.n_episodes} episodes, {r.n_frames} frames in {r.seconds:.1f} s "
        f"= {r.frames_per_s:.0f} frames/s (workers={args.workers}, both cameras, LeRobot image dtype)"
    )
    print(
        f"generate CPU     : {cpu_ms:.1f} ms/frame, parent + workers (LeRobot writing ~"
        f"{cpu_ms - c['physics_ms'] - 2 * c['render_ms_per_camera']:.1f} ms/frame)"
    )
    cpu_min = len(prior) * 20 * mean_len * cpu_ms / 1000 / 60
    print(f"estimate (CPU)   : full prior ~{cpu_min:.1f} CPU-min, ~{cpu_min / 2:.1f} min on 2 idle cores")
    print(
        f"estimate (wall)  : full prior ({len(prior)} tasks x 20 episodes, ~{mean_len:.0f} frames each) "
        f"~ {full / 60:.1f} min at this rate"
    )


if __name__ == "__main__":
    main()
