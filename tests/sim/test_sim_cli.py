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
    # an unknown task names no flag generate does not have (it spells it --tasks, eval --task)
    r = invoke(*args[:-1], str(tmp_path / "other"), "--tasks", "no_such_task")
    assert r.exit_code == 2 and "--task" not in r.stderr, r.stderr
    assert "no task 'no_such_task' in suite 'targets'" in r.stderr and not (tmp_path / "other").exists()


def test_generate_and_eval_read_their_config_sections(tmp_path: Path):
    """``--config`` run.yaml: sim generate reads section 'generate', sim eval section 'eval'; a
    flag still wins over the file, and a bad value names the file and field."""
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        "generate: {suite: targets, episodes_per_task: 2, tasks: [stove_on_and_pot_on_stove], "
        "cameras: none}\n"
        "eval: {suite: targets, tasks: [white_mug_in_microwave_and_close], episodes: 3, seeds: [4]}\n"
    )
    out = tmp_path / "ds"
    gen = ("sim", "generate", "--config", str(cfg))
    r = invoke(*gen, "--episodes-per-task", "1", "--out", str(out), "--json")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["n_episodes"] == 1 and res["n_tasks"] == 1  # the flag over the file's 2
    info = json.loads((out / "meta" / "info.json").read_text())
    assert not any(k.startswith("observation.images") for k in info["features"])  # cameras: none
    r = invoke("sim", "eval", "--config", str(cfg), "--policy", "noop", "--json")
    assert r.exit_code == 0, r.stderr
    (row,) = json.loads(r.stdout)["results"]
    assert (row["task"], row["seed"], row["episodes"]) == ("white_mug_in_microwave_and_close", 4, 3)
    cfg.write_text("generate: {cameras: some}\n")
    r = invoke("sim", "generate", "--config", str(cfg), "--out", str(tmp_path / "bad"))
    assert r.exit_code == 2 and "cameras" in r.stderr and not (tmp_path / "bad").exists()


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
