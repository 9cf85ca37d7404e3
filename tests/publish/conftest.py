"""A retrieval output to publish (built once per session) and a Hub-ready environment."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from fake_hub import TOKEN


def _load_fixture_module():
    """One module object for tests/publish and tests/export, so the OUT_DIR is built once per session."""
    name = "hsr_tests_retrieval_fixture"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("retrieval_fixture.py"))
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


retrieval_fixture = _load_fixture_module()


@pytest.fixture(scope="session")
def retrieval_out(tmp_path_factory) -> dict[str, Path]:
    return retrieval_fixture.shared_out(tmp_path_factory)


@pytest.fixture
def hub_env(monkeypatch):
    """Online mode (the suite runs with HF_HUB_OFFLINE=1) and a known token in HF_TOKEN."""
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_TOKEN", TOKEN)
    monkeypatch.delenv("HF_ENDPOINT", raising=False)
    return TOKEN
