"""``hsr-curate publish`` against a real HTTP server on loopback faking the Hub endpoints."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import hsr_tests_retrieval_fixture as retrieval_fixture  # registered by conftest.py
import pytest
from _helpers import invoke
from fake_hub import TOKEN, FakeHub

REPO = "user/hsr-drawer"
MAX_REQUESTS = 30


def _publish(subset, *extra: str):
    return invoke("publish", str(subset), "--repo-id", REPO, *extra)


def test_dry_run_lists_everything_and_contacts_nothing(retrieval_out, hub_env):
    out = retrieval_out["out"]
    before = retrieval_fixture.snapshot(retrieval_out["root"])
    with FakeHub(max_requests=MAX_REQUESTS) as hub:
        r = _publish(out / "d_rerank", "--dry-run", "--json", "--endpoint", hub.url)
        human = _publish(out / "d_rerank", "--dry-run", "--endpoint", hub.url)
    assert r.exit_code == 0, r.stderr
    assert hub.requests == []
    res = json.loads(r.stdout)
    paths = {f["path"]: f["size"] for f in res["files"]}
    for p in (
        "README.md",
        "meta/info.json",
        "meta/stats.json",
        "hsr/retrieval.json",
        "hsr/manifest.parquet",
        "hsr/retrieved_tasks.png",
    ):
        assert p in paths
    assert any(p.startswith("data/") and p.endswith(".parquet") for p in paths)
    assert not any(p.startswith("images/") for p in paths)
    assert paths["meta/info.json"] == (out / "d_rerank" / "meta" / "info.json").stat().st_size
    assert res["total_bytes"] == sum(paths.values())
    assert res["tags"] == ["v3.0"] and res["dry_run"] is True
    assert "# retrieve's own card" not in res["card"] and "## Provenance" in res["card"]
    assert human.exit_code == 0 and "hsr/retrieved_tasks.png" in human.stdout and "## Plan" in human.stdout
    assert TOKEN not in r.stdout + r.stderr + human.stdout + human.stderr
    assert retrieval_fixture.snapshot(retrieval_out["root"]) == before


def test_a_run_yaml_sets_the_publish_options_and_flags_override_it(retrieval_out, hub_env, tmp_path):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("publish:\n  license: mit\n  branch: curated\n  tag: v-yaml\n")
    subset = retrieval_out["out"] / "d_rerank"
    r = _publish(subset, "--dry-run", "--json", "--config", str(cfg), "--tag", "v-flag")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["branch"] == "curated" and res["tags"] == ["v3.0", "v-flag"]  # YAML, then the flag
    assert 'license: "mit"' in res["card"]
    cfg.write_text("publish:\n  licence: mit\n")  # a misspelt key is one error line, not ignored
    bad = _publish(subset, "--dry-run", "--config", str(cfg))
    assert bad.exit_code == 2 and "licence" in bad.stderr


def test_publish_uploads_dataset_card_and_provenance(retrieval_out, hub_env, tmp_path):
    out = retrieval_out["out"]
    before = retrieval_fixture.snapshot(retrieval_out["root"])
    with FakeHub(max_requests=MAX_REQUESTS) as hub:
        r = _publish(
            out / "d_rerank",
            "--endpoint",
            hub.url,
            "--branch",
            "curated",
            "--tag",
            "hsr-v1",
            "--private",
            "--license",
            "mit",
            "--json",
        )
    assert r.exit_code == 0, r.stderr
    assert not hub.overflow and len(hub.requests) <= MAX_REQUESTS
    calls = [(q.method, q.path) for q in hub.requests]
    assert calls[0] == ("POST", "/api/repos/create")
    assert ("POST", f"/api/datasets/{REPO}/branch/curated") in calls
    assert ("POST", "/api/validate-yaml") in calls
    assert ("POST", f"/api/datasets/{REPO}/preupload/curated") in calls
    assert sum(1 for c in calls if c == ("POST", f"/api/datasets/{REPO}/commit/curated")) == 1  # one commit
    assert {q.authorization for q in hub.requests} == {f"Bearer {TOKEN}"}

    repo = hub.state.repos[REPO]
    res = json.loads(r.stdout)
    assert repo["private"] is True
    assert repo["tags"] == {"v3.0": res["commit"], "hsr-v1": res["commit"]}
    files = repo["files"]["curated"]
    assert set(files) == {f for f in hub.state.commits[0]["files"]}
    for name, data in files.items():  # the token never travels in a file
        assert TOKEN.encode() not in data, name
    assert TOKEN not in r.stdout + r.stderr
    assert files["hsr/retrieved_tasks.png"].startswith(b"\x89PNG")
    assert files["hsr/manifest.parquet"] == (out / "manifest.parquet").read_bytes()
    # the JSON provenance travels without this machine's paths: roots and the plan by name only
    local = json.loads((out / "retrieval.json").read_text())
    sent = json.loads(files["hsr/retrieval.json"])
    assert sent["prior"]["root"] == Path(local["prior"]["root"]).name
    assert sent["target"]["root"] == Path(local["target"]["root"]).name
    assert {k: v for k, v in sent.items() if k not in ("prior", "target", "plan")} == {
        k: v for k, v in local.items() if k not in ("prior", "target", "plan")
    }
    for name in ("hsr/retrieval.json", "hsr/manifest.json"):
        if name in files:
            assert str(retrieval_out["root"]).encode() not in files[name], name

    card = files["README.md"].decode()
    for needle in (
        'license: "mit"',
        '- "LeRobot"',
        '- "hsr-curate"',
        "- robotics",
        "data_files: data/*/*.parquet",
        "`local/prior` @ `v3.0`",
        '"open the drawer and pick up the red block"',
        "`hsr`, stage `rerank`",
        "| 1 | open the drawer | #1 | 0.910 | 0.740 | 8 |",
        "| 2 | pick up the red block | #0 | 0.880 | 0.620 | 25 |",
        "`top_episodes` | `0.1`",
        "`keep_frames` | `0.3`",
        "`embedder` |",
        "| retrieved frames | 33 |",
        "| share of prior frames | 27.50% |",
        "| prior episodes drawn from | 3 |",
        "![Retrieved frames by prior task](hsr/retrieved_tasks.png)",
        "| pick up the red block | 25 | 75.8% |",
        f'LeRobotDataset("{REPO}", revision="curated")',
        f"lerobot-train --dataset.repo_id={REPO}",
        "hsr-curate 0.1.0",
        "@misc{hsr_hierarchical_skill_retrieval",
        "Hierarchical Skill Retrieval",
    ):
        assert needle in card, needle

    # what arrived is a complete LeRobot dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    for name, data in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    ds = LeRobotDataset(REPO, root=tmp_path)
    assert (ds.num_episodes, ds.num_frames) == (3, 33)
    assert retrieval_fixture.snapshot(retrieval_out["root"]) == before


def test_republish_moves_the_version_tag(retrieval_out, hub_env):
    with FakeHub(max_requests=MAX_REQUESTS) as hub:
        first = _publish(retrieval_out["out"] / "d_lang", "--endpoint", hub.url, "--json")
        second = _publish(retrieval_out["out"] / "d_lang", "--endpoint", hub.url, "--json")
    assert first.exit_code == 0 and second.exit_code == 0, second.stderr
    assert ("DELETE", f"/api/datasets/{REPO}/tag/v3.0") in [(q.method, q.path) for q in hub.requests]
    assert hub.state.repos[REPO]["tags"]["v3.0"] == json.loads(second.stdout)["commit"]
    assert "`lang` of lang, rerank" in hub.state.repos[REPO]["files"]["main"]["README.md"].decode()


def test_unauthorized_is_one_line_and_changes_nothing(retrieval_out, hub_env):
    before = retrieval_fixture.snapshot(retrieval_out["root"])
    with FakeHub(mode="401", max_requests=MAX_REQUESTS) as hub:
        r = _publish(retrieval_out["out"] / "d_rerank", "--endpoint", hub.url)
    assert r.exit_code == 2
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1 and "HTTP 401" in r.stderr
    assert TOKEN not in r.stdout + r.stderr
    assert 1 <= len(hub.requests) <= 3 and hub.state.commits == []
    assert retrieval_fixture.snapshot(retrieval_out["root"]) == before


def test_connection_refused_is_one_line(retrieval_out, hub_env):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = _publish(retrieval_out["out"] / "d_rerank", "--endpoint", f"http://127.0.0.1:{port}")
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1 and "cannot reach the Hub" in r.stderr and "ConnectError" in r.stderr


def test_missing_token_and_offline_mode_fail_before_any_request(
    retrieval_out, hub_env, monkeypatch, tmp_path
):
    from huggingface_hub import constants

    with FakeHub(max_requests=MAX_REQUESTS) as hub:
        monkeypatch.delenv("HF_TOKEN")
        monkeypatch.setattr(constants, "HF_TOKEN_PATH", str(tmp_path / "no-token"))
        no_token = _publish(retrieval_out["out"] / "d_rerank", "--endpoint", hub.url)
        monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
        offline = _publish(retrieval_out["out"] / "d_rerank", "--endpoint", hub.url)
    assert no_token.exit_code == 2 and "HF_TOKEN" in no_token.stderr
    assert offline.exit_code == 2 and "HF_HUB_OFFLINE" in offline.stderr
    assert hub.requests == []


@pytest.mark.parametrize("repo_id", ["noslash", "a/b/c", "/x"])
def test_bad_repo_id(retrieval_out, repo_id):
    r = invoke("publish", str(retrieval_out["out"] / "d_rerank"), "--repo-id", repo_id, "--dry-run")
    assert r.exit_code == 2 and "--repo-id" in r.stderr
