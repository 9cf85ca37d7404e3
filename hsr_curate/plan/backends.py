"""Planner backends behind one protocol, shaped like lerobot's steerable annotation pipeline.

``ChatClient`` is the transport (messages in, text out): an OpenAI-compatible HTTP client, a local
transformers / llama.cpp model, or a stub for tests. ``LLMPlanner`` renders the prompt templates in
``prompts/*.txt``, asks the client once and parses the reply tolerantly. Every ``Planner`` returns
raw candidate plans; skills and confidences are applied afterwards in :mod:`hsr_curate.plan.scoring`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from string import Template
from typing import Protocol

from hsr_curate.cache import stable_hash
from hsr_curate.config import OPENAI_BASE_URL, OPENAI_MODEL, PlanConfig, config_default
from hsr_curate.errors import HsrError
from hsr_curate.plan.parsing import RawPlan, parse_plans


class PlannerError(HsrError):
    """The planner backend could not be reached or configured."""


@dataclass
class Proposal:
    """What a planner returns: candidates, rejected ones with reasons, and provenance."""

    plans: list[RawPlan]
    rejected: list[dict] = field(default_factory=list)
    prompt_hash: str | None = None
    raw_reply: str | None = None


class ChatClient(Protocol):
    model: str

    def complete(self, messages: list[dict]) -> str: ...


class Planner(Protocol):
    name: str
    model: str | None

    def propose(self, instruction: str, n: int, skills: list[dict] | None = None) -> Proposal: ...


# -- prompts --------------------------------------------------------------------------------------
def load_prompt(name: str) -> str:
    return resources.files("hsr_curate.plan").joinpath("prompts", name).read_text()


def skills_block(skills: list[dict], n_examples: int = 3) -> str:
    lines = []
    for s in skills:
        ex = "; ".join(s.get("examples", [])[:n_examples])
        lines.append(f"- {s['name']}: {ex}")
    return "\n".join(lines)


def build_messages(instruction: str, n: int, skills: list[dict] | None) -> list[dict]:
    """System + user messages; skills are listed only when given (modes llm+skills and hsr)."""
    if skills:
        user = Template(load_prompt("user_skills.txt")).substitute(
            instruction=instruction, n=n, skills=skills_block(skills)
        )
    else:
        user = Template(load_prompt("user_llm.txt")).substitute(instruction=instruction, n=n)
    return [
        {"role": "system", "content": load_prompt("system.txt").strip()},
        {"role": "user", "content": user},
    ]


# -- clients --------------------------------------------------------------------------------------
class OpenAIChatClient:
    """Any OpenAI-compatible ``/chat/completions`` endpoint, over httpx, with retries and backoff.

    The API key is read from the environment variable named ``api_key_env`` at call time and is
    only ever put in the Authorization header: never in an error, a log line or an artifact.
    """

    def __init__(
        self,
        base_url: str | None,
        model: str | None,
        api_key_env: str = config_default(PlanConfig, "api_key_env"),
        timeout_s: float = config_default(PlanConfig, "timeout_s"),
        retries: int = config_default(PlanConfig, "retries"),
        temperature: float = config_default(PlanConfig, "temperature"),
        seed: int | None = None,  # None: the request names no seed
        backoff_s: float = 0.5,
    ):
        self.base_url = (base_url or os.environ.get("OPENAI_BASE_URL") or OPENAI_BASE_URL).rstrip("/")
        self.model = model or OPENAI_MODEL
        self.api_key_env = api_key_env
        self.timeout_s = timeout_s
        self.retries = max(int(retries), 0)
        self.temperature = temperature
        self.seed = seed
        self.backoff_s = backoff_s

    def _headers(self) -> dict:
        key = os.environ.get(self.api_key_env)
        return {"Authorization": f"Bearer {key}"} if key else {}

    def complete(self, messages: list[dict]) -> str:
        import httpx

        url = f"{self.base_url}/chat/completions"
        body = {"model": self.model, "messages": messages, "temperature": self.temperature}
        if self.seed is not None:
            body["seed"] = self.seed
        last = "no attempt made"
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(min(self.backoff_s * 2 ** (attempt - 1), 8.0))
            try:
                r = httpx.post(url, json=body, headers=self._headers(), timeout=self.timeout_s)
            except httpx.TimeoutException:
                last = f"timed out after {self.timeout_s:g}s"
                continue
            except httpx.TransportError as e:
                last = f"cannot connect ({e.__class__.__name__})"
                continue
            if r.status_code == 429 or r.status_code >= 500:
                last = f"HTTP {r.status_code}"
                continue
            if r.status_code >= 400:
                raise PlannerError(f"{url}: HTTP {r.status_code} from the planner endpoint: {r.text[:200]}")
            try:
                content = r.json()["choices"][0]["message"]["content"]
            except (ValueError, KeyError, IndexError, TypeError):
                last = "response is not an OpenAI chat completion"
                continue
            return content if isinstance(content, str) else ""
        raise PlannerError(f"{url}: planner endpoint unreachable after {self.retries + 1} attempt(s): {last}")


class LocalChatClient:
    """A local model: a GGUF file through llama_cpp, or a transformers causal LM directory."""

    def __init__(
        self,
        path: str | Path | None,
        temperature: float = config_default(PlanConfig, "temperature"),
        seed: int = config_default(PlanConfig, "seed"),
        max_new_tokens: int = 512,
    ):
        if not path:
            raise PlannerError(
                "planner 'local' needs --model PATH (a transformers model dir or a .gguf file)"
            )
        self.path = Path(path).expanduser()
        if not self.path.exists():
            raise PlannerError(f"{self.path}: local planner model does not exist")
        self.model = self.path.name
        self.temperature, self.seed, self.max_new_tokens = temperature, seed, max_new_tokens
        self._impl = None

    def _load(self):
        if self._impl is not None:
            return self._impl
        if self.path.suffix == ".gguf":
            try:
                from llama_cpp import Llama
            except ImportError as e:
                raise PlannerError(
                    f"{self.path}: a .gguf planner needs the package 'llama-cpp-python'"
                ) from e
            self._impl = ("gguf", Llama(model_path=str(self.path), n_ctx=4096, seed=self.seed, verbose=False))
        else:
            try:
                from transformers import AutoModelForCausalLM, AutoTokenizer
            except ImportError as e:
                raise PlannerError("planner 'local' needs the package 'transformers'") from e
            try:
                tok = AutoTokenizer.from_pretrained(str(self.path), local_files_only=True)
                lm = AutoModelForCausalLM.from_pretrained(str(self.path), local_files_only=True)
            except Exception as e:  # noqa: BLE001 - transformers raises many types
                raise PlannerError(f"{self.path}: cannot load local model ({e.__class__.__name__})") from e
            self._impl = ("hf", (tok, lm))
        return self._impl

    def complete(self, messages: list[dict]) -> str:
        kind, impl = self._load()
        if kind == "gguf":
            out = impl.create_chat_completion(messages=messages, temperature=self.temperature)
            return out["choices"][0]["message"]["content"] or ""
        import torch

        tok, lm = impl
        if getattr(tok, "chat_template", None):
            prompt = tok.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
        else:
            prompt = "\n\n".join(m["content"] for m in messages) + "\n\n"
        ids = tok(prompt, return_tensors="pt")
        torch.manual_seed(self.seed)
        with torch.no_grad():
            gen = lm.generate(
                **ids,
                max_new_tokens=self.max_new_tokens,
                do_sample=self.temperature > 0,
                temperature=max(self.temperature, 1e-3),
                pad_token_id=tok.pad_token_id or tok.eos_token_id,
            )
        return tok.decode(gen[0, ids["input_ids"].shape[1] :], skip_special_tokens=True)


# -- planners -------------------------------------------------------------------------------------
class LLMPlanner:
    """Prompt an LLM once for ``n`` plans; unusable replies fall back to the undecomposed instruction."""

    def __init__(self, client: ChatClient, name: str = "openai"):
        self.client = client
        self.name = name
        self.model = getattr(client, "model", None)

    def propose(self, instruction: str, n: int, skills: list[dict] | None = None) -> Proposal:
        messages = build_messages(instruction, n, skills)
        phash = stable_hash(messages)
        reply = self.client.complete(messages)
        plans, rejected = parse_plans(reply, max_plans=n)
        if not plans:
            rejected.append(
                {"index": None, "reason": "no usable plan: fell back to the instruction itself", "raw": None}
            )
            plans = [RawPlan([instruction], 1.0, 0, ["fallback"])]
        return Proposal(plans, rejected, phash, reply)
