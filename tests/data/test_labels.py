"""Feature mappings with instruction variants and a success flag; per-episode labels."""

from __future__ import annotations

import re

import pytest
import yaml

from hsr_curate.data import open_dataset
from hsr_curate.data.mapping import PRESETS, FeatureMapping, load_mapping, split_keys
from hsr_curate.data.synthetic import droid_features
from hsr_curate.errors import ConfigError, DataError


def _features(names: dict[str, str]) -> dict[str, dict]:
    return {k: {"dtype": d, "shape": [1]} for k, d in names.items()}


def test_auto_detection_prefers_the_preset_whose_keys_all_exist():
    droid = {k: dict(v, shape=list(v["shape"])) for k, v in droid_features().items()}
    assert load_mapping(None, droid).name == "droid"
    libero = _features({"observation.state": "float32", "action": "float32"})
    assert load_mapping(None, libero).name == "libero"  # state/action only: the first preset


def test_presets_are_joint_or_cartesian_in_both_state_and_action():
    assert PRESETS["droid"]["state"] == "observation.state" and PRESETS["droid"]["action"] == "action"
    cart = PRESETS["droid_cartesian"]
    assert all("cartesian" in k or "gripper" in k for k in [*cart["state"], *cart["action"]])


def test_soft_preset_keys_and_strict_overrides():
    feats = _features({"observation.state": "float32", "action": "float32", "language_instruction": "string"})
    m = load_mapping("droid")
    assert m.instruction_keys(feats, "x") == ["language_instruction"]  # the other two: skipped
    assert m.success_key(feats, [], "x") is None  # the preset's flag is absent: no flag
    strict = m.with_overrides(instruction_keys=["language_instruction", "caption"], success_key="ok")
    with pytest.raises(DataError, match="instruction key 'caption'"):
        strict.instruction_keys(feats, "x")
    with pytest.raises(DataError, match="success key 'ok'"):
        strict.success_key(feats, [], "x")
    assert strict.success_key(feats, ["episode_index", "ok"], "x") == "ok"  # a meta/episodes column
    bad = FeatureMapping("m", {"instruction": ["observation.state"]})
    with pytest.raises(DataError, match="not string"):
        bad.instruction_keys(feats, "x")
    assert load_mapping(None).instruction_keys({}, "x") == ["task"]


def test_split_keys():
    assert split_keys("a, b,c") == ["a", "b", "c"] and split_keys(["a,b", "c"]) == ["a", "b", "c"]
    assert split_keys(None) is None
    with pytest.raises(ConfigError):
        split_keys(" , ")


def test_a_mapping_file_with_bad_yaml_is_one_line_naming_file_line_and_column(tmp_path):
    f = tmp_path / "map2.yaml"
    f.write_text("state: [observation.state\naction: action\n")  # unclosed flow sequence
    with pytest.raises(ConfigError) as e:
        load_mapping(str(f))
    msg = str(e.value)
    assert msg.startswith(f"{f}: not valid YAML (line ") and "column" in msg and "\n" not in msg, msg
    assert load_mapping(str(_ok_mapping(tmp_path))).get("state") == ["observation.state"]


def _ok_mapping(tmp_path):
    f = tmp_path / "ok.yaml"
    f.write_text("state: observation.state\naction: action\n")
    return f


def test_labels_of_a_libero_layout_dataset(img_root):
    src = open_dataset(img_root)
    lab = src.labels
    assert lab.instruction_keys == ["task"] and lab.success_key is None
    assert lab.table["variants"].map(len).eq(1).all() and lab.table["success"].all()
    assert lab.counts()["failed"] is None and lab.counts()["without_instruction"] == 0
    assert [v[0] for v in lab.table["variants"]] == src.episodes["task"].tolist()


OK = "state: observation.state\naction: action\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # misspelt names: before, the mapping loaded and the run had no success filter / used `task`
        (OK + "sucess: is_episode_successful\n", "unknown canonical name 'sucess'"),
        (OK + "instuction: language_instruction\n", "unknown canonical name 'instuction'"),
        (OK + "images.: observation.images.front\n", "unknown canonical name 'images.'"),
        ("state: observation.state\naction: 7\n", "'action' must be a dataset key or a list of keys (got 7)"),
        (OK + "success: [a, b]\n", "'success' must be one dataset key"),
        ("state: []\naction: action\n", "'state' must be a dataset key or a list of keys"),
    ],
)  # fmt: skip
def test_a_mapping_names_only_canonical_names_with_keys(tmp_path, text, message):
    f = tmp_path / "my_mapping.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(message)) as e:
        load_mapping(str(f))
    assert str(e.value).startswith(f"{f}: ") and "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=re.escape(message)):  # the same rule for a dict (Python API)
        load_mapping(yaml.safe_load(text))
    ok = load_mapping({"state": ["a", "b"], "action": "action", "images.front": "cam", "success": "ok"})
    assert ok.get("state") == ["a", "b"] and ok.image_names == ["images.front"]
