"""`hsr-curate sim` verbs, in-process: tasks, generate, show, eval (expert / noop / checkpoints)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from _helpers import invoke
from PIL import Image

from hsr_curate.sim.policy import load_policy


def test_tasks_json():
    r = invoke("sim", "tasks", "--suite", "targets", "--json")
    assert r.exit_code == 0, r.stderr
    tasks = json.loads(r.stdout)
    assert len(tasks) >= 8 and all(len(t["skills"]) >= 2 for t in tasks)


def test_generate_cli(tmp_path: Path):
    out = tmp_path / "ds"
    args = ("sim", "generate", "--suite", "targets", "--episodes-per-task", "1", "--out", str(out))
    r = invoke(*args, "--tasks", "stove_on_and_pot_on_stove", "--image-size", "32", "--json")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["n_episodes"] == 1 and res["retries"] == 0 and (out / "meta" / "hsr_sim.json").exists()
    r = invoke(*args, "--tasks", "stove_on_and_pot_on_stove")
    assert r.exit_code == 2 and "exists" in r.stderr


def test_show_cli(tmp_path: Path):
    png = tmp_path / "task.png"
    r = invoke("sim", "show", "--suite", "targets", "--task", "stove_on_and_pot_on_stove", "--out", str(png))
    assert r.exit_code == 0, r.stderr
    img = np.asarray(Image.open(png))
    assert img.shape[0] > 128 and img.shape[1] > 6 * 128 and img.std() > 20


def test_eval_cli_expert_and_noop():
    base = ("sim", "eval", "--suite", "targets", "--task", "white_mug_in_microwave_and_close", "--json")
    r = invoke(*base, "--policy", "expert", "--episodes", "2", "--seeds", "0,1", "--image-size", "32")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["mean"] == 1.0 and len(res["results"]) == 2
    r = invoke(*base, "--policy", "noop", "--episodes", "1", "--seeds", "0", "--image-size", "32")
    assert r.exit_code == 0 and json.loads(r.stdout)["mean"] == 0.0


def test_load_policy_errors(tmp_path: Path):
    r = invoke("sim", "eval", "--policy", str(tmp_path), "--episodes", "1")
    assert r.exit_code == 2 and "policy.json" in r.stderr
    (tmp_path / "policy.json").write_text(json.dumps({"type": "mystery"}))
    r = invoke("sim", "eval", "--policy", str(tmp_path), "--episodes", "1")
    assert r.exit_code == 2 and "'type'" in r.stderr
    try:
        load_policy(tmp_path)
    except Exception as e:  # noqa: BLE001
        assert "mystery" in str(e)
