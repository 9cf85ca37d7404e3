"""Image encoders of the bundled policy side by side: BC on the same target demos, success on unseen layouts.

Generates ``--demos`` expert demos of one target (data seed 0, the layouts ``sim generate`` uses),
trains BC with each encoder for ``--steps`` at batch 64 per training seed, and evaluates each policy
on ``--episodes`` held-out layouts per eval seed (``sim eval`` layouts, never seen in training).
Prints one row per encoder with successes summed over training and eval seeds.

    MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE nice -n 10 python benchmarks/encoder_ablation.py \\
        [--demos 40] [--steps 3000] [--train-seeds 0] [--eval-seeds 0,1] [--episodes 50] [--out DIR]

About 8-15 min per encoder and training seed on 2 loaded cores (train 430-830 s, eval ~1 min / 50).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

VARIANTS = {
    "film": {"encoder": "film"},
    "spatial_softmax": {"encoder": "spatial_softmax"},
    "spatial_softmax+coord": {"encoder": "spatial_softmax", "coord_conv": True},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="stove_on_and_pot_on_stove")
    ap.add_argument("--demos", type=int, default=40)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--train-seeds", default="0")
    ap.add_argument("--eval-seeds", default="0,1")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/encoder_ablation"))
    a = ap.parse_args()
    import torch

    from hsr_curate.config import TrainConfig
    from hsr_curate.sim.eval import evaluate
    from hsr_curate.sim.generate import generate
    from hsr_curate.sim.policy import load_policy
    from hsr_curate.train.two_stage import train

    torch.set_num_threads(a.threads)
    data = a.out / "data" / f"{a.task}_{a.demos}"
    if not (data / "meta" / "info.json").is_file():
        generate("targets", data, a.demos, tasks=[a.task], progress=False)
    rows = []
    for name in a.variants.split(","):
        wins = total = 0
        for ts in (int(s) for s in a.train_seeds.split(",")):
            run = a.out / "runs" / f"{name}_seed{ts}"
            cfg = TrainConfig(mode="bc", pretrain_steps=0, finetune_steps=a.steps, seed=ts, **VARIANTS[name])
            if not (run / "policy.json").is_file():
                t0 = time.perf_counter()
                r = train(data, None, cfg, run, show_progress=False)
                secs = time.perf_counter() - t0
                print(f"{name} seed {ts}: trained {secs:.0f} s, {r.samples_per_s:.0f} samples/s")
            pol = load_policy(run)
            for es in (int(s) for s in a.eval_seeds.split(",")):
                res = evaluate(pol, "targets", tasks=[a.task], episodes=a.episodes, seeds=[es]).results[0]
                wins, total = wins + res.successes, total + res.episodes
                row = {"variant": name, "train_seed": ts, "eval_seed": es, "successes": res.successes,
                       "episodes": res.episodes, "progress": res.progress}  # fmt: skip
                print(json.dumps(row), flush=True)
        rows.append((name, wins, total))
    print(f"\nBC, {a.demos} demos of {a.task}, {a.steps} steps at batch 64, unseen layouts:")
    for name, wins, total in rows:
        print(f"  {name:<22} {wins}/{total} = {100 * wins / max(total, 1):.0f}% success")


if __name__ == "__main__":
    main()
