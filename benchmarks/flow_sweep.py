"""Why Flow Retrieval sits at chance on the embedded benchmark: a sweep of its flow and its budget.

FR scores a prior frame by its distance to the nearest target frame in a flow embedding and keeps
the top δ share of the prior. This script applies that rule to the *raw* pooled flow (no VAE, so
the encoder is ruled out) on the baseline_quality data, for several OpenCV flow settings and δ, and
prints the skill precision per setting (ground truth: ``meta/hsr_sim.json``; All's precision is the
chance level) and the share of the retrieved frames that are among the prior's 10% stillest. A last
row scores the rule with only the target's moving frames as queries — not FR, a diagnostic. Run
after ``benchmarks/baseline_quality.py`` (it reuses that data):

    OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/flow_sweep.py [--data DIR]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def grey_frames(src):
    import cv2

    from hsr_curate.scale.cameras import camera_spec, read_frames
    from hsr_curate.scale.shards import plan_shards, source_urls

    eps, frames = [], []
    for shard in plan_shards(source_urls(src)):
        _, ep, _, f = read_frames(camera_spec(src), shard, 64)
        eps.append(ep)
        frames += [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in f]
    return np.concatenate(eps), frames


def pooled_flow(ep, grey, flow, horizon=8, grid=16) -> np.ndarray:
    import cv2

    from hsr_curate.latent.vision import future_rows

    rows = np.arange(len(ep))
    out = np.zeros((len(ep), 2 * grid * grid), np.float32)
    for i, j in zip(rows, future_rows(ep, rows, horizon), strict=True):
        if i != j:
            f = flow(grey[i], grey[j])
            out[i] = (
                (cv2.resize(f, (grid, grid), interpolation=cv2.INTER_AREA) / 64).transpose(2, 0, 1).ravel()
            )
    return out


def flows() -> dict:
    import cv2

    def dis(preset, finest=None, refine=None):
        d = cv2.DISOpticalFlow_create(preset)
        if finest is not None:
            d.setFinestScale(finest)
        if refine is not None:
            d.setVariationalRefinementIterations(refine)
        return lambda a, b: d.calc(a, b, None)

    uf = cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST
    return {
        "DIS ultrafast, finest 1/2 (default)": dis(uf, 1),
        "DIS ultrafast, full resolution": dis(uf, 0),
        "DIS ultrafast, full res + refinement": dis(uf, 0, 5),
        "DIS medium": dis(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM),
        "Farnebäck": lambda a, b: cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 2, 7, 2, 5, 1.1, 0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("runs/baseline_quality"))
    args = ap.parse_args()
    from hsr_curate.data import open_dataset
    from hsr_curate.latent.behavior import nearest_target_score
    from hsr_curate.report.ground_truth import load_ground_truth

    prior, target = open_dataset(args.data / "prior"), open_dataset(args.data / "targets")
    pe, pg = grey_frames(prior)
    te, tg = grey_frames(target)
    psk, tsk = load_ground_truth([prior.root]), load_ground_truth([target.root])  # ground truth
    ptask = prior.episodes.set_index("episode_index")["task"].loc[pe].to_numpy()
    ttask = target.episodes.set_index("episode_index")["task"].loc[te].to_numpy()
    tasks = sorted(set(ttask))
    hit = {t: np.array([bool(psk[p] & tsk[t]) for p in ptask]) for t in tasks}
    print(
        f"prior {prior.root}: {len(pe)} frames; chance (All) = {np.mean([hit[t].mean() for t in tasks]):.3f}"
    )
    print(
        f"{'flow':38} {'µs/frame':>8} "
        + " ".join(f"δ={d:<5}" for d in (0.01, 0.05, 0.1, 0.2))
        + "  still@10%"
    )
    for name, fn in flows().items():
        t0 = time.perf_counter()
        X, TX = pooled_flow(pe, pg, fn), pooled_flow(te, tg, fn)
        us = (time.perf_counter() - t0) / (len(pe) + len(te)) * 1e6
        still = np.abs(X).mean(1) <= np.quantile(np.abs(X).mean(1), 0.1)
        scores = {t: nearest_target_score(X, TX[ttask == t]) for t in tasks}
        cells, still_share = [], 0.0
        for d in (0.01, 0.05, 0.1, 0.2):
            k = max(1, int(d * len(X)))
            tops = {t: np.argsort(-scores[t], kind="stable")[:k] for t in tasks}
            cells.append(np.mean([hit[t][tops[t]].mean() for t in tasks]))
            if d == 0.1:
                still_share = float(np.mean([still[tops[t]].mean() for t in tasks]))
        print(
            f"{name:38} {us:8.0f} " + " ".join(f"{c:.3f}  " for c in cells) + f"  {still_share:.2f}",
            flush=True,
        )
        if name.endswith("(default)"):
            moving = np.abs(TX).mean(1) > np.quantile(np.abs(X).mean(1), 0.25)
            k = int(0.1 * len(X))
            p = np.mean(
                [
                    hit[t][
                        np.argsort(-nearest_target_score(X, TX[(ttask == t) & moving]), kind="stable")[:k]
                    ].mean()
                    for t in tasks
                ]
            )
            print(f"{'  (not FR) moving target frames only':38} {'':8} {'':7} {'':7} {p:.3f}")


if __name__ == "__main__":
    main()
