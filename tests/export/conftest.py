"""The same small retrieval output the publish tests use (tests/publish/retrieval_fixture.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest


def _load_fixture_module():
    """One module object for tests/publish and tests/export, so the OUT_DIR is built once per session."""
    name = "hsr_tests_retrieval_fixture"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, Path(__file__).parent.parent / "publish" / "retrieval_fixture.py"
        )
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


retrieval_fixture = _load_fixture_module()


@pytest.fixture(scope="session")
def retrieval_out(tmp_path_factory) -> dict[str, Path]:
    return retrieval_fixture.shared_out(tmp_path_factory)
