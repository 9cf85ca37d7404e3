"""Bad input gives one clear DataError and leaves nothing on disk."""

from __future__ import annotations

import pytest

from hsr_curate.data import Segment, merge_datasets, open_dataset, write_episodes, write_segments
from hsr_curate.data import writer as writer_mod
from hsr_curate.errors import DataError, HsrError


def test_nonexistent_root(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        open_dataset(tmp_path / "nope")


def test_root_that_is_not_a_lerobot_dataset(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "data.csv").write_text("a,b\n")
    with pytest.raises(DataError, match="not a LeRobot dataset"):
        open_dataset(tmp_path / "junk")


def test_missing_mapped_feature(img_root):
    src = open_dataset(img_root, mapping={"state": "observation.joints", "action": "action"})
    with pytest.raises(DataError, match="observation.joints"):
        src.read_lowdim(["state"])


def test_merge_fps_mismatch(img, fps10_root, tmp_path, leftovers):
    with pytest.raises(DataError, match="fps differ") as e:
        merge_datasets([img, open_dataset(fps10_root)], tmp_path / "m")
    assert str(img.root) in str(e.value) and str(fps10_root) in str(e.value)
    assert leftovers(tmp_path, "m") == []


def test_merge_action_dim_mismatch(img, act6_root, tmp_path, leftovers):
    with pytest.raises(DataError, match=r"feature 'action' shape differs \(\(7,\) vs \(6,\)\)"):
        merge_datasets([(img, [Segment(0, 0, 2)]), (open_dataset(act6_root), None)], tmp_path / "m")
    assert leftovers(tmp_path, "m") == []


def test_merge_image_vs_video(img, vid, tmp_path):
    with pytest.raises(DataError, match="cannot merge"):
        merge_datasets([img, vid], tmp_path / "m")


@pytest.mark.parametrize(
    "call",
    [
        lambda s, o: write_segments(s, [], o),
        lambda s, o: write_episodes(s, [], o),
        lambda s, o: merge_datasets([(s, [])], o),
        lambda s, o: merge_datasets([], o),
    ],
    ids=["segments", "episodes", "merge-empty-source", "merge-no-source"],
)
def test_empty_selection(img, tmp_path, leftovers, call):
    with pytest.raises(DataError, match="empty selection|nothing to merge"):
        call(img, tmp_path / "out")
    assert leftovers(tmp_path, "out") == []


@pytest.mark.parametrize(
    "seg, msg",
    [
        (Segment(9, 0, 2), "episode 9 not in dataset"),
        (Segment(0, 5, 40), r"outside episode 0 \(length 12\)"),
        (Segment(0, 4, 4), "outside episode 0"),
        (Segment(0, -1, 3), "outside episode 0"),
    ],
)
def test_bad_segment(img, tmp_path, leftovers, seg, msg):
    with pytest.raises(DataError, match=msg):
        write_segments(img, [Segment(1, 0, 3), seg], tmp_path / "out")
    assert leftovers(tmp_path, "out") == []


def test_unknown_episode(img, tmp_path, leftovers):
    with pytest.raises(DataError, match=r"episodes \[7\] not in dataset"):
        write_episodes(img, [0, 7], tmp_path / "out")
    assert leftovers(tmp_path, "out") == []


def test_refuses_to_overwrite(img, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(HsrError, match="exists"):
        write_segments(img, [Segment(0, 0, 2)], out)
    assert (out / "keep.txt").read_text() == "mine"


def test_bad_extra_meta(img, tmp_path, leftovers):
    with pytest.raises(DataError, match="extra_meta: 'info.json'"):
        write_segments(img, [Segment(0, 0, 2)], tmp_path / "out", extra_meta={"info.json": {}})
    with pytest.raises(DataError, match="not JSON-serialisable"):
        write_segments(
            img, [Segment(0, 0, 2)], tmp_path / "out", extra_meta={"p": {"x": float("nan"), 1j: 2}}
        )
    assert leftovers(tmp_path, "out") == []


def test_failure_midway_leaves_nothing(img, tmp_path, leftovers, monkeypatch):
    calls = {"n": 0}
    real = writer_mod.batch_stats

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("disk on fire")
        return real(*args, **kwargs)

    monkeypatch.setattr(writer_mod, "batch_stats", flaky)
    monkeypatch.setattr(writer_mod, "_BATCH_FRAMES", 3)  # one segment per batch: fail in the second
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_segments(img, [Segment(0, 0, 3), Segment(1, 0, 3)], tmp_path / "out")
    assert leftovers(tmp_path, "out") == []


def test_a_frame_whose_task_is_not_in_tasks_parquet_is_refused_naming_the_file(tmp_path):
    """Episode 0's task dropped from tasks.parquet (its index still inside the table's range):
    before, an IndexError with no file named."""
    import pandas as pd

    from hsr_curate.data import make_synthetic_dataset

    root = make_synthetic_dataset(tmp_path / "ds", n_episodes=3, length=5, image_shape=None)
    f = root / "meta" / "tasks.parquet"
    tasks = pd.read_parquet(f)
    tasks[tasks["task_index"] != 0].to_parquet(f)
    with pytest.raises(DataError, match=r"meta/tasks\.parquet: no task with task_index 0") as e:
        write_episodes(open_dataset(root), [0], tmp_path / "out")
    assert str(e.value).startswith(str(root)) and not (tmp_path / "out").exists()
