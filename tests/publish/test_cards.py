"""The publish card: valid DatasetCard header, provenance fallbacks, histogram source."""

from __future__ import annotations

import json
import shutil

import pytest

from hsr_curate.errors import HsrError
from hsr_curate.publish import histogram_png, load_provenance, render_card, validate_card


def _copy_out(retrieval_out, tmp_path):
    dest = tmp_path / "out"
    shutil.copytree(retrieval_out["out"], dest)
    return dest


def test_card_header_is_a_lerobot_dataset_card(retrieval_out):
    from huggingface_hub import DatasetCard

    text = render_card(load_provenance(retrieval_out["out"] / "d_rerank"), "user/name", license="cc-by-4.0")
    data = DatasetCard(text).data.to_dict()
    assert data["license"] == "cc-by-4.0" and data["task_categories"] == ["robotics"]
    assert {"LeRobot", "hsr-curate", "hsr"} <= set(data["tags"])
    assert data["configs"] == [{"config_name": "default", "data_files": "data/*/*.parquet"}]
    assert '"codebase_version": "v3.0"' in text  # meta/info.json block, like lerobot's cards


def test_validate_card_rejects_a_header_without_lerobot_fields():
    with pytest.raises(HsrError, match="tags"):
        validate_card(
            "---\nlicense: mit\ntask_categories: [robotics]\ntags: [x]\n"
            "configs: [{config_name: default, data_files: data/*/*.parquet}]\n---\nbody\n"
        )
    with pytest.raises(HsrError, match="YAML"):
        validate_card("---\nlicense: [unclosed\n---\nbody\n")


def test_missing_plan_file_falls_back_to_subtask_texts(retrieval_out, tmp_path):
    out = _copy_out(retrieval_out, tmp_path)
    summ = json.loads((out / "retrieval.json").read_text())
    summ["plan"]["path"] = str(tmp_path / "gone" / "PLAN.json")
    (out / "retrieval.json").write_text(json.dumps(summ))
    prov = load_provenance(out / "d_rerank")
    assert [s.instruction for s in prov.plan] == ["open the drawer", "pick up the red block"]
    assert prov.plan[0].confidence is None and prov.plan_source is None
    assert "| 1 | open the drawer | — | — | — | 8 |" in render_card(prov, "user/name")


def test_existing_histogram_png_is_reused(retrieval_out, tmp_path):
    out = _copy_out(retrieval_out, tmp_path)
    (out / "report").mkdir()
    (out / "report" / "task.png").write_bytes(b"\x89PNG-from-report")
    assert histogram_png(load_provenance(out / "d_rerank")) == b"\x89PNG-from-report"
    shutil.rmtree(out / "report")
    assert histogram_png(load_provenance(out / "d_rerank")).startswith(b"\x89PNG\r\n")


def test_subset_outside_a_retrieval_output_is_refused(retrieval_out):
    with pytest.raises(HsrError, match="retrieval.json"):
        load_provenance(retrieval_out["prior"])


def test_passing_the_out_dir_itself_hints_at_the_subset(retrieval_out):
    with pytest.raises(HsrError, match="OUT_DIR/d_rerank"):
        load_provenance(retrieval_out["out"])
