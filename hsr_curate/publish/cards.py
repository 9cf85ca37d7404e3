"""The Hub dataset card of a published subset: rendered from ``cards/publish.md.j2``, then checked.

The YAML header mirrors lerobot's own cards (``LeRobot`` tag, ``task_categories: [robotics]``,
``configs`` over ``data/*/*.parquet``) so the Hub's viewer and lerobot's tooling treat the upload
like any LeRobot dataset; the body carries the full retrieval provenance. Validation is local
(``huggingface_hub.DatasetCard`` parsing plus the fields we promise) so ``--dry-run`` can run it.
"""

from __future__ import annotations

import json
from pathlib import Path

from hsr_curate import __version__
from hsr_curate.config import PublishConfig, config_default
from hsr_curate.console import card_value
from hsr_curate.errors import HsrError
from hsr_curate.publish.provenance import Provenance

TEMPLATE = "publish.md.j2"
CARDS_DIR = Path(__file__).resolve().parent.parent / "cards"
BASE_TAGS = ("LeRobot", "hsr-curate", "retrieval")
HISTOGRAM_PATH = "hsr/retrieved_tasks.png"
# The paper's author list, venue and year are not recorded in this repository: fill them in here.
CITATION = """@misc{hsr_hierarchical_skill_retrieval,
  title        = {Hierarchical Skill Retrieval for Data-Efficient Adaptation of {VLA} Models},
  author       = {{HSR authors}},
  howpublished = {Preprint},
  note         = {Datasets curated with the hsr-curate toolkit}
}"""


def _fmt(v: object, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _skill_label(index: int | None, name: str | None) -> str:
    parts = ([f"#{index}"] if index is not None else []) + ([f"({name})"] if name else [])
    return " ".join(parts) or "—"


def _candidates(c: dict | None, method_stats: dict) -> str | None:
    """One table cell on the candidate pool (None for a retrieval.json older than the counts)."""
    if not c:
        return None
    from hsr_curate.retrieve.outputs import pool_line

    line = pool_line(c).removeprefix("candidate pool: ").replace("|", "\\|")
    if "per_query" not in method_stats:  # the method ran no language stage
        line += " — this method does not read language, so those were candidates like any other"
    return line


def card_context(
    prov: Provenance, repo_id: str, license: str, branch: str | None = None, extra_tags: tuple[str, ...] = ()
) -> dict:
    """Everything the template needs, with display formatting done here (not in Jinja)."""
    counts = prov.counts()
    target = prov.target
    eps = target.get("episodes")
    tags = list(dict.fromkeys([*BASE_TAGS, prov.method, *extra_tags]))
    stages = list((prov.retrieval.get("stages") or {prov.stage: {}}).keys())
    tasks = prov.target_tasks
    return {
        "license": license,
        "pretty_name": f"{prov.method} retrieval for {'; '.join(tasks) or 'a target task'}",
        "tags": tags,
        "codebase_version": str(prov.info.get("codebase_version", "v3.0")),
        "method": prov.method,
        "features": prov.features or "—",
        "stage": prov.stage,
        "stages": stages,
        "prior": {
            **{"repo_id": "?", "revision": None, "episodes": "?", "frames": "?", "fps": None},
            **prov.prior,
        },
        "target": {
            "repo_id": target.get("repo_id", "?"),
            "n_episodes": len(eps) if isinstance(eps, list) else (eps if eps is not None else "?"),
            "frames": target.get("frames", "?"),
        },
        "target_tasks": tasks,
        "created": prov.retrieval.get("created", "?"),
        "retrieval_version": prov.retrieval.get("version", "?"),
        "version": __version__,
        "plan": [
            {
                "instruction": s.instruction,
                "skill_label": _skill_label(s.skill_index, s.skill_name),
                "similarity": _fmt(s.skill_similarity),
                "confidence": _fmt(s.confidence),
                "frames": _fmt(s.frames),
            }
            for s in prov.plan
        ],
        "plan_source": Path(prov.plan_source).name if prov.plan_source else None,
        "parameters": [(k, card_value(v)) for k, v in sorted(prov.parameters.items())],
        "counts": counts,
        "candidates": _candidates(prov.retrieval.get("candidates"), prov.method_stats),
        "prior_percent": "—"
        if counts["prior_fraction"] is None
        else f"{100 * counts['prior_fraction']:.2f}%",
        "histogram": prov.histogram(),
        "histogram_path": HISTOGRAM_PATH,
        "repo_id": repo_id,
        "repo_name": repo_id.split("/")[-1],
        "branch": branch,
        "info_json": json.dumps(prov.info, indent=4),
        "citation": CITATION,
    }


def render_card(
    prov: Provenance,
    repo_id: str,
    license: str = config_default(PublishConfig, "license"),
    branch: str | None = None,
    extra_tags: tuple[str, ...] = (),
) -> str:
    """The README.md to upload; raises :class:`HsrError` if it would not be a valid dataset card."""
    from jinja2 import Environment, FileSystemLoader, StrictUndefined

    env = Environment(
        loader=FileSystemLoader(CARDS_DIR),
        undefined=StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
    )
    text = env.get_template(TEMPLATE).render(**card_context(prov, repo_id, license, branch, extra_tags))
    validate_card(text)
    return text


def validate_card(text: str) -> dict:
    """Parse with ``DatasetCard`` and check the header fields LeRobot cards carry; return the header."""
    from huggingface_hub import DatasetCard

    where = f"{CARDS_DIR / TEMPLATE}"
    try:
        card = DatasetCard(text)
    except Exception as e:  # noqa: BLE001 - huggingface_hub raises ValueError or yaml errors
        raise HsrError(f"{where}: rendered card has an invalid YAML header ({e})") from e
    data = card.data.to_dict()
    problems = []
    if not data.get("license"):
        problems.append("license")
    if not {"LeRobot", "hsr-curate"} <= set(data.get("tags") or []):
        problems.append("tags (LeRobot, hsr-curate)")
    if data.get("task_categories") != ["robotics"]:
        problems.append("task_categories")
    configs = data.get("configs") or []
    if not configs or configs[0].get("data_files") != "data/*/*.parquet":
        problems.append("configs.data_files")
    if problems:
        raise HsrError(f"{where}: rendered card header lacks {', '.join(problems)}")
    return data
