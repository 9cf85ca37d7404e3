"""No silent wrong answers, one clear line per mistake (issue #14, items 6, 8, 9, 10, 11).

Most checks run the CLI in-process (:func:`_helpers.invoke`); the ones about what a
fresh process prints (library log lines, the OpenGL backend picked before ``import mujoco``) run
the console script in a subprocess.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _helpers import invoke

CLI = str(Path(sys.executable).with_name("hsr-curate"))
TASKS = ("pick up the red block", "open the drawer", "turn on the stove", "push the mug to the left")


def _run(*args: str, env: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    base = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "HF_HUB_OFFLINE": "1"}
    base.pop("HSR_CURATE_DEBUG", None)
    return subprocess.run([CLI, *args], capture_output=True, text=True, env=env or base, cwd=cwd, timeout=600)


def _one_error_line(stderr: str, *needles: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-3000:]
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict[str, Path]:
    from hsr_curate.config import ClusterConfig
    from hsr_curate.data import make_synthetic_dataset
    from hsr_curate.skills.stage import run_cluster

    root = tmp_path_factory.mktemp("errors")
    d = {
        "prior": make_synthetic_dataset(
            root / "prior", n_episodes=8, length=12, tasks=TASKS, image_shape=None
        ),
        "other": make_synthetic_dataset(
            root / "other", n_episodes=8, length=12, tasks=TASKS[::-1], image_shape=None
        ),
        "target": make_synthetic_dataset(
            root / "target", n_episodes=2, length=10, tasks=(TASKS[1],), image_shape=None
        ),
        "fps10": make_synthetic_dataset(
            root / "fps10", n_episodes=2, length=10, tasks=(TASKS[1],), image_shape=None, fps=10
        ),
    }
    d["skills"] = root / "skills"
    run_cluster(d["prior"], d["skills"], ClusterConfig(k=2))
    return d


# ---- item 6: score never takes (and overwrites) another prior's skills ---------------------------
def test_score_refuses_skills_of_another_prior(data, tmp_path):
    skills = tmp_path / "skills"
    shutil.copytree(data["skills"], skills)
    before = (skills / "skills.json").read_bytes()
    res = invoke("score", str(data["other"]), "--skills", str(skills), "--steps", "3")
    assert res.exit_code == 2
    _one_error_line(res.stderr, "source.fingerprint", "skills.json")
    assert (skills / "skills.json").read_bytes() == before and not (skills / "score.json").exists()
    assert not (tmp_path / "skills-scored").exists()


# ---- item 8: train applies retrieve's fps check --------------------------------------------------
def test_train_refuses_an_fps_mismatch(data, tmp_path):
    retrieved = tmp_path / "retrieved"
    shutil.copytree(data["prior"], retrieved / "d_lang")
    args = ["--target", str(data["fps10"]), "--retrieved", str(retrieved), "--out", str(tmp_path / "run")]
    res = invoke("train", *args, "--pretrain-steps", "1", "--finetune-steps", "1")
    assert res.exit_code == 2
    _one_error_line(res.stderr, "fps 10", "20", "d_lang")
    assert not (tmp_path / "run").exists()


# ---- item 9: numbers are validated into one config line ------------------------------------------
@pytest.mark.parametrize(
    "args, flag",
    [
        (["score", "PRIOR", "--skills", "SKILLS", "--steps", "-5"], "--steps"),
        (["score", "PRIOR", "--skills", "SKILLS", "--alpha", "-1"], "--alpha"),
        (["score", "PRIOR", "--skills", "SKILLS", "--beta", "-0.5"], "--beta"),
        (
            ["train", "--target", "TARGET", "--mode", "bc", "--out", "OUT", "--pretrain-steps", "-5"],
            "--pretrain-steps",
        ),
        (
            ["train", "--target", "TARGET", "--mode", "bc", "--out", "OUT", "--batch-size", "0"],
            "--batch-size",
        ),
        (
            [
                "sim",
                "generate",
                "--suite",
                "targets",
                "--episodes-per-task",
                "1",
                "--out",
                "OUT",
                "--image-size",
                "0",
            ],
            "--image-size",
        ),
    ],
    ids=["score-steps", "alpha", "beta", "pretrain-steps", "batch-size", "image-size"],
)
def test_bad_numbers_are_one_config_line(data, tmp_path, args, flag):
    sub = {
        "PRIOR": data["prior"],
        "SKILLS": data["skills"],
        "TARGET": data["target"],
        "OUT": tmp_path / "out",
    }
    res = invoke(*[str(sub.get(a, a)) for a in args])
    assert res.exit_code == 2
    _one_error_line(res.stderr, flag)
    assert not (tmp_path / "out").exists()


# ---- item 10: the sim verbs render on a headless machine as typed --------------------------------
def _no_gl_env() -> dict[str, str]:
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "HF_HUB_OFFLINE": "1"}
    for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "HSR_CURATE_DEBUG"):
        env.pop(k, None)
    return env


def test_sim_show_works_without_mujoco_gl(tmp_path):
    r = _run("sim", "show", "--task", "white_mug_in_microwave_and_close", "--image-size", "32",
             "--frames", "2", "--out", str(tmp_path / "s.png"), env=_no_gl_env())  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "s.png").stat().st_size > 0


def test_a_gl_failure_names_mujoco_gl(tmp_path):
    env = {**_no_gl_env(), "MUJOCO_GL": "glfw"}  # GLFW without a display cannot work
    r = _run("sim", "show", "--task", "white_mug_in_microwave_and_close", "--image-size", "32",
             "--out", str(tmp_path / "s.png"), env=env)  # fmt: skip
    assert r.returncode == 2
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")][-1]
    assert "MUJOCO_GL=glfw" in line and "MUJOCO_GL=egl" in line


# ---- item 11: error messages ---------------------------------------------------------------------
def test_truncated_data_parquet_names_the_file(data, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(data["prior"], bad)
    f = sorted((bad / "data").rglob("*.parquet"))[0]
    f.write_bytes(f.read_bytes()[:200])
    res = invoke("retrieve", "--prior", str(bad), "--target", str(data["target"]), "--method", "all",
                 "--out", str(tmp_path / "out"))  # fmt: skip
    assert res.exit_code == 2
    _one_error_line(res.stderr, str(f), "parquet")


def test_library_error_logs_do_not_precede_the_message(data, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(data["prior"], bad)
    f = sorted((bad / "meta" / "episodes").rglob("*.parquet"))[0]
    f.write_bytes(f.read_bytes()[:200])
    r = _run("info", str(bad))
    assert r.returncode == 2
    _one_error_line(r.stderr, str(f))


def test_k_abc_is_a_usage_error(data, tmp_path):
    res = invoke("cluster", str(data["prior"]), "--k", "abc", "--out", str(tmp_path / "s"))
    assert res.exit_code == 2
    assert "--k" in res.stderr and "BadParameter" not in res.stderr and "--debug" not in res.stderr


def test_debug_keeps_the_exit_code(tmp_path):
    res = invoke("--debug", "info", str(tmp_path / "nonexist"))
    assert res.exit_code == 2
    assert "Traceback" in res.stderr and res.stderr.strip().splitlines()[-1].startswith("error: ")


def test_empty_task_strings_are_blamed_on_the_prior(data, tmp_path):
    from hsr_curate.data import make_synthetic_dataset

    blank = make_synthetic_dataset(tmp_path / "blank", n_episodes=3, length=8, tasks=(" ",), image_shape=None)
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps({"chosen": {"subtasks": [{"instruction": "open the drawer"}]}}))
    res = invoke("retrieve", "--prior", str(blank), "--target", str(data["target"]), "--plan", str(plan),
                 "--method", "hsr", "--out", str(tmp_path / "out"))  # fmt: skip
    assert res.exit_code == 2
    line = _one_error_line(res.stderr, "meta/episodes", "empty task string", "'tasks'")
    assert "--plan" not in line


def test_missing_local_path_is_not_just_a_hub_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = invoke("info", "bad/nonexist")
    assert res.exit_code == 2
    _one_error_line(res.stderr, "bad/nonexist: no such directory; as a Hub id:")
