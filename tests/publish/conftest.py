"""A Hub-ready environment (the shared ``retrieval_out`` fixture lives in tests/conftest.py)."""

from __future__ import annotations

import pytest
from fake_hub import TOKEN


@pytest.fixture
def hub_env(monkeypatch):
    """Online mode (the suite runs with HF_HUB_OFFLINE=1) and a known token in HF_TOKEN."""
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_TOKEN", TOKEN)
    monkeypatch.delenv("HF_ENDPOINT", raising=False)
    return TOKEN
