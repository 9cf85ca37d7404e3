"""End to end on synthetic LeRobot datasets: every method, the artifact set, bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from _retrieve_helpers import TARGET_TASK, fast_cfg

from hsr_curate.data import open_dataset
from hsr_curate.errors import HsrError
from hsr_curate.retrieve.methods import METHODS
from hsr_curate.retrieve.pipeline import retrieve


def test_hsr_writes_the_full_artifact_set(synth, tmp_path):
    out = tmp_path / "hsr"
    res = retrieve(synth["prior"], synth["target"], out, cfg=fast_cfg(), plan=synth["plan"])
    summ = res.tasks[0]
    assert (out / "retrieval.json").is_file() and (out / "manifest.json").is_file()
    man = pd.read_parquet(out / "manifest.parquet")
    for col in ("episode_index", "from_frame", "to_frame", "stage", "subtask", "score", "weight", "source"):
        assert col in man.columns
    assert set(man.stage) == {"lang", "rerank"}
    lang, rer = man[man.stage == "lang"], man[man.stage == "rerank"]
    assert set(lang.subtask) <= {"open the drawer", "pick up the red block"}
    # D_lang: whole episodes of the two subtasks' prior tasks; D_rerank: 30% of their frames, inside them
    prior = open_dataset(synth["prior"])
    tasks = prior.episodes.set_index("episode_index").loc[lang.episode_index, "task"]
    assert set(tasks) == {"open the drawer", "pick up the red block"}
    n_lang = int((lang.to_frame - lang.from_frame).sum())
    n_rer = int((rer.to_frame - rer.from_frame).sum())
    assert n_rer == round(0.3 * n_lang)
    assert set(rer.episode_index) <= set(lang.episode_index)
    for sub in ("d_lang", "d_rerank"):
        ds = open_dataset(out / sub)
        assert ds.num_frames == (n_lang if sub == "d_lang" else n_rer)
        card = (out / sub / "README.md").read_text()
        assert "hsr" in card and "open the drawer" in card
        # a card gets published: the prior by repo id / directory name, never this machine's path
        assert Path(synth["prior"]).name in card and str(Path(synth["prior"]).resolve()) not in card
        assert str(synth["prior"]) not in card and str(synth["plan"]) not in card
    assert summ["stages"]["rerank"]["frames"] == n_rer
    per_sub = summ["stages"]["lang"]["per_subtask"]
    assert [p["instruction"] for p in per_sub] == ["open the drawer", "pick up the red block"]
    with pytest.raises(HsrError, match="exists"):
        retrieve(synth["prior"], synth["target"], out, cfg=fast_cfg(), plan=synth["plan"])


@pytest.mark.parametrize("method", [m for m in METHODS if m not in ("hsr", "flow")])  # flow: test_vision
def test_every_baseline_produces_the_same_artifacts(synth, tmp_path, method):
    out = tmp_path / method
    summ = retrieve(
        synth["prior"], synth["target"], out, cfg=fast_cfg(method=method, no_copy=True), plan=synth["plan"]
    ).tasks[0]
    man = pd.read_parquet(out / "manifest.parquet")
    label = "lang" if method == "language" else method  # a baseline's one set is named for it
    assert set(man.stage) == {label} and len(man) > 0
    assert summ["stages"][label]["dir"] == "d_lang"  # where train reads a single-set method's data
    assert (man.to_frame > man.from_frame).all()
    assert json.loads((out / "retrieval.json").read_text())["method"] == method
    assert (out / "README.d_lang.md").is_file() and not (out / "d_lang").exists()
    assert summ["method_stats"]["features"] in (out / "README.d_lang.md").read_text()
    frames = summ["stages"][label]["frames"]
    if method in ("br", "iwr", "strap"):
        assert summ["method_stats"]["budget_basis"] == "paper"
        assert summ["method_stats"]["budget_frames"] == frames
    if method == "iwr":  # the paper rule: 10% of the prior's frames
        assert frames == round(0.1 * 12 * 30)
        assert man.weight.gt(0).all() and man.weight.nunique() > 1
    if method == "strap":  # K = 100 matches split over the target's segments, at most one per episode
        st = summ["method_stats"]
        assert st["matches_per_segment"] == 100 // st["target_segments"]
        assert st["matches_used"] <= min(100, st["target_segments"] * 12)
    if method == "all":
        assert frames == 12 * 30
    if method == "random":
        assert summ["stages"]["random"]["episodes"] == 2  # ceil(10% of 12)


@pytest.mark.parametrize("method", ["br", "iwr", "strap"])
@pytest.mark.parametrize("budget", ["rerank", "matched"])
def test_frame_baselines_share_hsr_budgets(synth, tmp_path, method, budget):
    """``--budget rerank`` gives HSR's |D_rerank| (0.3 x D_lang), ``matched`` its |D_lang| + |D_rerank|."""
    cfg = fast_cfg(method=method, no_copy=True, budget=budget)
    summ = retrieve(synth["prior"], synth["target"], tmp_path / method, cfg=cfg, plan=synth["plan"]).tasks[0]
    hsr_lang = 6 * 30  # the plan's two subtasks x top 25% of 12 episodes, 30 frames each
    want = {"rerank": round(0.3 * hsr_lang), "matched": hsr_lang + round(0.3 * hsr_lang)}[budget]
    assert summ["stages"][method]["frames"] == want
    assert summ["method_stats"]["budget_basis"] == f"hsr_{budget}"
    assert summ["parameters"]["budget"] == budget


def test_br_threshold_rule_matches_brute_force(synth):
    from hsr_curate.latent.behavior import nearest_target_score
    from hsr_curate.retrieve.base import RetrievalContext
    from hsr_curate.retrieve.inputs import load_demos

    prior, target = open_dataset(synth["prior"]), open_dataset(synth["target"])
    ctx = RetrievalContext(prior, target, load_demos(target, target.tasks[0]), fast_cfg())
    top, cutoff = ctx.prior_shards.above(ctx.target_latents, 0.75)
    lat = ctx.prior_latents
    s = nearest_target_score(lat.z, ctx.target_latents)
    keep = (s - s.min()) / (s.max() - s.min()) >= 0.75
    assert abs(cutoff - (s.min() + 0.75 * (s.max() - s.min()))) < 1e-9
    assert sorted(zip(top["episode_index"], top["frame_index"], strict=True)) == sorted(
        zip(lat.episode_index[keep], lat.frame_index[keep], strict=True)
    )
    assert 0 < keep.sum() < len(s)


def test_ablations(synth, tmp_path):
    nd = retrieve(
        synth["prior"],
        synth["target"],
        tmp_path / "nd",
        cfg=fast_cfg(decompose=False, no_copy=True),
        plan=synth["plan"],
    ).tasks[0]
    assert nd["queries"] == [TARGET_TASK]
    nr = retrieve(
        synth["prior"],
        synth["target"],
        tmp_path / "nr",
        cfg=fast_cfg(rerank=False, no_copy=True),
        plan=synth["plan"],
    ).tasks[0]
    assert list(nr["stages"]) == ["lang"]


def test_multi_task_target(synth, tmp_path):
    with pytest.raises(HsrError, match="--target-task or use --all-tasks.*turn on the stove"):
        retrieve(
            synth["prior"], synth["multi"], tmp_path / "x", cfg=fast_cfg(method="language", no_copy=True)
        )
    res = retrieve(
        synth["prior"],
        synth["multi"],
        tmp_path / "all",
        cfg=fast_cfg(method="language", no_copy=True),
        all_tasks=True,
    )
    assert len(res.tasks) == 2
    assert (tmp_path / "all" / "open_the_drawer_and_pick_up_the_red_block" / "manifest.parquet").is_file()
    one = retrieve(
        synth["prior"],
        synth["multi"],
        tmp_path / "one",
        cfg=fast_cfg(method="language", no_copy=True),
        target_task="turn on the stove and push the mug",
    )
    assert one.tasks[0]["target"]["episodes"] == [1]
    with pytest.raises(HsrError, match="not a task"):
        retrieve(
            synth["prior"],
            synth["multi"],
            tmp_path / "bad",
            cfg=fast_cfg(method="language"),
            target_task="fly",
        )


def test_bad_inputs(synth, tmp_path, capsys):
    from hsr_curate.data import make_synthetic_dataset

    root = synth["root"]
    odd = make_synthetic_dataset(root / "odd_dims", n_episodes=1, length=10, state_dim=6, image_shape=None)
    with pytest.raises(HsrError, match="'state' has 6 dims.*--mapping"):
        retrieve(synth["prior"], odd, tmp_path / "a", cfg=fast_cfg(method="language"))
    fps = make_synthetic_dataset(
        root / "odd_fps", n_episodes=1, length=10, fps=10, image_shape=None, tasks=(TARGET_TASK,)
    )
    with pytest.raises(HsrError, match="fps 10 differs"):
        retrieve(synth["prior"], fps, tmp_path / "b", cfg=fast_cfg(method="language"))
    ok = retrieve(
        synth["prior"], fps, tmp_path / "b2", cfg=fast_cfg(method="language", no_copy=True), mapping="libero"
    )
    assert ok.tasks[0]["notes"]
    # a subtask that matches nothing: warned, the others still retrieve
    plan = root / "PLAN_bad.json"
    plan.write_text(
        json.dumps(
            {
                "chosen": {
                    "subtasks": [
                        {"instruction": "open the drawer"},
                        {"instruction": "xylophone quantum tax audit"},
                    ]
                }
            }
        )
    )
    res = retrieve(synth["prior"], synth["target"], tmp_path / "c", cfg=fast_cfg(no_copy=True), plan=plan)
    assert "matches nothing" in capsys.readouterr().err
    assert res.tasks[0]["stages"]["lang"]["per_subtask"][1]["frames"] == 0
    with pytest.raises(HsrError, match="keeps zero frames"):
        retrieve(
            synth["prior"],
            synth["target"],
            tmp_path / "d",
            cfg=fast_cfg(keep_frames=0.001),
            plan=synth["plan"],
        )
    assert not (tmp_path / "d").exists()  # atomic: nothing left behind
    with pytest.raises(HsrError, match="needs a PLAN.json"):
        retrieve(synth["prior"], synth["target"], tmp_path / "e", cfg=fast_cfg())
    with pytest.raises(HsrError, match="chosen.subtasks"):
        (root / "PLAN_empty.json").write_text("{}")
        retrieve(
            synth["prior"], synth["target"], tmp_path / "f", cfg=fast_cfg(), plan=root / "PLAN_empty.json"
        )
    for method, extra in (("flow", {}), ("strap", {"strap_features": "images"})):
        with pytest.raises(HsrError, match=r"meta/info.json: no camera feature"):
            retrieve(synth["prior"], synth["target"], tmp_path / "g", cfg=fast_cfg(method=method, **extra))
        assert not (tmp_path / "g").exists()


def test_empty_target(synth, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {
        "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
    }
    ds = LeRobotDataset.create(
        "local/empty", fps=20, features=feats, root=synth["root"] / "empty", use_videos=False
    )
    ds.finalize()
    with pytest.raises(HsrError):
        retrieve(synth["prior"], synth["root"] / "empty", tmp_path / "x", cfg=fast_cfg(method="language"))


def test_plan_skills_gate_the_language_stage(synth, tmp_path):
    import numpy as np

    prior = open_dataset(synth["prior"])
    skills = tmp_path / "skills"
    skills.mkdir()
    eps = prior.episodes
    # a skill set where "open the drawer" episodes are skill 1 and everything else skill 0
    sk = np.where(eps["task"] == "open the drawer", 1, 0)
    pd.DataFrame({"episode_index": eps["episode_index"], "skill_index": sk, "similarity": 1.0}).to_parquet(
        skills / "episode_skills.parquet"
    )
    plan = tmp_path / "PLAN.json"
    subtasks = [
        {"instruction": "open the drawer", "skill_index": 1},
        {"instruction": "pick up the red block"},
    ]
    plan.write_text(json.dumps({"skills_dir": str(skills), "chosen": {"subtasks": subtasks}}))
    cfg = fast_cfg(no_copy=True, top_episodes=6, rerank=False)
    res = retrieve(synth["prior"], synth["target"], tmp_path / "g", cfg=cfg, plan=plan).tasks[0]
    man = pd.read_parquet(tmp_path / "g" / "manifest.parquet")
    assert set(man[man.subtask == "open the drawer"].task) == {"open the drawer"}
    assert res["method_stats"]["per_query"][0]["skill_gated"] is True
    assert res["method_stats"]["per_query"][1]["skill_gated"] is False
    # the best similarity of what was kept, beside the whole prior's best (a gate may leave it out)
    for p in res["method_stats"]["per_query"]:
        kept = man[man.subtask == p["instruction"]].score.max()
        assert p["best_retrieved"] == pytest.approx(kept)
        assert p["best_retrieved"] <= p["best_similarity"] + 1e-6
    off = retrieve(
        synth["prior"],
        synth["target"],
        tmp_path / "h",
        cfg=fast_cfg(no_copy=True, top_episodes=6, rerank=False, skill_gate=False),
        plan=plan,
    ).tasks[0]
    assert off["method_stats"]["per_query"][0]["skill_gated"] is False


def test_iwr_weights_reach_the_subset_and_the_sampler(synth, tmp_path):
    """IWR's importance weights: per frame in d_lang/sample_weights.parquet (lerobot PR #4222's
    static weighter format), in the manifest export against the prior, and in the sampler's draws."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hsr_curate.export import WeightedFrameSampler, export_manifest, subset_frame_weights

    out = tmp_path / "iwr"
    retrieve(synth["prior"], synth["target"], out, cfg=fast_cfg(method="iwr"))
    rows = pd.read_parquet(out / "manifest.parquet")
    w = pd.read_parquet(out / "d_lang" / "sample_weights.parquet")
    ds = LeRobotDataset("local/d_lang", root=out / "d_lang")
    assert list(w.columns) == ["index", "weight"] and len(w) == ds.num_frames
    assert w["index"].tolist() == [int(ds[i]["index"]) for i in range(ds.num_frames)]
    lengths = (rows.to_frame - rows.from_frame).to_numpy()
    np.testing.assert_allclose(w["weight"], np.repeat(rows.weight.to_numpy(), lengths))
    np.testing.assert_allclose(subset_frame_weights(out, out / "d_lang", "iwr"), w["weight"])
    exp = export_manifest(out, tmp_path / "exp")
    src_w = pd.read_parquet(tmp_path / "exp" / "sample_weights.parquet")
    assert str(tmp_path / "exp" / "sample_weights.parquet") in exp["files"] and len(src_w) == len(w)
    prior = open_dataset(synth["prior"]).read_lowdim(["state"])
    assert set(src_w["index"]) <= set(prior["index"].tolist())
    # the weights move the sampled distribution: the heaviest frames are drawn more than the lightest
    draws = np.bincount(WeightedFrameSampler(w["weight"], num_samples=20000, seed=0).draw(), minlength=len(w))
    heavy, light = (
        w["weight"].to_numpy() >= np.quantile(w["weight"], 0.75),
        w["weight"].to_numpy() <= np.quantile(w["weight"], 0.25),
    )
    assert draws[heavy].mean() > 2 * draws[light].mean()
    # methods without weights write no weights file
    retrieve(synth["prior"], synth["target"], tmp_path / "br", cfg=fast_cfg(method="br"))
    assert not (tmp_path / "br" / "d_lang" / "sample_weights.parquet").exists()


def test_a_relative_plan_path_still_reaches_the_card_from_another_directory(synth, tmp_path, monkeypatch):
    """``retrieve --plan PLAN.json`` as the README types it: retrieval.json records where the plan
    is, so publish (run from anywhere) finds its subtasks' skills for the card's plan table."""
    from hsr_curate.publish.provenance import load_provenance

    work = tmp_path / "work"
    work.mkdir()
    step = {"instruction": "open the drawer", "skill_index": 1, "skill_name": "open"}
    (work / "PLAN.json").write_text(json.dumps({"chosen": {"subtasks": [step]}}))
    monkeypatch.chdir(work)
    retrieve(synth["prior"], synth["target"], Path("out"), cfg=fast_cfg(rerank=False), plan=Path("PLAN.json"))
    monkeypatch.chdir(tmp_path)
    prov = load_provenance(work / "out" / "d_lang")
    assert [(s.instruction, s.skill_index, s.skill_name) for s in prov.plan] == [tuple(step.values())]
    assert prov.plan_source == str(work / "PLAN.json")


def test_a_no_copy_retrieval_from_relative_roots_is_read_from_another_directory(synth, tmp_path, monkeypatch):
    """``retrieve data/prior data/target --no-copy`` records where the datasets are, so ``train
    --retrieved`` (and export, report) run from another directory open the same prior."""
    from hsr_curate.train.two_stage import open_inputs

    monkeypatch.chdir(synth["root"])
    out = tmp_path / "nc"
    retrieve(Path("prior"), Path("target"), out, cfg=fast_cfg(method="language", no_copy=True, rerank=False))
    summary = json.loads((out / "retrieval.json").read_text())
    assert summary["prior"]["root"] == str(synth["prior"].resolve())
    assert summary["target"]["root"] == str(synth["target"].resolve())
    monkeypatch.chdir(tmp_path)
    sets = open_inputs(synth["target"], out, "two-stage")
    assert sets["d_lang"].src.root.resolve() == synth["prior"].resolve()


def test_subset_cards_show_json_values_and_count_subtasks_from_one(synth, tmp_path):
    """The card retrieve writes beside each subset: parameters as JSON (``null``, ``true``, not
    Python's ``None`` / ``True``), subtasks numbered as the report numbers them, and no failed-episode
    count where the prior has no success flag to count them by."""
    out = tmp_path / "cards"
    retrieve(synth["prior"], synth["target"], out, cfg=fast_cfg(rerank=False), plan=synth["plan"])
    card = (out / "d_lang" / "README.md").read_text()
    assert "| `rerank` | `false` |" in card and "| `decompose` | `true` |" in card
    assert "None" not in card and "True" not in card
    assert "| 1 | open the drawer |" in card and "| 2 | pick up the red block |" in card
    summ = json.loads((out / "retrieval.json").read_text())
    lang = summ["stages"]["lang"]  # whole episodes: the median segment is the median episode length
    assert lang["median_segment_frames"] > 0
    assert f"| segments | {lang['segments']} (median {lang['median_segment_frames']:g} frames) |" in card
    if not summ["candidates"].get("success_key"):
        assert "| failed source episodes | unknown (no success flag) |" in card


@pytest.mark.parametrize(
    ("method", "extra", "listed", "not_listed"),
    [
        ("random", {}, {"random_fraction", "seed"}, {"vae_latent", "top_episodes", "keep_frames"}),
        ("language", {}, {"top_episodes", "min_similarity"}, {"vae_latent", "keep_frames", "seed"}),
        ("br", {}, {"budget", "br_threshold", "vae_lr"}, {"top_episodes", "keep_frames", "decompose"}),
        ("br", {"budget": "rerank"}, {"budget", "keep_frames", "top_episodes"}, {"br_threshold"}),
        ("hsr", {}, {"decompose", "keep_frames", "vae_epochs"}, {"random_fraction", "budget"}),
        ("hsr", {"rerank": False}, {"decompose", "top_episodes"}, {"keep_frames", "vae_epochs"}),
    ],
)
def test_parameters_are_the_settings_the_method_read(synth, tmp_path, method, extra, listed, not_listed):
    """retrieval.json ``parameters`` and the subset card list what the method's selection depended
    on, not every retrieve setting: a random subset's card does not list the VAE's."""
    out = tmp_path / "p"
    retrieve(synth["prior"], synth["target"], out, cfg=fast_cfg(method=method, **extra), plan=synth["plan"])
    summ = json.loads((out / "retrieval.json").read_text())
    params = summ["parameters"]
    assert params["method"] == method and {"include_failures", "no_copy"} <= set(params)
    assert listed <= set(params), listed - set(params)
    assert not (not_listed & set(params)), not_listed & set(params)
    card = (out / summ["stages"][summ["final_stage"]]["dir"] / "README.md").read_text()
    for k in params:
        assert f"| `{k}` |" in card
    for k in not_listed:
        assert f"| `{k}` |" not in card


def test_a_plan_refuses_skills_reclustered_since_it_was_made(tmp_path):
    """PLAN.json records what its skill indices meant; after re-clustering the same skills dir, the
    old indices would gate subtasks onto other skills, so retrieve refuses (one line) instead."""
    import shutil

    from hsr_curate.errors import DataError
    from hsr_curate.retrieve.inputs import check_plan_skills
    from hsr_curate.skills.skillset import SkillSet

    skills = tmp_path / "skills"
    skills.mkdir()
    shutil.copy(Path(__file__).parents[1] / "golden" / "data" / "skills.json", skills / "skills.json")
    plan = {"skills_definition": SkillSet.load(skills).definition}
    check_plan_skills(plan, tmp_path / "PLAN.json", skills)  # unchanged: accepted
    check_plan_skills({}, tmp_path / "PLAN.json", skills)  # a plan from before the field: not checked
    data = json.loads((skills / "skills.json").read_text())
    data["skills"][0]["confidence"] = {"C": 0.5}  # re-scored only: the indices mean the same
    (skills / "skills.json").write_text(json.dumps(data))
    check_plan_skills(plan, tmp_path / "PLAN.json", skills)
    data["skills"][0], data["skills"][1] = data["skills"][1], data["skills"][0]  # re-clustered
    for i, s in enumerate(data["skills"]):
        s["skill_index"] = i
    (skills / "skills.json").write_text(json.dumps(data))
    stale = r"PLAN.json: field 'skills_definition' is \w+, but .* \(re-clustered"
    with pytest.raises(DataError, match=stale):
        check_plan_skills(plan, tmp_path / "PLAN.json", skills)


def test_train_warns_when_a_no_copy_retrievals_prior_changed_since(synth, tmp_path, monkeypatch):
    """A ``--no-copy`` retrieval is frame ranges into the prior: ``train`` reading it after the prior
    was rewritten in place (same lengths, other frames) says so instead of training silently."""
    import os
    import shutil

    import hsr_curate.train.two_stage as ts

    prior = tmp_path / "prior"
    shutil.copytree(synth["prior"], prior)
    out = tmp_path / "nc"
    retrieve(prior, synth["target"], out, cfg=fast_cfg(method="language", no_copy=True, rerank=False))
    said: list[str] = []
    monkeypatch.setattr(ts, "warn", said.append)
    ts.open_inputs(synth["target"], out, "two-stage")
    assert said == []
    data = sorted((prior / "data").rglob("*.parquet"))[0]
    st = data.stat()
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    ts.open_inputs(synth["target"], out, "two-stage")
    assert len(said) == 1 and "field 'prior.files'" in said[0] and "re-run retrieve" in said[0]
