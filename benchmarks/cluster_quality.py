"""Do clusters follow skills? ARI of ``skill`` vs ``plain`` features against ground-truth labels.

Labelled sets: the embedded benchmark's prior suite (``hsr_curate.sim.tasks``; label = the task's
first skill family; also its single-skill tasks only) and a hand-labelled LIBERO-90 task list
(``tests/skills/data/libero90.json``, instructions this code never saw while it was written). K = the
number of labels and the paper's K = 10; mean ± std over seeds. Run:

    OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/cluster_quality.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[1]


def labelled_sets() -> dict[str, dict[str, str]]:
    from hsr_curate.sim.tasks import get_suite

    prior = get_suite("prior")
    sets = {
        "sim prior (first skill)": {t.instruction: t.skills[0] for t in prior},
        "sim prior (single-skill tasks)": {t.instruction: t.skills[0] for t in prior if len(t.skills) == 1},
    }
    rows = json.loads((ROOT / "tests/skills/data/libero90.json").read_text())["tasks"]
    sets["LIBERO-90 (hand labels)"] = {r["instruction"]: r["skill"] for r in rows}
    return sets


def main(seeds: int = 5) -> None:
    import torch
    from sklearn.metrics import adjusted_rand_score

    from hsr_curate.skills.cluster import cluster_instructions
    from hsr_curate.skills.features import FeatureSpec
    from hsr_curate.text import get_embedder

    torch.set_num_threads(1)
    emb = get_embedder()
    print(f"{'set':34} {'n':>4} {'labels':>6} {'K':>3} {'ARI plain':>12} {'ARI skill':>12}")
    for name, truth in labelled_sets().items():
        texts = list(truth)
        n_lab = len(set(truth.values()))
        for k in sorted({n_lab, 10}):
            res = {}
            for kind in ("plain", "skill"):
                a = []
                for seed in range(seeds):
                    c = cluster_instructions(texts, emb, FeatureSpec(kind=kind), k=k, seed=seed)
                    a.append(adjusted_rand_score([truth[t] for t in c.instructions], c.labels))
                res[kind] = f"{np.mean(a):.3f}±{np.std(a):.3f}"
            print(
                f"{name:34} {len(texts):>4} {n_lab:>6} {k:>3} {res['plain']:>12} {res['skill']:>12}",
                flush=True,
            )


if __name__ == "__main__":
    main()
