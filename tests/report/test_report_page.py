"""The report page on a real embedded-benchmark retrieval: structure, numbers, images — no browser."""

from __future__ import annotations

import base64
import io
import json
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from markupsafe import escape
from PIL import Image

from hsr_curate.report import Inputs, build_report
from hsr_curate.report.artifacts import find_runs
from hsr_curate.report.ground_truth import load_ground_truth, skill_precision
from hsr_curate.report.views import query_views


class _Page(HTMLParser):
    """Collects what the structure checks need: images, sections, table rows, map points."""

    def __init__(self):
        super().__init__()
        self.imgs: list[dict] = []
        self.sections: list[str] = []
        self.links: list[str] = []
        self.map_points = 0
        self.rows: dict[str, int] = {}
        self._table: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        if tag == "section" and "id" in a:
            self.sections.append(a["id"])
        for k in ("src", "href", "xlink:href"):
            if k in a and tag != "img":
                self.links.append(a[k])
        if tag == "circle" and "data-skill" in a:
            self.map_points += 1
        if tag == "table":
            self._table.append(" ".join(sorted(a.get("class", "").split())) or "plain")
        if tag == "tr" and self._table:
            key = self._table[-1]
            self.rows[key] = self.rows.get(key, 0) + 1

    def handle_endtag(self, tag):
        if tag == "table" and self._table:
            self._table.pop()


def _parse(html: str) -> _Page:
    p = _Page()
    p.feed(html)
    return p


def _decode(src: str, base: Path):
    """The image an ``<img src>`` points at: a PIL image (raster) or an SVG root element."""
    if src.startswith("data:"):
        head, data = src.split(",", 1)
        raw = base64.b64decode(data)
        if "svg" in head:
            return ET.fromstring(raw)
        return Image.open(io.BytesIO(raw))
    path = base / src
    assert path.is_file(), f"image {src} does not resolve on disk"
    return Image.open(path)


@pytest.fixture(scope="module")
def report(pipeline, tmp_path_factory):
    import hsr_curate.report.ground_truth as gt

    def refuse(_paths):  # ground truth is never read unless asked for
        raise AssertionError("ground truth read without --ground-truth")

    orig, gt.load_ground_truth = gt.load_ground_truth, refuse
    try:
        runs = pipeline["runs"]
        dest = tmp_path_factory.mktemp("report") / "report"
        res = build_report([runs["hsr"], runs["language"], runs["br"]], dest)
    finally:
        gt.load_ground_truth = orig
    return {"res": res, "dest": dest, "html": (dest / "index.html").read_text()}


def test_page_has_every_section_and_resolvable_images(report, pipeline):
    page = _parse(report["html"])
    for part in ("plan", "skills", "retrieved", "target", "methods"):
        assert any(s.endswith(f"-{part}") for s in page.sections), part
    assert page.imgs, "no images on the page"
    for img in page.imgs:
        im = _decode(img["src"], report["dest"])
        if isinstance(im, Image.Image):
            im.load()
            assert im.size[0] > 0 and im.size[1] > 0
            if "width" in img:  # thumbnail strips state their size
                assert (int(img["width"]), int(img["height"])) == im.size
        else:
            assert im.tag.endswith("svg")
    assert not [u for u in page.links if re.match(r"(https?:)?//", u)], (
        "the page must not load anything remote"
    )
    assert report["res"]["bytes"] < 5e6
    assert "best language similarity retrieved" in report["html"]


def test_plan_table_and_skill_map_match_the_artifacts(report, pipeline):
    page = _parse(report["html"])
    plan = json.loads(pipeline["plan"].read_text())
    skills = json.loads((pipeline["skills"] / "skills.json").read_text())["skills"]
    # header row + one row per candidate
    assert page.rows["sortable"] == 1 + len(plan["candidates"]) + 1 + 3  # + methods table (3 runs)
    assert page.rows["skills-table sortable"] == 1 + len(skills)
    assert page.map_points == sum(len(s["instructions"]) for s in skills)
    chosen = plan["chosen"]
    assert f"{chosen['score']:.3f}" in report["html"]
    for s in chosen["subtasks"]:
        assert s["instruction"] in report["html"]
        assert str(escape(skills[s["skill_index"]]["name"])) in report["html"]
    c = skills[0]["confidence"]
    assert f"{c['L_norm']:.2f}" in report["html"] and f"{c['H_norm']:.2f}" in report["html"]


def test_subtask_views_show_what_the_rerank_kept(pipeline):
    run = find_runs([pipeline["runs"]["hsr"]])[0]
    man = run.manifest
    rerank = man[man["stage"] == "rerank"]
    lengths = pd.Series(dtype="int64")
    lang = man[man["stage"] == "lang"]
    qs = query_views(run, lengths, [])
    assert [q["instruction"] for q in qs] == run.queries
    kept_of = (rerank["to_frame"] - rerank["from_frame"]).groupby(rerank["episode_index"]).sum()
    for q in qs:
        assert q["tasks"], q["instruction"]
        scores = [t["score"] for t in q["tasks"]]
        assert scores == sorted(scores, reverse=True)  # best language similarity first
        # the page's "best similarity retrieved" is the best of what is listed under it
        assert q["best_retrieved"] == pytest.approx(scores[0], abs=1e-6), q["instruction"]
        assert q["best_retrieved"] <= q["best_similarity"] + 1e-6
        for t in q["tasks"]:
            eps = set(q["episode_ids"]) & set(lang.loc[lang["task"] == t["task"], "episode_index"])
            assert t["episodes"] == len(eps)
            assert t["kept"] == int(kept_of.reindex(list(eps)).fillna(0).sum())
            rep = t["episode"]  # the task's episode that keeps the most frames
            assert rep["episode_index"] in eps
            assert rep["kept"] == int(kept_of.get(rep["episode_index"], 0))
            assert rep["kept"] == max(int(kept_of.get(e, 0)) for e in eps)
    # the rerank cut: behavior_scores.parquet holds every D_lang frame here (fewer than the sample
    # size), and the frames scoring above the cut are exactly the kept ones
    facts, sc = run.score_facts, run.scores
    assert facts["sampled"] == facts["scored"] == len(sc)
    kept = {
        (e, f)
        for e, a, b in rerank[["episode_index", "from_frame", "to_frame"]].itertuples(index=False)
        for f in range(a, b)
    }
    above = set(map(tuple, sc.loc[sc["score"] > facts["cut"], ["episode_index", "frame_index"]].to_numpy()))
    at_least = set(
        map(tuple, sc.loc[sc["score"] >= facts["cut"], ["episode_index", "frame_index"]].to_numpy())
    )
    assert above <= kept <= at_least
    assert len(kept) == facts["kept"]


def test_ground_truth_only_when_asked_and_labelled(report, pipeline, tmp_path):
    assert "Ground truth" not in report["html"]
    assert all(r["precision"] is None for r in report["res"]["runs"])
    runs = pipeline["runs"]
    res = build_report(
        [runs["hsr"], runs["br"]],
        tmp_path / "gt",
        Inputs(ground_truth=[pipeline["prior"], pipeline["target"] / "meta" / "hsr_sim.json"]),
    )
    html = (tmp_path / "gt" / "index.html").read_text()
    assert "Ground truth" in html and "benchmark oracle data" in html
    gt = load_ground_truth([pipeline["prior"], pipeline["target"]])
    for r in res["runs"]:
        run = find_runs([Path(r["dir"])])[0]
        want = skill_precision(run.rows(), gt[run.target_task], gt)
        assert r["precision"] == pytest.approx(want)
        assert f"{100 * want:.1f} %" in html


def test_thumbnail_strips_are_capped_not_scaled_with_the_prior(report):
    page = _parse(report["html"])
    strips = [i for i in page.imgs if i.get("class") == "strip"]
    # 3 methods: hsr 2 subtasks, language 1 query, br 1 list; <= 5 prior tasks each; + 5 target demos
    assert 0 < len(strips) <= (2 + 1 + 1) * 5 + 6
    target = [i for i in strips if i["alt"].startswith("target demo")]
    assert len(target) == 5


def test_report_writes_nothing_on_bad_input(tmp_path):
    from _helpers import invoke

    (tmp_path / "run").mkdir()
    res = invoke("report", str(tmp_path / "run"), "--out", str(tmp_path / "rep"))
    assert res.exit_code == 2 and "no retrieval.json" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    (tmp_path / "run" / "retrieval.json").write_text("{not json")
    res = invoke("report", str(tmp_path / "run"), "--out", str(tmp_path / "rep"))
    assert res.exit_code == 2 and "retrieval.json: not valid JSON" in res.stderr
    assert not (tmp_path / "rep").exists()


def test_cli_compares_several_outputs(pipeline, tmp_path):
    from _helpers import invoke

    runs = pipeline["runs"]
    res = invoke("report", str(runs["hsr"]), str(runs["language"]), "--out", str(tmp_path / "r"), "--json")
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert [r["method"] for r in out["runs"]] == ["hsr", "language"]
    dist = pd.read_csv(tmp_path / "r" / "distribution.csv")
    assert set(dist["method"]) == {"hsr", "language"}
    assert np.allclose(dist.groupby("method")["share"].sum(), 1.0)


def test_in_segments_matches_a_brute_force_mask():
    from hsr_curate.report.build import in_segments

    rng = np.random.default_rng(1)
    rows = pd.DataFrame(
        {"episode_index": [0, 0, 2, 2, 5], "from_frame": [0, 10, 3, 5, 7], "to_frame": [4, 12, 9, 6, 8]}
    )  # episode 2's ranges overlap
    ep, fr = rng.integers(0, 7, 500), rng.integers(0, 15, 500)
    want = np.array(
        [
            any(e == r.episode_index and r.from_frame <= f < r.to_frame for r in rows.itertuples())
            for e, f in zip(ep, fr, strict=True)
        ]
    )
    assert np.array_equal(in_segments(ep, fr, rows), want) and want.any() and not want.all()


def test_all_tasks_output_gives_one_section_per_target(tmp_path):
    from hsr_curate.config import RetrieveConfig
    from hsr_curate.data import make_synthetic_dataset
    from hsr_curate.retrieve.pipeline import retrieve

    tasks = ("open the drawer and pick up the red block", "turn on the stove and push the mug")
    prior = make_synthetic_dataset(
        tmp_path / "prior",
        8,
        20,
        ("pick up the red block", "open the drawer", "turn on the stove"),
        image_shape=None,
    )
    target = make_synthetic_dataset(tmp_path / "target", 4, 15, tasks, image_shape=None, seed=2)
    out = tmp_path / "ret"
    retrieve(prior, target, out, cfg=RetrieveConfig(method="language", no_copy=True), all_tasks=True)
    res = build_report([out], tmp_path / "rep")
    html = (tmp_path / "rep" / "index.html").read_text()
    assert html.count('<article class="target"') == 2
    assert [r["target"] for r in res["runs"]] == list(tasks)
    assert [r["label"] for r in res["runs"]] == ["language", "language"]  # unique within each target
    assert any("no camera feature" in n for n in res["notes"])  # said on the page, not silently skipped


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda p: {**p, "chosen": [p["chosen"]]}, "field 'chosen.subtasks' is missing or empty"),
        (lambda p: {**p, "candidates": [{"subtasks": 5}]}, "field 'candidates[0].subtasks' must be a list"),
        (lambda p: {**p, "rejected": "none"}, "field 'rejected' must be a list of objects"),
        (None, "not valid JSON ("),
    ],
)
def test_report_plan_of_the_wrong_shape_is_one_line_naming_the_field(pipeline, tmp_path, edit, message):
    """``report --plan``: the checks retrieve makes on PLAN.json, and the lists only the page reads;
    before, an AttributeError / TypeError (exit 1, no file named)."""
    from _helpers import invoke

    plan = json.loads(Path(pipeline["plan"]).read_text())
    bad = tmp_path / "PLAN.json"
    bad.write_text(json.dumps(edit(plan)) if edit else "{not json")
    res = invoke("report", str(pipeline["runs"]["hsr"]), "--plan", str(bad), "--out", str(tmp_path / "r"))
    assert res.exit_code == 2 and f"{bad}: " in res.stderr and message in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_retrieve_names_the_line_and_column_of_a_plan_that_is_not_json(tmp_path):
    from hsr_curate.errors import HsrError
    from hsr_curate.retrieve.inputs import load_plan

    bad = tmp_path / "PLAN.json"
    bad.write_text('{"chosen": {"subtasks": [}\n')
    with pytest.raises(
        HsrError, match=re.escape(f"{bad}: not valid JSON (line 1, column 26: Expecting value)")
    ):
        load_plan(bad, "a task")
