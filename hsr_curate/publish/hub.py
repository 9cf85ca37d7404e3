"""Upload a retrieved subset to the Hugging Face Hub the way lerobot's ``push_to_hub`` does.

Same steps as ``LeRobotDataset.push_to_hub``: ``create_repo(repo_type="dataset", exist_ok=True)``,
an optional branch, the files (without lerobot's ``images/`` scratch dir), and a tag with the LeRobot
codebase version so ``LeRobotDataset(repo_id)`` resolves the right format. Differences: the card is
ours (full provenance, see :mod:`cards`), the retrieval's ``retrieval.json``/``manifest`` and a
histogram PNG go under ``hsr/``, and everything lands in *one* ``create_commit``.

The token comes from huggingface_hub's own lookup (``HF_TOKEN``, then the saved login) and is
only ever handed to :class:`HfApi`: it is never printed, logged or written anywhere, and the
upload is refused if it would appear in a file we generated. Nothing local is written.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from hsr_curate.config import PublishConfig
from hsr_curate.errors import DataError, HsrError
from hsr_curate.publish.cards import HISTOGRAM_PATH, render_card
from hsr_curate.publish.provenance import histogram_png, load_provenance

IGNORED_DIRS = ("images",)  # lerobot's temporary PNG dir, also skipped by push_to_hub
PROVENANCE_FILES = ("retrieval.json", "manifest.parquet", "manifest.json")


@dataclass
class UploadFile:
    path_in_repo: str
    source: Path | bytes  # a local file, or generated content

    @property
    def size(self) -> int:
        return len(self.source) if isinstance(self.source, bytes) else self.source.stat().st_size


@dataclass
class UploadPlan:
    """Exactly what ``publish`` will send: repo, revision, tags and every file."""

    repo_id: str
    files: list[UploadFile]
    card: str
    codebase_version: str
    private: bool = False
    branch: str | None = None
    tags: list[str] = field(default_factory=list)
    commit_message: str = "Upload dataset with hsr-curate"

    @property
    def total_bytes(self) -> int:
        return sum(f.size for f in self.files)

    def describe(self) -> dict:
        return {
            "repo_id": self.repo_id,
            "repo_type": "dataset",
            "private": self.private,
            "branch": self.branch,
            "tags": self.tags,
            "commit_message": self.commit_message,
            "files": [{"path": f.path_in_repo, "size": f.size} for f in self.files],
            "total_bytes": self.total_bytes,
            "card": self.card,
        }


def _check_repo_id(repo_id: str) -> None:
    parts = repo_id.split("/")
    if len(parts) != 2 or not all(parts):
        raise HsrError(f"--repo-id: '{repo_id}' must look like 'user/name'")


def plan_upload(subset: str | Path, repo_id: str, cfg: PublishConfig | None = None) -> UploadPlan:
    """Collect the subset's files, the rendered card, provenance files and the histogram PNG."""
    cfg = cfg or PublishConfig()
    branch, tag = cfg.branch, cfg.tag
    _check_repo_id(repo_id)
    prov = load_provenance(subset)
    card = render_card(prov, repo_id, license=cfg.license, branch=branch)
    files = []
    for p in sorted(prov.subset.rglob("*")):
        rel = p.relative_to(prov.subset)
        if not p.is_file() or rel.parts[0] in IGNORED_DIRS or any(x.startswith(".") for x in rel.parts):
            continue
        if rel.as_posix() == "README.md":  # replaced by the publish card
            continue
        files.append(UploadFile(rel.as_posix(), p))
    files.append(UploadFile("README.md", card.encode()))
    for name in PROVENANCE_FILES:
        src = prov.out_dir / name
        if src.is_file():  # the JSON files name this machine's paths: upload them by name only
            body = _without_local_paths(src) if name.endswith(".json") else src
            files.append(UploadFile(f"hsr/{name}", body))
    files.append(UploadFile(HISTOGRAM_PATH, histogram_png(prov)))
    version = str(prov.info.get("codebase_version", "v3.0"))
    tags = [version] + ([tag] if tag and tag != version else [])
    where = f"{prov.method} {prov.stage}"
    return UploadPlan(
        repo_id,
        files,
        card,
        version,
        cfg.private,
        branch,
        tags,
        commit_message=f"hsr-curate: {where} retrieval for {'; '.join(prov.target_tasks)}"[:200],
    )


#: fields of retrieval.json / manifest.json that hold a path on this machine (dataset roots, the
#: plan file, the skills dir); published, they keep only the last component, as the card does
LOCAL_PATH_KEYS = ("root", "path", "skills_dir")


def _without_local_paths(path: Path) -> bytes:
    """``path``'s JSON with every local path reduced to its name: a published provenance file must
    not carry the uploader's directories (a home dir names its user)."""

    def strip(obj):
        if isinstance(obj, dict):
            return {
                k: Path(v).name if k in LOCAL_PATH_KEYS and isinstance(v, str) and v else strip(v)
                for k, v in obj.items()
            }
        if isinstance(obj, list):
            return [strip(v) for v in obj]
        return obj

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not valid JSON ({e.__class__.__name__}: {e})") from e
    return (json.dumps(strip(data), indent=2) + "\n").encode()


def _refuse_token_leak(plan: UploadPlan, token: str) -> None:
    """Generated and provenance files are small: make sure the token is in none of them."""
    needle = token.encode()
    for f in plan.files:
        if (
            isinstance(f.source, bytes)
            or f.path_in_repo.startswith("hsr/")
            or f.path_in_repo.endswith(".json")
        ):
            data = f.source if isinstance(f.source, bytes) else f.source.read_bytes()
            if needle in data:
                raise HsrError(f"{f.path_in_repo}: contains the Hugging Face token; refusing to upload it")


def _hub_error(e: Exception, endpoint: str, step: str, repo_id: str) -> HsrError:
    """One clear line for the user; never the token, never a traceback."""
    import httpx
    from huggingface_hub.errors import HfHubHTTPError, OfflineModeIsEnabled

    if isinstance(e, OfflineModeIsEnabled):
        return HsrError("HF_HUB_OFFLINE is set: unset it to publish (or use --dry-run)")
    if isinstance(e, HfHubHTTPError) and e.response is not None:
        code = e.response.status_code
        if code in (401, 403):
            return HsrError(
                f"{endpoint}: HTTP {code} on {step} for '{repo_id}': the token (HF_TOKEN or `hf auth login`) "
                "is missing, invalid, or lacks write access"
            )
        first = (str(e).splitlines() or [""])[0]
        return HsrError(f"{endpoint}: {step} for '{repo_id}' failed: HTTP {code} ({first[:160]})")
    if isinstance(e, httpx.HTTPError | OSError):
        return HsrError(f"{endpoint}: cannot reach the Hub during {step} ({e.__class__.__name__})")
    if isinstance(e, ValueError):  # e.g. the Hub rejecting the card's YAML
        return HsrError(f"{endpoint}: {step} for '{repo_id}' rejected: {(str(e).splitlines() or [''])[0]}")
    raise e


def push(plan: UploadPlan, endpoint: str | None = None) -> dict:
    """Create the repo, branch, one commit with every file, then the tags; return what happened."""
    from huggingface_hub import CommitOperationAdd, HfApi, constants, get_token
    from huggingface_hub.errors import HfHubHTTPError

    endpoint = (endpoint or constants.ENDPOINT).rstrip("/")
    if constants.is_offline_mode():
        raise HsrError("HF_HUB_OFFLINE is set: unset it to publish (or use --dry-run)")
    token = get_token()
    if not token:
        raise HsrError("no Hugging Face token: set HF_TOKEN or run `hf auth login` (or use --dry-run)")
    _refuse_token_leak(plan, token)
    api = HfApi(endpoint=endpoint, token=token)
    step = "create_repo"
    try:
        repo_url = api.create_repo(
            plan.repo_id, repo_type="dataset", private=plan.private or None, exist_ok=True
        )
        if plan.branch:
            step = "create_branch"
            api.create_branch(plan.repo_id, branch=plan.branch, repo_type="dataset", exist_ok=True)
        step = "create_commit"
        ops = [CommitOperationAdd(path_in_repo=f.path_in_repo, path_or_fileobj=f.source) for f in plan.files]
        commit = api.create_commit(
            plan.repo_id, ops, commit_message=plan.commit_message, repo_type="dataset", revision=plan.branch
        )
        step = "create_tag"
        # like push_to_hub: move the codebase-version tag to this commit
        with contextlib.suppress(HfHubHTTPError):
            api.delete_tag(plan.repo_id, tag=plan.codebase_version, repo_type="dataset")
        for t in plan.tags:
            api.create_tag(plan.repo_id, tag=t, revision=commit.oid, repo_type="dataset")
    except HsrError:
        raise
    except Exception as e:  # noqa: BLE001 - mapped to one line; unknown types re-raise inside
        raise _hub_error(e, endpoint, step, plan.repo_id) from None
    return {
        "repo_id": plan.repo_id,
        "url": str(repo_url),
        "commit": commit.oid,
        "commit_url": commit.commit_url,
        "branch": plan.branch,
        "tags": plan.tags,
        "files": len(plan.files),
        "total_bytes": plan.total_bytes,
    }


def publish(
    subset: str | Path, repo_id: str, cfg: PublishConfig | None = None, dry_run: bool = False
) -> dict:
    """``hsr-curate publish``: plan the upload; push it unless ``dry_run``."""
    cfg = cfg or PublishConfig()
    plan = plan_upload(subset, repo_id, cfg)
    if dry_run:
        return {**plan.describe(), "dry_run": True, "endpoint": cfg.endpoint}
    return {**push(plan, endpoint=cfg.endpoint), "dry_run": False}
