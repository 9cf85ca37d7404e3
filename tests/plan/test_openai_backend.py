"""The openai backend end to end against a real HTTP server on 127.0.0.1 started by the test."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from hsr_curate.config import PlanConfig
from hsr_curate.plan.backends import LLMPlanner, OpenAIChatClient, PlannerError
from hsr_curate.plan.stage import plan_instruction

GOOD = {
    "plans": [
        {"subtasks": ["turn on the stove", "put the pot on the stove"], "score": 0.9},
        {"subtasks": ["put the pot on the stove", "turn on the stove"], "score": 0.6},
        {"subtasks": ["turn on the stove and put the pot on it"]},
    ]
}
SECRET = "sk-test-not-a-real-key-123"


class FakeOpenAI:
    """Serves queued (status, body) replies; records requests. Bounded: stops with the fixture."""

    def __init__(self):
        self.queue: list[tuple[int, str]] = []
        self.requests: list[dict] = []
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 - http.server API
                n = int(self.headers.get("Content-Length", 0))
                owner.requests.append(
                    {
                        "path": self.path,
                        "auth": self.headers.get("Authorization"),
                        "body": json.loads(self.rfile.read(n)),
                    }
                )
                status, body = owner.queue.pop(0) if owner.queue else (500, "queue empty")
                data = body.encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        self.thread = threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self.thread.start()

    def reply(self, content: str, status: int = 200) -> None:
        body = {
            "id": "x",
            "object": "chat.completion",
            "choices": [
                {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
            ],
        }
        self.queue.append((status, json.dumps(body)))

    def close(self):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=5)


@pytest.fixture()
def server():
    s = FakeOpenAI()
    yield s
    s.close()


def _client(server, **kw):
    return OpenAIChatClient(
        server.url, "test-model", api_key_env="HSR_TEST_KEY", timeout_s=5, backoff_s=0.01, **kw
    )


def test_end_to_end_hsr_mode(server, skills_dir, monkeypatch):
    from hsr_curate.skills.skillset import SkillSet

    monkeypatch.setenv("HSR_TEST_KEY", SECRET)
    server.reply("```json\n" + json.dumps(GOOD) + "\n```")
    ss = SkillSet.load(skills_dir)
    cfg = PlanConfig(planner="openai", mode="hsr")
    doc = plan_instruction(
        "turn on the stove and put the pot on it", cfg, ss, planner=LLMPlanner(_client(server))
    )
    req = server.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["auth"] == f"Bearer {SECRET}"
    assert req["body"]["model"] == "test-model"
    prompt = req["body"]["messages"][1]["content"]
    assert ss.names[0] in prompt and "turn on the stove" in prompt  # skills listed in hsr mode
    assert [s["instruction"] for s in doc["chosen"]["subtasks"]] == [
        "turn on the stove",
        "put the pot on the stove",
    ]
    assert len(doc["candidates"]) == 3 and doc["unscored_skills"] is True
    assert doc["candidates"][-1]["semantic_score"] == pytest.approx(0.6 / 0.9, abs=1e-5)  # missing -> min
    assert doc["model"] == "test-model" and doc["prompt_hash"]
    assert SECRET not in json.dumps(doc)


def test_llm_mode_prompt_has_no_skills(server, skills_dir):
    from hsr_curate.skills.skillset import SkillSet

    server.reply(json.dumps(GOOD))
    ss = SkillSet.load(skills_dir)
    doc = plan_instruction(
        "turn on the stove and put the pot on it",
        PlanConfig(mode="llm"),
        ss,
        planner=LLMPlanner(_client(server)),
    )
    assert ss.names[0] not in server.requests[0]["body"]["messages"][1]["content"]
    assert all(st["confidence"] is None for p in doc["candidates"] for st in p["subtasks"])
    assert doc["chosen"]["score"] == doc["chosen"]["semantic_score"] and server.requests[0]["auth"] is None


def test_malformed_content_falls_back_with_a_reason(server):
    server.reply("I think you should turn on the stove first, then the pot.")
    doc = plan_instruction(
        "turn on the stove", PlanConfig(mode="llm"), None, planner=LLMPlanner(_client(server))
    )
    assert [s["instruction"] for s in doc["chosen"]["subtasks"]] == ["turn on the stove"]
    assert any("no JSON" in r["reason"] for r in doc["rejected"])


def test_retries_on_5xx_and_bad_bodies_then_succeeds(server):
    server.queue.append((503, "busy"))
    server.queue.append((200, "<html>not json</html>"))
    server.reply(json.dumps(GOOD))
    text = _client(server, retries=3).complete([{"role": "user", "content": "hi"}])
    assert json.loads(text) == GOOD and len(server.requests) == 3


def test_gives_up_with_a_clear_error(server, monkeypatch):
    monkeypatch.setenv("HSR_TEST_KEY", SECRET)
    for _ in range(3):
        server.queue.append((500, "boom"))
    with pytest.raises(PlannerError, match="unreachable after 3 attempt") as e:
        _client(server, retries=2).complete([{"role": "user", "content": "hi"}])
    assert SECRET not in str(e.value)
    server.queue.append((401, '{"error": "bad key"}'))
    with pytest.raises(PlannerError, match="HTTP 401"):
        _client(server).complete([{"role": "user", "content": "hi"}])


def test_unreachable_endpoint():
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    c = OpenAIChatClient(f"http://127.0.0.1:{port}/v1", "m", timeout_s=1, retries=1, backoff_s=0.01)
    with pytest.raises(PlannerError, match="cannot connect"):
        c.complete([{"role": "user", "content": "hi"}])


def test_cli_openai(server, skills_dir, tmp_path, capsys, monkeypatch):
    from hsr_curate.cli import main

    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    server.reply(json.dumps(GOOD))
    out = tmp_path / "PLAN.json"
    main(
        [
            "plan",
            "turn on the stove and put the pot on it",
            "--skills",
            str(skills_dir),
            "--planner",
            "openai",
            "--base-url",
            server.url,
            "--model",
            "m1",
            "--out",
            str(out),
            "--json",
        ]
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc == json.loads(out.read_text()) and doc["planner"] == "openai" and doc["model"] == "m1"
    assert SECRET not in out.read_text()
