"""The CLI skeleton and `hsr-curate info` on datasets lerobot itself writes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _helpers import invoke

from hsr_curate.data import make_synthetic_dataset, open_dataset


def run_cli(*args: str):
    r = invoke(*args)
    r.returncode = r.exit_code  # the subprocess spelling, so the assertions read the same
    return r


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("info") / "tiny"
    return make_synthetic_dataset(
        root, n_episodes=3, length=[5, 7, 9], tasks=("open the drawer", "push the can")
    )


def test_console_script_version_and_help():
    """The real console script, in a subprocess (the rest of the file runs in-process)."""
    exe = Path(sys.executable).parent / "hsr-curate"
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("hsr-curate ")
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "info" in r.stdout


def test_cli_startup_imports_no_heavy_library():
    """``--help``, ``--version`` and a bad flag answer without torch, pandas, lerobot or mujoco:
    the verbs import them inside the command that needs them (each costs seconds at startup)."""
    code = (
        "import sys, typer; from hsr_curate.cli import app; typer.main.get_command(app); "
        "print(','.join(m for m in ('torch', 'pandas', 'lerobot', 'mujoco', 'sklearn') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"importing the CLI loads {r.stdout.strip()}"


def test_info_text_and_json(tiny: Path):
    r = run_cli("info", str(tiny))
    assert r.returncode == 0, r.stderr
    assert "3 episodes" in r.stdout and "21 frames" in r.stdout and "observation.state" in r.stdout
    r = run_cli("info", str(tiny), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["episodes"] == 3 and d["frames"] == 21 and d["fps"] == 20 and d["tasks"] == 2
    assert d["codebase_version"] == "v3.0" and d["robot_type"] == "synthetic"
    assert d["features"]["action"] == {"dtype": "float32", "shape": [7]}
    assert d["features"]["observation.images.image"]["dtype"] == "image"
    assert d["episode_length"] == {"min": 5, "mean": 7.0, "max": 9}


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda p: p / "missing", "does not exist"),
        (lambda p: p, "not a LeRobot dataset"),
    ],
)
def test_info_bad_input_one_line(tmp_path: Path, make, needle: str):
    r = run_cli("info", str(make(tmp_path)))
    assert r.returncode == 2
    lines = [x for x in r.stderr.strip().splitlines() if x]
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in r.stderr


def test_episode_table_and_columnar_read(tiny: Path):
    src = open_dataset(tiny)
    eps = src.episodes
    assert eps["episode_index"].tolist() == [0, 1, 2]
    assert eps["length"].tolist() == [5, 7, 9]
    assert eps["from_index"].tolist() == [0, 5, 12] and eps["to_index"].tolist() == [5, 12, 21]
    assert eps["task"].tolist() == ["open the drawer", "push the can", "open the drawer"]
    d = src.read_lowdim(["state", "action"], episodes=[1])
    assert d["state"].shape == (7, 8) and d["action"].shape == (7, 7)
    assert d["index"].tolist() == list(range(5, 12)) and d["frame_index"].tolist() == list(range(7))
    full = src.lerobot()
    assert abs(float(full[5]["action"][0]) - float(d["action"][0, 0])) < 1e-6
    batches = list(src.iter_lowdim(["action"], batch_frames=4))
    assert sum(len(b["action"]) for b in batches) == 21 and max(len(b["action"]) for b in batches) <= 4


def test_missing_mapped_feature_is_clear(tiny: Path):
    from hsr_curate.errors import DataError

    src = open_dataset(tiny, mapping={"state": "observation.state", "action": "observation.joints"})
    with pytest.raises(DataError, match="observation.joints"):
        src.read_lowdim(["action"])
