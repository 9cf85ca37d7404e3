"""Retrieval (paper §IV-B): HSR's language + behaviour stages and the baselines, one protocol."""

from hsr_curate.retrieve.base import RetrievalContext, RetrievalMethod, Selection, TargetDemos

__all__ = ["RetrievalContext", "RetrievalMethod", "Selection", "TargetDemos"]
