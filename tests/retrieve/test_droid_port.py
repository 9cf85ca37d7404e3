"""A prior with the feature set of lerobot's DROID 1.0.1 port, written by lerobot (``droid_port``):
three video cameras, three instruction variants, episodes without an instruction, failures.

Episode ids below refer to ``hsr_curate.data.synthetic.droid_demo_episodes``: 18 and 19 failed,
20-22 have no instruction, 1's second variant is "put the marker in the cup", 23's second variant
"put the stapler in the drawer" is the only text that names its skill.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from _helpers import invoke

FAILED = {18, 19}
NO_INSTRUCTION = {20, 21, 22}
TARGET_TASK = "put the marker in the cup and close the top drawer"


def ok(*args: str):
    r = invoke(*args)
    assert r.exit_code == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def run(droid_port, tmp_path_factory) -> dict[str, Path]:
    """cluster → plan → retrieve with the droid preset (the acceptance chain's first half)."""
    d = tmp_path_factory.mktemp("droid_run")
    cfg = d / "run.yaml"
    cfg.write_text("retrieve:\n  vae_epochs: 2\n  vae_hidden: 32\n")
    prior, target = str(droid_port["prior"]), str(droid_port["target"])
    cl = ok("cluster", prior, "--mapping", "droid", "--k", "6", "--out", str(d / "skills"), "--json")
    ok("plan", TARGET_TASK, "--skills", str(d / "skills"), "--out", str(d / "PLAN.json"))
    rt = ok(
        "retrieve", "--prior", prior, "--target", target, "--plan", str(d / "PLAN.json"),
        "--mapping", "droid", "--config", str(cfg), "--out", str(d / "out"), "--json",
    )  # fmt: skip
    return {
        **droid_port, "dir": d, "cfg": cfg, "skills": d / "skills", "plan": d / "PLAN.json", "out": d / "out",
        "cluster": json.loads(cl.stdout), "retrieve": json.loads(rt.stdout),
    }  # fmt: skip


def test_labels_and_mapping_of_the_port(droid_port):
    from hsr_curate.data import open_dataset

    src = open_dataset(droid_port["prior"])
    assert src.mapping.name == "droid"  # auto-detected: every key of the preset exists
    t = src.labels.table.set_index("episode_index")
    assert set(t.index[~t["success"]]) == FAILED
    assert set(t.index[t["variants"].map(len) == 0]) == NO_INSTRUCTION
    assert t.loc[1, "variants"] == ["place the marker inside the mug", "put the marker in the cup"]
    only_first = open_dataset(droid_port["prior"], instruction_keys=["language_instruction"])
    assert only_first.labels.table.set_index("episode_index").loc[1, "variants"] == [
        "place the marker inside the mug"
    ]


def test_info_mapping_droid_resolves_every_canonical_name(droid_port):
    d = json.loads(ok("info", str(droid_port["prior"]), "--mapping", "droid", "--json").stdout)
    rows = {r["canonical"]: r for r in d["mapping_check"]["rows"]}
    assert d["mapping_check"]["ok"] and rows["state"]["used"] == ["observation.state"]
    assert rows["action"]["used"] == ["action"] and rows["state"]["dims"] == rows["action"]["dims"] == 8
    assert rows["instruction"]["used"] == [f"language_instruction{s}" for s in ("", "_2", "_3")]
    assert rows["success"]["used"] == ["is_episode_successful"]
    assert rows["images.wrist"]["keys"][0]["dtype"] == "video"
    assert d["labels"]["failed"] == 2 and d["labels"]["without_instruction"] == 3
    cart = json.loads(ok("info", str(droid_port["prior"]), "--mapping", "droid_cartesian", "--json").stdout)
    rows = {r["canonical"]: r for r in cart["mapping_check"]["rows"]}
    assert rows["state"]["used"] == [
        "observation.state.cartesian_position",
        "observation.state.gripper_position",
    ]
    assert rows["action"]["used"] == ["action.cartesian_position", "action.gripper_position"]
    assert rows["state"]["dims"] == rows["action"]["dims"] == 7
    text = ok("info", str(droid_port["prior"]), "--mapping", "droid").stdout
    assert "3 of 24 episodes without an instruction" in text and "2 failed" in text
    bad = invoke("info", str(droid_port["prior"]), "--mapping", "droid", "--success-key", "nope")
    lines = bad.stderr.strip().splitlines()
    assert bad.exit_code == 2 and len(lines) == 1 and "success key 'nope'" in lines[0]


def test_cluster_leaves_out_and_counts_episodes_without_instruction(run):
    c = run["cluster"]["episodes"]
    assert c == {
        "episodes": 24, "with_instruction": 21, "without_instruction": 3,
        "without_instruction_examples": sorted(NO_INSTRUCTION),
    }  # fmt: skip
    skills = json.loads((run["skills"] / "skills.json").read_text())
    assert skills["episodes"]["without_instruction"] == 3
    assert "put the stapler in the drawer" in {t for s in skills["skills"] for t in s["instructions"]}
    ep = pd.read_parquet(run["skills"] / "episode_skills.parquet")
    assert set(ep["episode_index"]) == set(range(24)) - NO_INSTRUCTION
    sk = ep.set_index("episode_index")["skill_index"]
    assert sk[23] == sk[0]  # its specific variant ("put ... in ...") outvotes "tidy up the desk"


def test_acceptance_chain_and_no_failed_or_empty_episode_in_d_lang(run):
    task = run["retrieve"]["tasks"][0]
    c = task["candidates"]
    assert c["failed"] == 2 and c["failed_excluded"] == 2 and c["without_instruction"] == 3
    assert c["pool_episodes"] == 22 and c["language_episodes"] == 19
    rows = pd.read_parquet(run["out"] / "manifest.parquet")
    assert not set(rows["episode_index"]) & (FAILED | NO_INSTRUCTION)
    assert {0, 1} <= set(rows.loc[rows["stage"] == "lang", "episode_index"])  # 1: by its second variant
    assert task["stages"]["lang"]["failed"] == task["stages"]["lang"]["without_instruction"] == 0
    card = (run["out"] / "d_lang" / "README.md").read_text()
    assert "## Candidate pool" in card and "2, left out" in card and "left out of the language stage" in card
    # publish --dry-run and export finish the chain
    pub = json.loads(
        ok("publish", str(run["out"] / "d_rerank"), "--repo-id", "me/droid_hsr", "--dry-run", "--json").stdout
    )
    assert (
        "22 of 24 prior episodes" in pub["card"]
        and "2 failed (is_episode_successful) left out" in pub["card"]
    )
    exp = json.loads(ok("export", str(run["out"]), "--json").stdout)
    assert set(exp["subsets"]) == {"lang", "rerank"}
    from hsr_curate.data import open_dataset

    sub = open_dataset(run["out"] / "d_lang")
    assert sub.mapping.name == "droid" and len(sub.lerobot()[0]["observation.images.wrist_left"].shape) == 3


def test_include_failures_keeps_them(run):
    r = ok(
        "retrieve", "--prior", str(run["prior"]), "--target", str(run["target"]), "--plan", str(run["plan"]),
        "--config", str(run["cfg"]), "--include-failures", "--top-episodes", "4", "--no-rerank", "--no-copy",
        "--out", str(run["dir"] / "with_failures"), "--json",
    )  # fmt: skip
    task = json.loads(r.stdout)["tasks"][0]
    assert task["candidates"]["failed_excluded"] == 0 and task["parameters"]["include_failures"] is True
    lang = pd.read_parquet(run["dir"] / "with_failures" / "manifest.parquet")
    assert set(lang["episode_index"]) >= FAILED  # their instructions match the subtasks exactly
    assert not set(lang["episode_index"]) & NO_INSTRUCTION  # still not ranked: no text
    assert task["stages"]["lang"]["failed"] == 2


def test_episode_whose_second_variant_matches_the_subtask_is_retrieved(run):
    plan = run["dir"] / "STAPLER.json"
    ok("plan", "put the stapler in the drawer", "--skills", str(run["skills"]), "--out", str(plan))
    common = ["--prior", str(run["prior"]), "--target", str(run["target"]), "--plan", str(plan),
              "--config", str(run["cfg"]), "--no-rerank", "--no-copy", "--top-episodes", "2"]  # fmt: skip
    for name, extra in (("gated", []), ("all", ["--no-skill-gate"])):
        ok("retrieve", *common, *extra, "--out", str(run["dir"] / name))
        rows = pd.read_parquet(run["dir"] / name / "manifest.parquet")
        top = rows.sort_values("score", ascending=False).iloc[0]
        assert top["episode_index"] == 23 and top["score"] == pytest.approx(1.0, abs=1e-5)
    # reading only the first variant, the episode is "tidy up the desk" and six drawer episodes
    # ("open the drawer", ...) rank above it over the whole prior
    only_first = ["--instruction-keys", "language_instruction", "--no-skill-gate"]
    ok("retrieve", *common, *only_first, "--out", str(run["dir"] / "v1"))
    assert 23 not in set(pd.read_parquet(run["dir"] / "v1" / "manifest.parquet")["episode_index"])


def test_frame_level_baseline_skips_failures_but_may_use_unlabelled_episodes(run):
    r = ok(
        "retrieve", "--prior", str(run["prior"]), "--target", str(run["target"]), "--plan", str(run["plan"]),
        "--config", str(run["cfg"]), "--method", "br", "--budget-frames", "150", "--no-copy",
        "--out", str(run["dir"] / "br"), "--json",
    )  # fmt: skip
    task = json.loads(r.stdout)["tasks"][0]
    eps = set(pd.read_parquet(run["dir"] / "br" / "manifest.parquet")["episode_index"])
    assert not eps & FAILED and task["stages"]["br"]["failed"] == 0
    assert task["stages"]["br"]["without_instruction"] == len(eps & NO_INSTRUCTION)
    card = (run["dir"] / "br" / "README.d_lang.md").read_text()
    assert "This method does not read" in card


def test_score_leaves_out_failures_and_unlabelled_episodes(run):
    from hsr_curate.config import ScoreConfig
    from hsr_curate.skills.confidence import run_score

    rep = run_score(
        run["prior"], run["skills"], ScoreConfig(steps=4, batch_size=8, use_images=False), show_progress=False
    )
    assert rep.episodes == {
        "episodes": 24, "without_skill": 3, "failed": 2, "success_key": "is_episode_successful",
        "failed_excluded": 2,
    }  # fmt: skip
    used = set(rep.val_episodes) | set(json.loads((Path(rep.out) / "score.json").read_text())["val_episodes"])
    assert not used & (FAILED | NO_INSTRUCTION) and rep.n_train + rep.n_val == 19


def test_info_without_local_data_files_reports_the_labels_unread(droid_port, tmp_path):
    """A Hub dataset opened by repo id has meta/ only: info still answers, labels say why not."""
    import shutil

    meta_only = tmp_path / "meta_only"
    shutil.copytree(droid_port["prior"] / "meta", meta_only / "meta")
    d = json.loads(ok("info", str(meta_only), "--mapping", "droid", "--json").stdout)
    assert d["mapping_check"]["ok"] and d["labels"] is None and "no parquet files" in d["labels_error"]
