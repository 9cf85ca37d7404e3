"""Cluster speed: embedding + K-means time vs number of distinct instructions.

Synthetic instructions (verbs x objects x places x modifiers), each size embedded into a fresh cache
so nothing is reused; prints the time of the embedding alone next to the whole ``cluster``
featurise + K-means, for both feature kinds. Above ``--max-embed`` distinct instructions the
embedding is not run (100k takes ~25 min on a busy 2-core machine): its time is estimated from the
measured rate and marked ``est.``, and the rest of the stage (parsing, grouping, K-means,
assignment) is timed for real on deterministic stand-in vectors. Run:

    OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/cluster_speed.py \
        [--sizes 1000 10000 100000] [--max-embed 10000]
"""

from __future__ import annotations

import argparse
import os
import random
import tempfile
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

VERBS = [
    "put {o} {r} {p}",
    "pick up {o} and place it {r} {p}",
    "move {o} {r} {p}",
    "push {o} to the {d}",
    "open {a}",
    "close {a}",
    "turn on {s}",
    "turn off {s}",
    "slide {o} toward the {d} of {p}",
]
COLORS = ["black", "white", "red", "yellow", "green", "blue", "orange", "small", "large", "striped", "wooden"]
OBJECTS = [
    "bowl",
    "mug",
    "plate",
    "cup",
    "can",
    "box",
    "bottle",
    "book",
    "pot",
    "pan",
    "sponge",
    "block",
    "ball",
    "apple",
    "banana",
    "spoon",
    "fork",
    "knife",
    "towel",
    "jar",
    "lid",
    "basket",
    "tray",
    "cube",
]
PLACES = [
    "the plate",
    "the basket",
    "the tray",
    "the top drawer",
    "the shelf",
    "the stove",
    "the sink",
    "the microwave",
    "the left plate",
    "the cabinet",
    "the table",
    "the box",
    "the rack",
]
ARTIC = ["the top drawer", "the bottom drawer", "the microwave", "the cabinet door", "the oven", "the fridge"]
SWITCH = ["the stove", "the lamp", "the faucet", "the burner", "the toaster"]
RELS = ["on", "in", "into", "onto", "next to", "behind", "in front of", "on top of"]
DIRS = ["left", "right", "front", "back"]


def synthetic_instructions(n: int, seed: int = 0) -> list[str]:
    rng = random.Random(seed)
    out: set[str] = set()
    while len(out) < n:
        t = rng.choice(VERBS)
        obj = f"the {rng.choice(COLORS)} {rng.choice(COLORS)} {rng.choice(OBJECTS)}"
        s = t.format(
            o=obj,
            r=rng.choice(RELS),
            p=rng.choice(PLACES),
            d=rng.choice(DIRS),
            a=rng.choice(ARTIC),
            s=rng.choice(SWITCH),
        )
        if rng.random() < 0.3:
            s += f" near the {rng.choice(COLORS)} {rng.choice(OBJECTS)} number {rng.randrange(10_000)}"
        out.add(s)
    return sorted(out)


class StandInEmbedder:
    """Deterministic unit vectors with the structure of instruction embeddings: texts sharing their
    first words share a base direction, plus per-text noise. Times everything but the transformer
    (pure random vectors would make K-means run to max_iter, which real embeddings do not)."""

    name = "stand-in"

    def __init__(self, dim: int = 384, noise: float = 0.5):
        self.dim, self.noise = dim, noise

    def embed(self, texts: list[str], show_progress: bool = False):
        import zlib

        import numpy as np

        out = np.empty((len(texts), self.dim), dtype=np.float32)
        for i, t in enumerate(texts):
            head = " ".join(t.split()[:2])
            base = np.random.default_rng(zlib.crc32(head.encode())).standard_normal(self.dim)
            out[i] = base + self.noise * np.random.default_rng(zlib.crc32(t.encode())).standard_normal(
                self.dim
            )
        return out / np.linalg.norm(out, axis=1, keepdims=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-embed", type=int, default=10_000)
    args = ap.parse_args()

    import faiss
    import torch

    from hsr_curate.skills.cluster import cluster_instructions
    from hsr_curate.skills.features import FeatureSpec
    from hsr_curate.skills.parse import action_text
    from hsr_curate.text import TextEmbedder

    torch.set_num_threads(args.threads)
    faiss.omp_set_num_threads(args.threads)
    print(
        f"{'distinct':>9} {'embed only':>11} {'plain total':>12} {'skill total':>12} {'(parse)':>8} "
        f"{'(action texts)':>14}"
    )
    rate = None  # instructions per second of the real embedder, from the last real run
    for n in args.sizes:
        texts = synthetic_instructions(n)
        action_text.cache_clear()
        t0 = time.perf_counter()
        n_act = len({action_text(t) for t in texts})
        t_parse = time.perf_counter() - t0
        action_text.cache_clear()
        if n <= args.max_embed or rate is None:
            with tempfile.TemporaryDirectory() as d:
                emb = TextEmbedder(cache_dir=os.path.join(d, "a"))
                emb.model.encode(["warm up the model", "outside the timings"])  # load + first-call costs
                t0 = time.perf_counter()
                emb.embed(texts)
                t_embed = time.perf_counter() - t0
                rate = n / t_embed
                times = []
                for kind, sub in (("plain", "b"), ("skill", "c")):
                    e = TextEmbedder(cache_dir=os.path.join(d, sub))
                    e._model = emb.model
                    action_text.cache_clear()
                    t0 = time.perf_counter()
                    cluster_instructions(texts, e, FeatureSpec(kind=kind), k=args.k, restarts=3)
                    times.append(time.perf_counter() - t0)
            print(
                f"{n:>9} {t_embed:>10.1f}s {times[0]:>11.1f}s {times[1]:>11.1f}s {t_parse:>7.1f}s {n_act:>14}"
            )
        else:
            stand_in = StandInEmbedder()
            t_embed = n / rate
            n_skill = n + n_act  # the skill features embed every instruction and every action text
            times = []
            for kind, n_embedded in (("plain", n), ("skill", n_skill)):
                action_text.cache_clear()
                t0 = time.perf_counter()
                cluster_instructions(texts, stand_in, FeatureSpec(kind=kind), k=args.k, restarts=3)
                times.append(time.perf_counter() - t0 + n_embedded / rate)
            print(
                f"{n:>9} {t_embed:>6.0f}s est {times[0]:>7.0f}s est {times[1]:>7.0f}s est "
                f"{t_parse:>7.1f}s {n_act:>14}"
            )


if __name__ == "__main__":
    main()
