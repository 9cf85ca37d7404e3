"""A local root with bad metadata: one DataError line naming the file and the field, no Hub call."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from _helpers import invoke

from hsr_curate.data import make_synthetic_dataset, open_dataset
from hsr_curate.errors import DataError


@pytest.fixture(scope="module")
def lowdim_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("validate") / "lowdim"
    return make_synthetic_dataset(root, n_episodes=3, length=[5, 7, 9], image_shape=None)


@pytest.fixture()
def copy(lowdim_root, tmp_path):
    """``copy(**fields)``: a private copy of ``lowdim_root`` with info.json fields replaced."""

    def make(**fields) -> Path:
        root = tmp_path / "ds"
        shutil.copytree(lowdim_root, root)
        f = root / "meta" / "info.json"
        info = json.loads(f.read_text())
        for k, v in fields.items():
            if k == "action_shape":
                info["features"]["action"]["shape"] = v
            else:
                info[k] = v
        f.write_text(json.dumps(info))
        return root

    return make


@pytest.fixture()
def no_hub(monkeypatch):
    """Fail the test if lerobot falls back to the Hub (it does when a metadata file is missing)."""
    from lerobot.datasets import dataset_metadata

    def refuse(*a, **k):
        raise AssertionError("lerobot asked the Hub about a local root")

    monkeypatch.setattr(dataset_metadata, "get_safe_version", refuse)
    monkeypatch.setattr(dataset_metadata.LeRobotDatasetMetadata, "_pull_from_repo", refuse)


def one_error_line(*args: str) -> str:
    r = invoke(*args)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    return lines[0]


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"fps": "abc"}, "field 'fps' must be a positive number (got 'abc')"),
        ({"fps": 0}, "field 'fps' must be a positive number (got 0)"),
        ({"codebase_version": 3}, "field 'codebase_version' must be a version like 'v3.0' (got 3)"),
        ({"features": []}, "field 'features' must be a non-empty object (got [])"),
        ({"action_shape": [7, "x"]}, "field 'features.action.shape' must be a list of positive integers"),
        (
            {"action_shape": None},
            "field 'features.action.shape' must be a list of positive integers (got None)",
        ),
        ({"total_frames": "21"}, "field 'total_frames' must be a non-negative integer (got '21')"),
        ({"total_episodes": True}, "field 'total_episodes' must be a non-negative integer (got True)"),
    ],
)
def test_bad_info_field_is_named(copy, no_hub, fields, message):
    root = copy(**fields)
    with pytest.raises(DataError) as e:
        open_dataset(root)
    assert str(e.value).startswith(f"{root}/meta/info.json: {message}")


def test_bad_fps_in_cli_is_one_line(copy):
    root = copy(fps="abc")
    line = one_error_line("info", str(root))
    assert line == f"error: {root}/meta/info.json: field 'fps' must be a positive number (got 'abc')"


def test_old_codebase_version_names_the_conversion_script(copy, no_hub):
    root = copy(codebase_version="v2.1")
    line = one_error_line("info", str(root))
    assert line.startswith(
        f"error: {root}/meta/info.json: field 'codebase_version' is 'v2.1'; this tool reads LeRobot v3.0 "
        "datasets (convert with lerobot's convert_dataset_v21_to_v30 script"
    )
    assert "python -m lerobot.scripts.convert_dataset_v21_to_v30" in line and f"--root={root}" in line


@pytest.mark.parametrize(
    "rel, want",
    [
        ("meta/episodes", "meta/episodes/*.parquet"),
        ("meta/tasks.parquet", "meta/tasks.parquet"),
    ],
)
def test_missing_metadata_or_data_is_named_without_the_hub(copy, no_hub, rel, want):
    root = copy()
    p = root / rel
    shutil.rmtree(p) if p.is_dir() else p.unlink()
    with pytest.raises(DataError) as e:
        open_dataset(root)
    assert str(e.value) == f"{p}: missing (a LeRobot v3 dataset has {want})"


def test_empty_episodes_dir_is_named(copy, no_hub):
    root = copy()
    for f in (root / "meta" / "episodes").rglob("*.parquet"):
        f.unlink()
    with pytest.raises(DataError, match=r"meta/episodes: has no parquet file \(a LeRobot v3 dataset"):
        open_dataset(root)


def test_declared_shape_differs_from_the_data(copy, tmp_path):
    """info.json says action is [3], the data holds 7 values: every verb refuses it, via open_dataset."""
    root = copy(action_shape=[3])
    want = (
        f"{root}/meta/info.json: feature 'action' has shape [3] but "
        f"{root}/data/chunk-000/file-000.parquet holds shape [7] per frame"
    )
    with pytest.raises(DataError) as e:
        open_dataset(root)
    assert str(e.value) == want
    assert one_error_line("info", str(root)) == f"error: {want}"
    train = (
        "train",
        "--mode",
        "bc",
        "--target",
        str(root),
        "--out",
        str(tmp_path / "run"),
        "--obs",
        "lowdim",
    )
    assert one_error_line(*train) == f"error: {want}"
    assert not (tmp_path / "run").exists()


def test_total_episodes_differs_from_meta_episodes(copy, no_hub):
    root = copy(total_episodes=999)
    line = one_error_line("info", str(root))
    assert (
        line
        == f"error: {root}/meta/info.json: field 'total_episodes' is 999 but meta/episodes has 3 episodes"
    )


def test_total_frames_differs_from_episode_lengths(copy):
    root = copy(total_frames=22)
    with pytest.raises(DataError) as e:
        open_dataset(root)
    assert (
        str(e.value)
        == f"{root}/meta/info.json: field 'total_frames' is 22 but meta/episodes lengths sum to 21"
    )


def test_valid_datasets_open(lowdim_root, img_root, vid_root, no_hub):
    """The checks pass on what lerobot writes: low-dim only, image and video features."""
    assert open_dataset(lowdim_root).num_episodes == 3
    assert open_dataset(img_root).num_frames == 12 + 20 + 9 + 15 + 11
    assert open_dataset(vid_root).video_keys


def test_a_metadata_only_root_opens_without_the_hub(copy, no_hub):
    """No data/: a Hub prior's metadata, whose frames the engine reads from hf:// URLs."""
    root = copy()
    shutil.rmtree(root / "data")
    assert open_dataset(root).num_episodes > 0


def test_the_format_version_is_lerobots():
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    from hsr_curate.data import validate

    assert validate.CODEBASE_VERSION == CODEBASE_VERSION


def test_the_reports_reader_makes_the_same_info_checks(copy):
    """The report opens datasets without lerobot (report/lite.py); a bad info.json is the same line."""
    from hsr_curate.report.lite import LiteDataset

    root = copy(fps="abc")
    with pytest.raises(DataError) as e:
        LiteDataset(root)
    assert str(e.value) == f"{root}/meta/info.json: field 'fps' must be a positive number (got 'abc')"
