"""Everything a published subset's card must say about where it came from, read from disk.

A subset (``OUT_DIR/d_rerank``) is a plain LeRobot dataset; its provenance lives one level up in
the retrieval output (``retrieval.json``, ``manifest.parquet``) and, for the plan's subtask → skill
mapping and confidences, in the ``PLAN.json`` that ``retrieval.json`` points to. This module only
reads: publishing must leave the retrieval output exactly as it found it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from hsr_curate.errors import DataError

#: subset directory name -> manifest ``stage`` (retrieval set) when retrieval.json names no ``dir``
#: (the retrieval contract in docs/ARCHITECTURE.md; a baseline's one set is in d_lang/ too)
STAGE_OF_DIR = {"d_lang": "lang", "d_rerank": "rerank"}
#: where a retrieval dir may already hold a retrieved-task histogram (first match wins)
HISTOGRAM_CANDIDATES = ("retrieved_tasks.png", "histogram.png", "report/*.png")


@dataclass
class PlanStep:
    """One subtask of the chosen plan and the prior skill it was grounded in."""

    instruction: str
    skill_index: int | None = None
    skill_name: str | None = None
    skill_similarity: float | None = None
    confidence: float | None = None
    frames: int | None = None  # retrieved frames attributed to this subtask in this stage


@dataclass
class Provenance:
    """Typed view of one subset plus its retrieval output."""

    subset: Path
    out_dir: Path
    stage: str
    info: dict  # the subset's meta/info.json
    retrieval: dict  # retrieval.json as written by `retrieve`
    manifest: pd.DataFrame | None  # rows of this stage only
    plan: list[PlanStep] = field(default_factory=list)
    plan_source: str | None = None  # PLAN.json path the mapping came from (None: not found)
    histogram_png: Path | None = None  # an existing PNG in the retrieval dir

    @property
    def method(self) -> str:
        return str(self.retrieval.get("method", "unknown"))

    @property
    def prior(self) -> dict:
        return dict(self.retrieval.get("prior") or {})

    @property
    def target(self) -> dict:
        return dict(self.retrieval.get("target") or {})

    @property
    def target_tasks(self) -> list[str]:
        t = self.target.get("task") or self.target.get("tasks") or []
        return [t] if isinstance(t, str) else [str(x) for x in t]

    @property
    def method_stats(self) -> dict:
        return dict(self.retrieval.get("method_stats") or {})

    @property
    def parameters(self) -> dict:
        return dict(self.retrieval.get("parameters") or {})

    @property
    def features(self) -> str | None:
        """What the method compared frames or episodes by (``method_stats.features``)."""
        f = (self.retrieval.get("method_stats") or {}).get("features")
        return str(f) if f else None

    @property
    def stage_summary(self) -> dict:
        return dict((self.retrieval.get("stages") or {}).get(self.stage) or {})

    def counts(self) -> dict:
        """Episodes, frames and share of the prior, from the manifest (falling back to the summary)."""
        st = self.stage_summary
        prior_frames = int(self.prior.get("frames") or 0)
        if self.manifest is not None and len(self.manifest):
            m = self.manifest
            frames = int((m["to_frame"] - m["from_frame"]).sum())
            episodes, segments = int(m["episode_index"].nunique()), len(m)
        else:
            frames, episodes, segments = (
                int(st.get("frames", 0)),
                int(st.get("episodes", 0)),
                st.get("segments"),
            )
        return {
            "segments": segments,
            "source_episodes": episodes,
            "frames": frames,
            "prior_frames": prior_frames,
            "prior_fraction": frames / prior_frames if prior_frames else None,
            "dataset_episodes": int(self.info.get("total_episodes", 0)),
            "dataset_frames": int(self.info.get("total_frames", 0)),
        }

    def histogram(self) -> list[dict]:
        """Retrieved frames per prior task, largest first: the manifest's ``task`` column or the summary."""
        if self.manifest is not None and "task" in self.manifest and len(self.manifest):
            m = self.manifest
            frames = (m["to_frame"] - m["from_frame"]).groupby(m["task"]).sum().sort_values(ascending=False)
            total = max(1, int(frames.sum()))
            return [{"task": str(t), "frames": int(f), "share": float(f) / total} for t, f in frames.items()]
        return list(self.stage_summary.get("histogram") or [])


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise DataError(f"{path}: not found") from e
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not valid JSON ({e.__class__.__name__})") from e
    if not isinstance(data, dict):
        raise DataError(f"{path}: top level must be an object")
    return data


def _stage(subset: Path, retrieval: dict) -> str:
    """The retrieval set (manifest ``stage``) a subset dir holds: retrieval.json's ``dir`` first."""
    for stage, st in (retrieval.get("stages") or {}).items():
        if isinstance(st, dict) and st.get("dir") == subset.name:
            return str(stage)
    if subset.name in STAGE_OF_DIR:
        return STAGE_OF_DIR[subset.name]
    final = retrieval.get("final_stage")
    if not final:
        raise DataError(
            f"{subset}: cannot tell which retrieval stage this subset is (retrieval.json: final_stage)"
        )
    return str(final)


def _read_manifest(out_dir: Path, stage: str) -> pd.DataFrame | None:
    path = out_dir / "manifest.parquet"
    if not path.is_file():
        return None
    try:
        from hsr_curate.data.manifest import read_manifest
    except ImportError:  # pragma: no cover - the manifest module is a colleague's
        df = pd.read_parquet(path)
    else:
        df = read_manifest(path)
    return df[df["stage"] == stage].reset_index(drop=True) if "stage" in df else df


def _plan_steps(out_dir: Path, retrieval: dict, stage: str) -> tuple[list[PlanStep], str | None]:
    """The chosen plan's subtasks with skill index/name/similarity/confidence where recorded."""
    plan = retrieval.get("plan") or {}
    subs: list = []
    source = None
    if isinstance(plan.get("chosen"), dict):  # a plan embedded in retrieval.json
        subs, source = plan["chosen"].get("subtasks") or [], "retrieval.json"
    path = plan.get("path")
    if not subs and path:
        p = Path(path) if Path(path).is_absolute() else out_dir / path
        if p.is_file():
            chosen = _read_json(p).get("chosen") or {}
            subs, source = chosen.get("subtasks") or [], str(path)
    if not subs:
        subs = plan.get("subtasks") or []
    frames = {
        str(q.get("instruction")): q.get("frames")
        for q in ((retrieval.get("stages") or {}).get(stage) or {}).get("per_subtask", [])
    }
    steps = []
    for s in subs:
        if isinstance(s, str):
            steps.append(PlanStep(instruction=s, frames=frames.get(s)))
            continue
        text = str(s.get("instruction", ""))
        steps.append(
            PlanStep(
                instruction=text,
                skill_index=s.get("skill_index"),
                skill_name=s.get("skill_name") or s.get("skill"),
                skill_similarity=s.get("skill_similarity"),
                confidence=s.get("confidence"),
                frames=frames.get(text),
            )
        )
    return steps, source


def _existing_histogram(out_dir: Path) -> Path | None:
    for pattern in HISTOGRAM_CANDIDATES:
        hits = sorted(out_dir.glob(pattern))
        if hits:
            return hits[0]
    return None


def load_provenance(subset: str | Path) -> Provenance:
    """Read a retrieved subset and the retrieval output around it (``subset/..``)."""
    subset = Path(subset).resolve()
    if not (subset / "meta" / "info.json").is_file():
        hint = (
            " (this is a retrieval OUT_DIR: pass OUT_DIR/d_rerank)"
            if (subset / "retrieval.json").is_file()
            else ""
        )
        raise DataError(f"{subset}: not a LeRobot dataset (meta/info.json missing){hint}")
    out_dir = subset.parent
    retrieval_path = out_dir / "retrieval.json"
    if not retrieval_path.is_file():
        raise DataError(
            f"{retrieval_path}: not found (publish expects OUT_DIR/<subset> from `hsr-curate retrieve`)"
        )
    retrieval = _read_json(retrieval_path)
    stage = _stage(subset, retrieval)
    plan, plan_source = _plan_steps(out_dir, retrieval, stage)
    return Provenance(
        subset=subset,
        out_dir=out_dir,
        stage=stage,
        info=_read_json(subset / "meta" / "info.json"),
        retrieval=retrieval,
        manifest=_read_manifest(out_dir, stage),
        plan=plan,
        plan_source=plan_source,
        histogram_png=_existing_histogram(out_dir),
    )


def histogram_png(prov: Provenance) -> bytes:
    """The retrieved-task histogram as PNG bytes: the retrieval dir's own, else drawn with matplotlib."""
    if prov.histogram_png is not None:
        return prov.histogram_png.read_bytes()
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = prov.histogram()
    labels = [r["task"] if len(r["task"]) <= 50 else r["task"][:47] + "..." for r in rows] or ["(none)"]
    values = [100 * r["share"] for r in rows] or [0.0]
    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.3 * len(labels)))
    ax.barh(range(len(labels)), values, color="#4c72b0")
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("share of retrieved frames (%)")
    ax.set_title(f"{prov.method} ({prov.stage}): retrieved frames by prior task", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
