"""Checks that two datasets can be used together, shared by ``retrieve`` and ``train``.

Retrieved frames are compared with (retrieve) and mixed into (train) the target's, so both stages
refuse the same mismatches with the same one-line error: state/action dimensions always, and fps
unless a feature mapping was given (then a warning: the user has said how the datasets relate).
"""

from __future__ import annotations

from pathlib import Path

from hsr_curate.console import warn
from hsr_curate.data.source import Source
from hsr_curate.errors import DataError


def check_comparable(
    other: Source, target: Source, mapping_given: bool, what: str = "the prior"
) -> list[str]:
    """``other``'s frames can be compared with / mixed into ``target``'s: same state/action dims
    (always) and fps (unless ``mapping_given``: then a warning note). Not the merge check
    (:func:`hsr_curate.data.writer.check_mergeable`), which wants identical features."""
    notes = []
    for canonical in ("state", "action"):
        dp, dt = other.dim(canonical), target.dim(canonical)
        if dp != dt:
            raise DataError(
                f"{target.root}/meta/info.json: '{canonical}' has {dt} dims "
                f"({', '.join(target.keys(canonical))}) "
                f"but {what} {other.root} has {dp} ({', '.join(other.keys(canonical))}); "
                "pass --mapping FILE.yaml that maps both to compatible features"
            )
    if other.fps != target.fps:
        msg = (
            f"{target.root}/meta/info.json: fps {target.fps} differs from {what}'s {other.fps} ({other.root})"
        )
        if not mapping_given:
            raise DataError(msg + " (actions are not comparable; pass --mapping to proceed anyway)")
        warn(msg + "; proceeding because --mapping was given")
        notes.append(msg)
    return notes


def check_retrieved(srcs: dict[str, Source], retrieved_dir: Path | None) -> list[str]:
    """``train``'s inputs: each retrieved subset against the target, as ``retrieve`` checked it.

    A retrieval run with ``--mapping`` accepted an fps mismatch (``retrieval.json`` records the
    mapping); training on it then warns instead of refusing, like retrieve did.
    """
    import json

    mapping = None
    summary = Path(retrieved_dir) / "retrieval.json" if retrieved_dir is not None else None
    if summary is not None and summary.is_file():
        try:
            mapping = json.loads(summary.read_text()).get("mapping")
        except (OSError, ValueError):
            mapping = None
    notes = []
    for name, src in srcs.items():
        if name != "target":
            notes += check_comparable(src, srcs["target"], mapping is not None, what=f"the retrieved {name}")
    return notes
