"""A real HTTP server on loopback that answers the Hub endpoints ``hsr-curate publish`` uses.

The requests are the ones huggingface_hub 1.x's ``HfApi`` sends (read from its ``hf_api.py`` /
``_commit_api.py``): ``POST /api/repos/create``, ``POST /api/validate-yaml``,
``POST /api/datasets/{repo}/preupload/{rev}`` (every file answered ``regular``, so no LFS/Xet),
``POST /api/datasets/{repo}/commit/{rev}`` (NDJSON, base64 file contents),
``POST /api/datasets/{repo}/branch/{name}``, ``POST|DELETE /api/datasets/{repo}/tag/{...}`` and
``GET /api/datasets/{repo}[/revision/{rev}]``. It records every request, keeps the committed
files, and stops answering (503) after ``max_requests`` so a retry loop cannot spin forever.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import unquote, urlsplit

import yaml

TOKEN = "hf_fakeTOKENforTESTS0123456789abcdef"  # what the tests put in HF_TOKEN
_REPO_OP = re.compile(r"^/api/datasets/([^/]+/[^/]+)/(preupload|commit|branch|tag)/(.+)$")
_REPO_INFO = re.compile(r"^/api/datasets/([^/]+/[^/]+)(?:/revision/(.+))?$")


@dataclass
class Request:
    method: str
    path: str
    authorization: str | None
    body: bytes


@dataclass
class HubState:
    repos: dict[str, dict] = field(default_factory=dict)  # repo -> {"private", "branches", "tags", "files"}
    commits: list[dict] = field(default_factory=list)


class FakeHub:
    """``with FakeHub(mode="ok") as hub: ... hub.url``; ``mode="401"`` answers 401 to everything."""

    def __init__(self, mode: str = "ok", max_requests: int = 60) -> None:
        self.mode = mode
        self.max_requests = max_requests
        self.requests: list[Request] = []
        self.state = HubState()
        self.overflow = False
        self._lock = threading.Lock()
        hub = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args) -> None:  # keep pytest output clean
                pass

            def _body(self) -> bytes:
                if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
                    data = b""
                    while True:
                        size = int(self.rfile.readline().strip() or b"0", 16)
                        if size == 0:
                            self.rfile.readline()
                            return data
                        data += self.rfile.read(size)
                        self.rfile.readline()
                n = int(self.headers.get("Content-Length") or 0)
                return self.rfile.read(n) if n else b""

            def _handle(self) -> None:
                body = self._body()
                path = unquote(urlsplit(self.path).path)
                with hub._lock:
                    hub.requests.append(Request(self.command, path, self.headers.get("Authorization"), body))
                    over = len(hub.requests) > hub.max_requests
                    hub.overflow |= over
                if over:
                    return self._send(503, {"error": "fake hub: request budget exhausted"})
                if hub.mode == "401":
                    return self._send(401, {"error": "Invalid credentials in Authorization header"})
                code, payload, headers = hub.route(self.command, path, body)
                self._send(code, payload, headers)

            def _send(self, code: int, payload: dict, headers: dict | None = None) -> None:
                data = json.dumps(payload).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

            do_GET = do_POST = do_DELETE = do_PUT = _handle

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def __enter__(self) -> FakeHub:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    # -- the Hub -----------------------------------------------------------------------------------
    def route(self, method: str, path: str, body: bytes) -> tuple[int, dict, dict | None]:
        st = self.state
        if method == "POST" and path == "/api/repos/create":
            req = json.loads(body)
            repo = f"{req['organization']}/{req['name']}"
            if req.get("type") != "dataset":
                return 400, {"error": "expected a dataset repo"}, None
            if repo in st.repos:
                return (
                    409,
                    {"error": "You already created this dataset repo", "url": f"{self.url}/datasets/{repo}"},
                    None,
                )
            st.repos[repo] = {
                "private": req.get("visibility") == "private",
                "branches": {"main"},
                "tags": {},
                "files": {},
            }
            return 200, {"url": f"{self.url}/datasets/{repo}", "name": repo}, None
        if method == "POST" and path == "/api/validate-yaml":
            content = json.loads(body)["content"]
            try:
                header = yaml.safe_load(content.split("---")[1])
                assert isinstance(header, dict)
            except Exception as e:  # noqa: BLE001 - the fake reports any parse problem as the Hub does
                return 400, {"errors": [{"message": f"invalid YAML: {e}"}]}, None
            return 200, {"errors": [], "warnings": []}, None
        m = _REPO_OP.match(path)
        if m:
            repo, op, rest = m.groups()
            if repo not in st.repos:
                return 404, {"error": "Repository not found"}, {"X-Error-Code": "RepoNotFound"}
            r = st.repos[repo]
            if op == "preupload":
                files = json.loads(body)["files"]
                return (
                    200,
                    {
                        "files": [
                            {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False, "oid": None}
                            for f in files
                        ]
                    },
                    None,
                )
            if op == "commit":
                lines = [json.loads(x) for x in body.splitlines() if x.strip()]
                header = next(x["value"] for x in lines if x["key"] == "header")
                files = {
                    x["value"]["path"]: base64.b64decode(x["value"]["content"])
                    for x in lines
                    if x["key"] == "file"
                }
                if any(x["key"] != "header" and x["key"] != "file" for x in lines):
                    return 400, {"error": "fake hub only takes regular files"}, None
                if rest not in r["branches"]:
                    return 404, {"error": f"revision {rest} not found"}, {"X-Error-Code": "RevisionNotFound"}
                oid = hashlib.sha1(body).hexdigest()
                r["files"].setdefault(rest, {}).update(files)
                st.commits.append(
                    {
                        "repo": repo,
                        "revision": rest,
                        "summary": header["summary"],
                        "oid": oid,
                        "files": sorted(files),
                    }
                )
                return (
                    200,
                    {
                        "commitUrl": f"{self.url}/datasets/{repo}/commit/{oid}",
                        "commitOid": oid,
                        "pullRequestUrl": None,
                    },
                    None,
                )
            if op == "branch":
                r["branches"].add(rest)
                return 200, {}, None
            if op == "tag" and method == "POST":
                tag = json.loads(body)["tag"]
                if tag in r["tags"]:
                    return 409, {"error": f"tag {tag} exists"}, None
                r["tags"][tag] = rest
                return 200, {}, None
            if op == "tag" and method == "DELETE":
                if rest not in r["tags"]:
                    return 404, {"error": "Invalid rev id"}, {"X-Error-Code": "RevisionNotFound"}
                del r["tags"][rest]
                return 200, {}, None
        m = _REPO_INFO.match(path)
        if method == "GET" and m:
            repo = m.group(1)
            if repo not in st.repos:
                return 404, {"error": "Repository not found"}, {"X-Error-Code": "RepoNotFound"}
            return 200, {"id": repo, "sha": "0" * 40, "private": st.repos[repo]["private"]}, None
        return 404, {"error": f"fake hub: no route for {method} {path}"}, None
