"""A local root with bad metadata: one DataError line naming the file and the field, no Hub call."""

from __future__ import annotations

import json
import re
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


def _rewrite(root: Path, rel: str, edit) -> Path:
    """Rewrite the parquet file ``rel`` of ``root`` through ``edit(DataFrame) -> DataFrame``."""
    import pandas as pd

    f = next(iter(sorted(root.glob(rel))))
    edit(pd.read_parquet(f)).to_parquet(f, index=False)
    return f


def _episode_meta(df):
    """Episode 1's global range shifted by 2 frames (its length unchanged)."""
    df = df.copy()
    df.loc[df["episode_index"] == 1, ["dataset_from_index", "dataset_to_index"]] += 2
    return df


def _nan_action(df):
    df = df.copy()
    df.at[6, "action"] = [float("nan")] * 7  # episode 1, frame 1
    return df


def _ragged(df):
    """Rows 3 and 4 of 8 and 6 values: the same number of values in all, so a reshape would pass
    (and the first row, which opening checks, is as declared)."""
    df = df.copy()
    a0, a1 = list(df.at[3, "action"]), list(df.at[4, "action"])
    df["action"] = df["action"].astype(object)
    df.at[3, "action"], df.at[4, "action"] = [*a0, a1[0]], a1[1:]
    return df


@pytest.mark.parametrize(
    ("rel", "edit", "opening", "message"),
    [
        ("meta/episodes/*/*.parquet", _episode_meta, True,
         "episode 1: field 'dataset_from_index' is 7, but the episodes before it end at frame 5"),
        ("meta/episodes/*/*.parquet", lambda df: df.assign(episode_index=[0, 1, 1]), True,
         "meta/episodes: field 'episode_index': episode 1 is listed twice"),
        ("data/*/*.parquet", lambda df: df.drop(columns=["action"]), True,
         "column 'action' missing (meta/info.json declares feature 'action')"),
        ("data/*/*.parquet", lambda df: df.iloc[:-2], True,
         "meta/info.json: field 'total_frames' is 21 but the data files hold 19 rows"),
        ("data/*/*.parquet", lambda df: df.assign(episode_index=df["episode_index"] + 100), False,
         "file-000.parquet: rows with episode_index 100, which meta/episodes does not list"),
        ("data/*/*.parquet", _nan_action, False, "column 'action' holds NaN or inf (episode 1, frame 1)"),
        ("data/*/*.parquet", _ragged, False, "column 'action' has rows of 6 to 8 values"),
    ],
)  # fmt: skip
def test_data_that_disagrees_with_itself_is_refused_naming_file_and_field(copy, rel, edit, opening, message):
    """Before, each of these was read without a word (exit 0) into wrong frames: a neighbour's frames
    copied into a subset, NaN behaviour scores, a declared column missing from copies, rows shifted by
    a reshape, or a rerank stage silently empty. Checked when the dataset opens (its metadata and the
    data files' footers) or when frames are read (the values)."""
    from hsr_curate.train.data import load_frames

    root = copy()
    _rewrite(root, rel, edit)
    with pytest.raises(DataError, match=re.escape(message)) as e:
        load_frames(open_dataset(root), use_images=False) if not opening else open_dataset(root)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(root))
    if opening:
        return
    with pytest.raises(DataError, match=re.escape(message)):  # the streamed read too (rerank, BR, ...)
        for _ in open_dataset(root).iter_lowdim():
            pass


def test_a_frame_whose_task_index_is_not_in_tasks_parquet_is_refused(copy):
    from hsr_curate.train.data import load_frames

    root = copy()
    _rewrite(
        root, "data/*/*.parquet", lambda df: df.assign(task_index=df["task_index"].where(df.index < 6, 7))
    )
    with pytest.raises(DataError, match=re.escape("meta/tasks.parquet: no task with task_index 7")):
        load_frames(open_dataset(root), use_images=False)


def test_an_episode_without_frames_is_refused(copy):
    """A 0-frame episode (lengths still summing to total_frames): before, score failed on a KeyError."""
    root = copy()

    def empty_first(df):
        df = df.copy()
        df.loc[df["episode_index"] == 1, "length"] += int(df.loc[df["episode_index"] == 0, "length"].iloc[0])
        df.loc[df["episode_index"] == 0, "length"] = 0
        return df

    _rewrite(root, "meta/episodes/*/*.parquet", empty_first)
    with pytest.raises(DataError, match=re.escape("meta/episodes: episode 0: field 'length' is 0")):
        open_dataset(root)
