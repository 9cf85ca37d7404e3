"""A picture of a task: evenly spaced third-person frames of one expert rollout, captioned.

For people: check what a task looks like, whether the expert does it, how scenes differ.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hsr_curate.config import SimShowConfig, config_default
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import atomic_file
from hsr_curate.sim.env import IMAGE_KEYS, TabletopEnv
from hsr_curate.sim.experts import ScriptedExpert
from hsr_curate.sim.generate import STEPS_PER_SUBTASK, episode_seed
from hsr_curate.sim.tasks import get_suite, get_task


def rollout_frames(
    suite: str,
    task: str,
    seed: int = config_default(SimShowConfig, "seed"),
    image_size: int = config_default(SimShowConfig, "image_size"),
    wrist: bool = False,
):
    """Every frame of one expert rollout: (frames uint8[T,H,W,3], subtask index[T], success)."""
    spec = get_task(suite, task)
    index = [t.name for t in get_suite(suite)].index(task)
    env = TabletopEnv(spec.scene, image_size=image_size)
    try:
        obs = env.reset(spec, episode_seed("show", seed, index, 0))
        expert = ScriptedExpert(env, spec, seed)
        key = IMAGE_KEYS[1] if wrist else IMAGE_KEYS[0]
        frames, subs, success = [obs[key]], [0], False
        for _ in range(STEPS_PER_SUBTASK * len(spec.subtasks)):
            obs, success = env.step(expert.act())
            frames.append(obs[key])
            subs.append(min(expert.subtask_index, len(spec.subtasks) - 1))
            if success:
                break
    finally:
        env.close()
    return np.stack(frames), np.asarray(subs), success


def show(
    suite: str,
    task: str,
    out: str | Path,
    n_frames: int = config_default(SimShowConfig, "frames"),
    seed: int = config_default(SimShowConfig, "seed"),
    image_size: int = config_default(SimShowConfig, "image_size"),
    overwrite: bool = False,
) -> dict:
    """Write a PNG strip of ``n_frames`` frames (first..last) with the instruction and subtasks."""
    from PIL import Image, ImageDraw

    from hsr_curate.sim.world import check_image_size

    check_image_size(image_size)
    out = Path(out)
    if out.exists() and not overwrite:
        raise HsrError(f"{out}: output exists (pass --overwrite to replace it)")
    if n_frames < 2:
        raise HsrError("--frames: need at least 2")
    spec = get_task(suite, task)
    frames, subs, success = rollout_frames(suite, task, seed, image_size)
    picks = np.linspace(0, len(frames) - 1, n_frames).round().astype(int)
    pad, caption = 4, 18
    w = n_frames * (image_size + pad) + pad
    h = image_size + 2 * caption + 2 * pad
    canvas = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    status = "success" if success else "FAILED"
    draw.text((pad, 2), f"{spec.instruction}  [{status}, {len(frames) - 1} steps]", fill=(0, 0, 0))
    for i, f in enumerate(picks):
        x = pad + i * (image_size + pad)
        canvas.paste(Image.fromarray(frames[f]), (x, caption + pad))
        label = f"t={f} s{subs[f]}: {spec.subtasks[subs[f]].skill}"
        draw.text((x, caption + image_size + pad + 2), label[: image_size // 6], fill=(60, 60, 60))
    with atomic_file(out, overwrite=True) as tmp:
        canvas.save(tmp, format="PNG")
    return {"out": str(out), "task": task, "steps": int(len(frames) - 1), "success": bool(success)}
