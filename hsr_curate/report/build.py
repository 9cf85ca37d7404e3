"""``build_report``: retrieval outputs in, one self-contained ``report/index.html`` out (atomic).

Per target task the page shows the plan, the skill map, what each method retrieved (per subtask:
top prior episodes as thumbnail strips with the frame ranges that survived the rerank, and the
rerank score histogram with its cut line), the target demos next to the retrieved data's
state/action distributions, and the methods side by side. Everything (thumbnails, figures, CSS,
a few lines of JS for sorting) is inlined, so the page opens from disk with no network.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.console import dumps, warn
from hsr_curate.errors import DataError, HsrError
from hsr_curate.fsutil import atomic_dir
from hsr_curate.report import plots, views
from hsr_curate.report.artifacts import Located, Run, find_runs, labels, locate_inputs
from hsr_curate.report.lite import LiteDataset
from hsr_curate.retrieve.inputs import slug

TEMPLATES = Path(__file__).resolve().parent / "templates"
TARGET_DEMOS = 6  # target demo strips per target task
PRIOR_SAMPLE_EPISODES = 200  # prior episodes read for the reference distribution
PLOT_FRAMES = 4000  # frames per group in the distribution plots (sampled)


@dataclass
class Inputs:
    """Overrides for paths recorded in the artifacts, plus report options."""

    prior: Path | None = None
    target: Path | None = None
    plan: Path | None = None
    skills: Path | None = None
    mapping: str | None = None
    camera: str | None = None
    ground_truth: list[Path] = field(default_factory=list)


class _Datasets:
    """LiteDatasets by resolved root, opened once per report."""

    def __init__(self, mapping: str | None):
        self.mapping, self._open = mapping, {}

    def get(self, root: Path | None) -> LiteDataset | None:
        if root is None:
            return None
        key = root.resolve()
        if key not in self._open:
            self._open[key] = LiteDataset(root, self.mapping)
        return self._open[key]


def in_segments(ep: np.ndarray, fr: np.ndarray, rows: pd.DataFrame) -> np.ndarray:
    """Mask of the frames (ep, fr) inside any ``[from_frame, to_frame)`` of manifest ``rows``."""
    big = int(max(fr.max(initial=0), rows["to_frame"].max()) + 1) if len(rows) else 1
    a = rows["episode_index"].to_numpy(np.int64) * big + rows["from_frame"].to_numpy(np.int64)
    b = rows["episode_index"].to_numpy(np.int64) * big + rows["to_frame"].to_numpy(np.int64)
    order = np.argsort(a, kind="stable")
    a, b = a[order], np.maximum.accumulate(b[order])  # overlapping ranges: reach of the furthest one
    key = ep.astype(np.int64) * big + fr.astype(np.int64)
    i = np.searchsorted(a, key, side="right") - 1
    return (i >= 0) & (key < b[np.maximum(i, 0)])


def _state_action(
    ds: LiteDataset, episodes: list[int], rows: pd.DataFrame | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """State and action of ``episodes`` (only the frames in ``rows``), sampled to PLOT_FRAMES."""
    ep, fr, v = ds.lowdim(("state", "action"), episodes)
    idx = np.flatnonzero(in_segments(ep, fr, rows) if rows is not None else np.ones(len(ep), bool))
    if len(idx) > PLOT_FRAMES:
        idx = np.sort(np.random.default_rng(0).choice(idx, PLOT_FRAMES, replace=False))
    return v["state"][idx], v["action"][idx]


def _histograms(run: Run, queries: list[dict], color: str) -> None:
    """Attach each query's rerank score histogram (or the method's, for behaviour-only methods)."""
    facts, scores = run.score_facts, run.scores
    if not facts or scores is None or scores.empty:
        return
    cut = facts.get("cut")
    keep = run.parameters.get("keep_frames")
    kept = f"{int(facts.get('kept') or 0):,} frames"
    keep_label = f"{keep:.0%} ({kept})" if run.queries and keep else kept
    sampled_all = int(facts.get("sampled") or len(scores)) < int(facts.get("scored") or 0)
    for q in queries:
        ids = q.get("episode_ids")
        s = scores["score"] if ids is None else scores.loc[scores["episode_index"].isin(ids), "score"]
        s = s.to_numpy()
        q["histogram"] = plots.score_histogram(s, cut, "kept", color) if len(s) else None
        q["sampled"] = int(len(s))
        q["sample_of"] = int(facts["scored"]) if sampled_all else None
        q["keep_label"] = keep_label


def _ground_truth(runs: list[Run], gt: dict[str, set[str]]) -> list[dict]:
    from hsr_curate.report.ground_truth import skill_coverage, skill_precision

    out = []
    for r in runs:
        tgt = gt.get(r.target_task, set())
        rows = r.rows()
        out.append(
            {
                "target_skills": sorted(tgt),
                "precision": skill_precision(rows, tgt, gt),
                "coverage": skill_coverage(rows, tgt, gt),
                "unlabelled": sorted(set(rows["task"]) - set(gt))[:5],
            }
        )
    return out


def _skills_part(skills_dir: Path, task: str, plan: dict | None, prior: LiteDataset | None) -> dict:
    """The skill map (SVG), the skills table and the skill names/colours the plan view uses."""
    from hsr_curate.report import skillmap

    eps_per_task = prior.episodes["task"].value_counts().to_dict() if prior is not None else {}
    chosen = ((plan or {}).get("chosen") or {}).get("subtasks") or []
    ss, pts, qxy, var = skillmap.project(skills_dir, task, chosen, eps_per_task)
    colors = plots.skill_colors(ss.k)
    used = {int(s["skill_index"]) for s in chosen if isinstance(s.get("skill_index"), int)}
    return {
        "names": ss.names,
        "colors": colors,
        "table": views.skills_table(ss.skills, colors, used),
        "map": {
            "svg": skillmap.svg(ss.names, pts, qxy, task, chosen),
            "variance": var,
            "points": len(pts),
            "dir": str(skills_dir),
            "scored": ss.scored,
        },
    }


def _retrieved_part(
    runs, names, colors, plan_subs, prior: LiteDataset | None, camera
) -> tuple[list, str | None]:
    """Per method: its queries (or its retrieved tasks) with histograms and thumbnail strips."""
    lengths = prior.episodes["length"] if prior is not None else pd.Series(dtype="int64")
    details = []
    for run, name, col in zip(runs, names, colors, strict=True):
        qs = views.query_views(run, lengths, plan_subs)
        block = {"label": name, "color": col, "method": run.method, "queries": qs, "retrieved": None}
        if not qs:
            block["retrieved"] = views.retrieved_view(run, lengths)
        _histograms(run, qs or [block["retrieved"]], col)
        details.append(block)
    groups = [t for b in details for g in (b["queries"] or [b["retrieved"]]) for t in g["tasks"]]
    if prior is None:
        return details, "prior dataset not found: no thumbnails or distributions (pass --prior)"
    if camera is None:
        return details, f"{prior.root}: no camera feature, no thumbnails"
    from hsr_curate.report.thumbs import strips

    try:
        got = strips(prior, camera, [t["episode"]["episode_index"] for t in groups])
    except DataError as e:
        return details, f"no prior thumbnails: {e}"
    for t in groups:
        t["episode"]["strip"] = got.get(t["episode"]["episode_index"])
    return details, None


def _against_part(runs, names, colors, prior, target, camera, notes: list[str]) -> dict:
    """Target demo strips, and retrieved vs. target vs. prior state/action distributions."""
    against = {"strips": [], "distributions": None, "map": None, "camera": camera}
    tgt_eps = [int(e) for e in (runs[0].summary.get("target") or {}).get("episodes") or []]
    if target is None or not tgt_eps:
        return against
    tcam = target.camera(camera if camera in target.features else None)
    if tcam is not None:
        from hsr_curate.report.thumbs import strips

        try:
            got = strips(target, tcam, tgt_eps[:TARGET_DEMOS])
            against["strips"] = [got[e] for e in tgt_eps[:TARGET_DEMOS]]
        except DataError as e:
            notes.append(f"no target thumbnails: {e}")
    if prior is None:
        return against
    rng = np.random.default_rng(0)
    all_eps = prior.episodes["episode_index"].to_numpy()
    pick = np.sort(rng.choice(all_eps, min(len(all_eps), PRIOR_SAMPLE_EPISODES), replace=False))
    ref = plots.Group("prior (sample)", plots.PRIOR_COLOR, *_state_action(prior, pick.tolist()))
    groups = []
    for run, name, col in zip(runs, names, colors, strict=True):
        stage = "D_rerank" if run.final_stage == "rerank" else "D_lang"
        rows = run.rows()
        eps = rows["episode_index"].unique()
        if len(eps) > PRIOR_SAMPLE_EPISODES:  # e.g. `all`: read a sample of its episodes
            eps = rng.choice(eps, PRIOR_SAMPLE_EPISODES, replace=False)
        eps = sorted(int(e) for e in eps)
        groups.append(plots.Group(f"{name} {stage}", col, *_state_action(prior, eps, rows)))
    groups.append(plots.Group("target demos", plots.TARGET_COLOR, *_state_action(target, tgt_eps)))
    against["distributions"] = plots.distributions(groups, ref)
    against["map"] = plots.behaviour_map(groups, ref)
    return against


def _read_plan(path: Path, task: str) -> dict:
    """PLAN.json as retrieve reads it (``chosen.subtasks``), plus the lists only the page shows
    (``candidates``, ``rejected``) checked for shape: one line naming the field, not a TypeError."""
    from hsr_curate.retrieve.inputs import load_plan

    _, data, file = load_plan(path, task)
    for key in ("candidates", "rejected"):
        items = data.get(key)
        if items is None:
            continue
        if not isinstance(items, list) or not all(isinstance(c, dict) for c in items):
            raise DataError(f"{file}: field '{key}' must be a list of objects")
        for i, c in enumerate(items):
            subs = c.get("subtasks")
            if subs is not None and not (isinstance(subs, list) and all(isinstance(u, dict) for u in subs)):
                raise DataError(f"{file}: field '{key}[{i}].subtasks' must be a list of objects")
    return data


def _target_page(
    runs: list[Run], names: list[str], colors: list[str], opts: Inputs, dsets: _Datasets, gt: dict | None
) -> dict:
    """Everything the page shows for one target task (all its runs)."""
    first = runs[0]
    located: list[Located] = [locate_inputs(r, opts.prior, opts.target, opts.plan, opts.skills) for r in runs]
    notes = list(dict.fromkeys(n for loc in located for n in loc.notes))
    loc = next((x for x in located if x.plan_file is not None), located[0])
    prior = dsets.get(next((x.prior for x in located if x.prior is not None), None))
    target = dsets.get(next((x.target for x in located if x.target is not None), None))
    camera = prior.camera(opts.camera) if prior is not None else None

    plan = _read_plan(loc.plan_file, first.target_task) if loc.plan_file is not None else None
    sk = _skills_part(loc.skills_dir, first.target_task, plan, prior) if loc.skills_dir is not None else None
    plan_v = views.plan_view(plan, sk and sk["names"], sk and sk["colors"]) if plan is not None else None
    details, thumbs_note = _retrieved_part(
        runs, names, colors, plan_v["chosen"]["subtasks"] if plan_v else [], prior, camera
    )
    try:
        against = _against_part(runs, names, colors, prior, target, camera, notes)
    except DataError as e:  # e.g. a custom mapping the report was not given (--mapping)
        notes.append(f"no target comparison: {e}")
        against = {"strips": [], "distributions": None, "map": None, "camera": camera}

    summaries = [views.run_summary(r, n, c) for r, n, c in zip(runs, names, colors, strict=True)]
    if gt is not None:
        for s, g in zip(summaries, _ground_truth(runs, gt), strict=True):
            s["gt"] = g
    shares = views.task_share_table(runs, names)
    return {
        "task": first.target_task,
        "anchor": slug(first.target_task, 48),
        "prior": first.summary.get("prior") or {},
        "target": first.summary.get("target") or {},
        "plan": plan_v,
        "plan_file": str(loc.plan_file) if loc.plan_file else None,
        "skill_map": sk and sk["map"],
        "skills": sk and sk["table"],
        "details": details,
        "against": against,
        "summaries": summaries,
        "task_shares": plots.task_shares(shares, colors) if len(shares) else None,
        "overlap": views.overlap_table(runs, names) if len(runs) > 1 else None,
        "notes": notes + ([thumbs_note] if thumbs_note else []),
        "distribution": shares,
    }


def _render(page: dict) -> str:
    from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape

    env = Environment(
        loader=FileSystemLoader(TEMPLATES),
        autoescape=select_autoescape(["html", "j2"]),
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["pct"] = lambda v, d=1: "—" if v is None else f"{100 * v:.{d}f} %"
    env.filters["num"] = lambda v, d=3: "—" if v is None else f"{v:.{d}f}"
    env.filters["thousands"] = lambda v: "—" if v is None else f"{int(v):,}"
    return env.get_template("index.html.j2").render(**page)


def build_report(paths: list[Path], dest: Path, opts: Inputs | None = None, overwrite: bool = True) -> dict:
    """Write ``dest/index.html`` (+ ``report.json``, ``distribution.csv``); return the summary."""
    from hsr_curate import __version__

    t0 = time.perf_counter()
    opts = opts or Inputs()
    runs = find_runs(paths)
    if not runs:
        raise HsrError(f"{paths[0]}: no retrieval outputs to report")
    gt = None
    if opts.ground_truth:
        from hsr_curate.report.ground_truth import load_ground_truth

        gt = load_ground_truth(opts.ground_truth)
    colors = [plots.method_color(r.method, i) for i, r in enumerate(runs)]
    dsets = _Datasets(opts.mapping)
    by_target: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        by_target.setdefault(r.target_task, []).append(i)
    pages = []
    for idx in by_target.values():
        pages.append(
            _target_page(
                [runs[i] for i in idx],
                labels([runs[i] for i in idx]),
                [colors[i] for i in idx],
                opts,
                dsets,
                gt,
            )
        )
    for p in pages:
        for n in p["notes"]:
            warn(n)
    page = {
        "title": "hsr-curate retrieval report",
        "version": __version__,
        "created": time.strftime("%Y-%m-%d %H:%M"),
        "targets": pages,
        "ground_truth": [str(p) for p in opts.ground_truth] if gt is not None else None,
        "methods": list(dict.fromkeys(s["label"] for p in pages for s in p["summaries"])),
    }
    html = _render(page)
    dist = pd.concat(
        [
            p["distribution"]
            .rename_axis("prior_task")
            .reset_index()
            .melt(id_vars="prior_task", var_name="method", value_name="share")
            .assign(target=p["task"])
            for p in pages
        ]
    )
    result = {
        "html": str(dest / "index.html"),
        "bytes": len(html.encode()),
        "runs": [
            {
                "target": p["task"],
                **{k: s[k] for k in ("label", "method", "dir", "frames", "episodes", "fraction")},
                "precision": (s.get("gt") or {}).get("precision"),
                "coverage": (s.get("gt") or {}).get("coverage"),
            }
            for p in pages
            for s in p["summaries"]
        ],
        "ground_truth": page["ground_truth"],
        "notes": [n for p in pages for n in p["notes"]],
    }
    with atomic_dir(dest, overwrite=overwrite) as tmp:
        (tmp / "index.html").write_text(html)
        dist[dist["share"] > 0][["target", "method", "prior_task", "share"]].to_csv(
            tmp / "distribution.csv", index=False
        )
        result["seconds"] = round(time.perf_counter() - t0, 2)
        (tmp / "report.json").write_text(dumps(result))
    return result
