"""``cluster --plot``: a 2-D PCA map of instruction features coloured by skill (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hsr_curate.fsutil import atomic_file
from hsr_curate.skills.cluster import Clustering


def plot_skill_map(c: Clustering, names: list[str], out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.decomposition import PCA

    x = c.features
    xy = PCA(n_components=2, random_state=0).fit_transform(x) if len(x) > 2 else np.zeros((len(x), 2))
    fig, ax = plt.subplots(figsize=(9, 7), dpi=110)
    cmap = plt.get_cmap("tab20" if c.k > 10 else "tab10")
    for j in range(c.k):
        m = c.labels == j
        ax.scatter(xy[m, 0], xy[m, 1], s=28, color=cmap(j % cmap.N), label=f"{j}: {names[j][:48]}", alpha=0.8)
        if m.any():
            cx, cy = xy[m].mean(0)
            ax.annotate(str(j), (cx, cy), fontsize=11, weight="bold", ha="center", va="center")
    ax.set_title(f"{len(x)} instructions, {c.k} skills ({c.spec.kind} features, PCA)")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    fig.tight_layout()
    out = Path(out)
    with atomic_file(out) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    return out
