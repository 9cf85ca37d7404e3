"""Shared pytest setup: offline, quiet, thread-limited environment and small simulated datasets.

``sim_prior`` / ``sim_targets`` are session-scoped LeRobot v3 datasets made by the embedded
benchmark (``hsr_curate.sim``): every prior task x 2 expert episodes and every target task x 5
demos, 32x32 images, seed 0. Tests that need them take the fixture (a ``Path`` to a private copy).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
if "HSR_CURATE_CACHE" not in os.environ:
    os.environ["HSR_CURATE_CACHE"] = tempfile.mkdtemp(prefix="hsr_curate_cache_")

SIM_PRIOR_EPISODES = 2
SIM_TARGET_DEMOS = 5
SIM_IMAGE_SIZE = 32
SIM_SEED = 0
SIM_WORKERS = int(os.environ.get("HSR_SIM_WORKERS", "2"))  # rollouts in a child, writing here


def _gl_fallback() -> None:
    """Use OSMesa when EGL cannot create a context (checked once, in a child process)."""
    import subprocess
    import sys

    if os.environ.get("MUJOCO_GL") != "egl":
        return
    probe = "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); mujoco.Renderer(m, 8, 8).close()"
    rc = subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=60).returncode
    if rc != 0:
        os.environ["MUJOCO_GL"] = "osmesa"


_gl_fallback()


def pytest_configure(config: pytest.Config) -> None:
    try:
        import torch

        torch.set_num_threads(int(os.environ.get("HSR_TEST_THREADS", "2")))
    except ImportError:  # pragma: no cover
        pass


#: files whose tests run for minutes (the README's commands as typed, a bench cell in a fresh
#: process): collected first under pytest-xdist (``make test TEST_JOBS=2``), so that its workers
#: start them at once instead of ending the run on one busy worker (its ``--no-loadscope-reorder``
#: keeps this order; by default xdist sends the files with the most tests first)
LONG_FILES = ("cli/test_readme.py", "bench/test_bench_cell.py")
#: the README block's test: in a one-process run its commands run in a thread from the session's
#: start (:func:`_readme_block_beside_the_suite`), so it is collected last, to wait the least
README_TEST = "test_readme_block_runs_as_typed"


def _xdist_worker() -> bool:
    return bool(os.environ.get("PYTEST_XDIST_WORKER"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        rel = item.path.as_posix()
        if not _xdist_worker():
            return 1 if item.name == README_TEST else 0
        return next((i for i, f in enumerate(LONG_FILES) if rel.endswith("/tests/" + f)), len(LONG_FILES))

    items.sort(key=rank)  # stable: every other test keeps its order


@pytest.fixture(scope="session", autouse=True)
def _readme_block_beside_the_suite(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """Start the README block (tests/cli/test_readme.py) in a thread when the session starts, if
    its test is selected and the run is one process: its subprocesses then use the core the other
    tests leave idle. The test waits for it and checks it; a session that ends first stops it."""
    tests = [i for i in request.session.items if i.name == README_TEST]
    if not tests or _xdist_worker() or len(request.session.items) == 1:
        yield
        return
    module = tests[0].module
    run = module.BlockRun(tmp_path_factory.mktemp("readme"))
    module.BACKGROUND["block"] = run
    try:
        yield
    finally:
        module.BACKGROUND.pop("block", None)
        run.stop()


def _cached(name: str, key: str, sources: list[Path], build, dest: Path, done: str) -> Path:
    """``build(path)`` into ``dest``, reusing a copy from the fixture cache when one exists.

    The cache (``$HSR_SIM_FIXTURE_CACHE``, default ``~/.cache/hsr_curate/sim_fixtures``; ``0`` or
    ``CI`` set disables it) is keyed by ``key``, the bytes of ``sources`` and the lerobot version,
    so changed generator code rebuilds. ``done`` is a file that exists once a build finished.
    Tests always get their own copy.
    """
    import hashlib
    import shutil
    from importlib.metadata import version

    from filelock import FileLock

    setting = os.environ.get("HSR_SIM_FIXTURE_CACHE", "")
    if setting == "0" or os.environ.get("CI"):
        build(dest)
        return dest
    root = Path(setting) if setting else Path.home() / ".cache" / "hsr_curate" / "sim_fixtures"
    h = hashlib.sha256(f"{key}|{version('lerobot')}".encode())
    for f in sources:
        h.update(f.read_bytes())
    cached = root / f"{name}-{h.hexdigest()[:16]}"
    root.mkdir(parents=True, exist_ok=True)
    with FileLock(str(cached) + ".lock"):  # pytest-xdist workers share the cache: one builds it
        if not (cached / done).exists():
            if cached.exists():
                shutil.rmtree(cached)
            build(cached)
    shutil.copytree(cached, dest)
    return dest


def _sim_dataset(suite: str, episodes: int, dest: Path) -> Path:
    """Generate ``suite`` into ``dest`` (cached by the simulator's source code and parameters)."""
    import hsr_curate.sim as sim_pkg
    from hsr_curate.sim.generate import generate

    args = dict(seed=SIM_SEED, image_size=SIM_IMAGE_SIZE, progress=False, workers=SIM_WORKERS)
    sources = sorted(Path(sim_pkg.__file__).parent.glob("*.py"))
    key = f"{suite}|{episodes}|{SIM_SEED}|{SIM_IMAGE_SIZE}"
    return _cached(
        suite, key, sources, lambda p: generate(suite, p, episodes, overwrite=True, **args), dest,
        "meta/hsr_sim.json",
    )  # fmt: skip


@pytest.fixture(scope="session")
def droid_port(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny prior and target with the feature set of lerobot's DROID 1.0.1 port, written by
    lerobot (three 64x64 video cameras, three instruction variants, empty instructions, failures):
    ``hsr_curate.data.synthetic.droid_demo_episodes``. Cached like the sim fixtures."""
    import hsr_curate.data.synthetic as synth

    prior_eps, target_eps = synth.droid_demo_episodes()
    dest = tmp_path_factory.mktemp("droid")

    def build(p: Path) -> None:
        synth.make_droid_dataset(p / "prior", prior_eps, repo_id="local/droid_prior")
        synth.make_droid_dataset(p / "target", target_eps, seed=1, repo_id="local/droid_target")
        (p / "DONE").write_text("ok")

    _cached("droid", "droid-port-v1", [Path(synth.__file__)], build, dest / "d", "DONE")
    return {"prior": dest / "d" / "prior", "target": dest / "d" / "target"}


@pytest.fixture(scope="session")
def sim_prior(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The prior suite: every task x 2 expert episodes, 32x32 images (LeRobot v3, libero layout)."""
    return _sim_dataset("prior", SIM_PRIOR_EPISODES, tmp_path_factory.mktemp("sim") / "prior")


@pytest.fixture(scope="session")
def sim_targets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The target suite: every composite task x 5 expert demos, 32x32 images."""
    return _sim_dataset("targets", SIM_TARGET_DEMOS, tmp_path_factory.mktemp("sim") / "targets")


def _load_retrieval_fixture():
    """Register tests/publish/retrieval_fixture.py as one module (``hsr_tests_retrieval_fixture``)
    for tests/publish and tests/export, so its OUT_DIR is built once per session."""
    import importlib.util
    import sys

    name = "hsr_tests_retrieval_fixture"
    if name not in sys.modules:
        path = Path(__file__).parent / "publish" / "retrieval_fixture.py"
        spec = importlib.util.spec_from_file_location(name, path)
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


_retrieval_fixture = _load_retrieval_fixture()


@pytest.fixture(scope="session")
def retrieval_out(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small retrieval OUT_DIR (d_lang, d_rerank, manifest, retrieval.json) to publish/export."""
    return _retrieval_fixture.shared_out(tmp_path_factory)
