"""Publish a retrieved subset to the Hugging Face Hub with a full-provenance dataset card."""

from hsr_curate.publish.cards import render_card, validate_card
from hsr_curate.publish.hub import UploadPlan, plan_upload, publish, push
from hsr_curate.publish.provenance import Provenance, histogram_png, load_provenance

__all__ = [
    "Provenance",
    "UploadPlan",
    "histogram_png",
    "load_provenance",
    "plan_upload",
    "publish",
    "push",
    "render_card",
    "validate_card",
]
