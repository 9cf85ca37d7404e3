"""Engines: where shard jobs run. ``local`` runs them in this process, ``ray`` on Ray Data workers.

Both engines run the *same* job function on the *same* shard plan and return results in shard
order, so every number downstream (latents, scores, top-k, manifests) is bit-identical between
them: results never depend on how the work was spread. Jobs are picklable callables
``job(item) -> result``; a failed item is retried ``max_retries`` times on either engine (Ray: a
task retry on another worker), and jobs that write to a :class:`ShardStore` skip finished shards,
so a re-run after a crash resumes instead of recomputing.
"""

from __future__ import annotations

import os
import pickle
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from hsr_curate.console import info, progress
from hsr_curate.errors import ConfigError, HsrError

if TYPE_CHECKING:
    from hsr_curate.config import EngineConfig

ENGINES = ("local", "ray")
#: environment the workers inherit (thread policy, offline mode, the shared cache)
_FORWARD_ENV = ("OMP_WAIT_POLICY", "HF_HUB_OFFLINE", "HSR_CURATE_CACHE", "XDG_CACHE_HOME", "SVT_LOG")


class Engine(Protocol):
    name: str

    def map(self, job: Callable[[Any], Any], items: Sequence[Any], desc: str = "") -> list[Any]:
        """``[job(item) for item in items]``, in item order."""
        ...

    def fold(
        self,
        job: Callable[[Any], Any],
        items: Sequence[Any],
        fold: Callable[[Any, Any], Any],
        init: Any,
        desc: str = "",
    ) -> Any:
        """Fold results into ``init`` as they finish (any order; ``fold`` must be order-free), so
        memory holds the accumulator and one result instead of every shard's result."""
        ...


class LocalEngine:
    """In-process, one item after another (the reference every other engine must equal)."""

    name = "local"

    def __init__(self, max_retries: int = 2) -> None:
        self.max_retries = max_retries

    def _results(self, job, items, desc: str) -> Iterator[tuple[int, Any]]:
        with progress() as bar:
            task = bar.add_task(desc or "shards", total=len(items), status="")
            for i, item in enumerate(items):
                yield i, _with_retries(job, item, self.max_retries)
                bar.update(task, advance=1)

    def map(self, job: Callable[[Any], Any], items: Sequence[Any], desc: str = "") -> list[Any]:
        return [r for _, r in self._results(job, items, desc)]

    def fold(self, job, items, fold, init, desc: str = ""):
        return _fold(self._results(job, items, desc), fold, init)


def _fold(results: Iterator[tuple[int, Any]], fold, init):
    acc = init
    for _, r in results:
        acc = fold(acc, r)
    return acc


def _with_retries(job, item, retries: int):
    for attempt in range(retries + 1):
        try:
            return job(item)
        except HsrError:
            raise  # bad input: retrying cannot help
        except Exception as e:  # noqa: BLE001 - any transient failure of one shard
            if attempt == retries:
                raise
            info(f"shard job failed ({e.__class__.__name__}: {e}); retry {attempt + 1}/{retries}")
    raise AssertionError("unreachable")


class _Call:
    """Ray Data row function: run ``job`` on item ``row['i']``, return the pickled result."""

    def __init__(self, job, items) -> None:
        self.job, self.items = job, items

    def __call__(self, row: dict) -> dict:
        i = int(row["i"])
        return {"i": i, "result": pickle.dumps(self.job(self.items[i]))}


class RayEngine:
    """Ray Data over the item list: one block per item, ``workers`` tasks at a time.

    ``address``: an existing cluster (``ray://...`` or ``auto``); none starts a local one with
    ``workers`` CPUs. Workers must import ``hsr_curate`` (install it on the cluster image).
    """

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, max_retries: int = 2) -> None:
        self.workers = workers
        self.address = address
        self.max_retries = max_retries

    def _init(self):
        try:
            import ray
        except ImportError as e:
            raise ConfigError("--engine ray: needs Ray; pip install 'hsr-curate[ray]'") from e
        if not ray.is_initialized():
            env = {k: os.environ[k] for k in _FORWARD_ENV if k in os.environ}
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": env},
            }
            if self.address:
                kwargs["address"] = self.address
            else:
                kwargs["num_cpus"] = self.workers or os.cpu_count() or 1
            ray.init(**kwargs)
        return ray

    def _rows(self, job, items):
        """Ray Data stream of ``{"i", "result"}`` rows, one task per item, retried on failure."""
        self._init()
        import ray.data

        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False
        ctx.print_on_execution_start = False
        ds = ray.data.from_items([{"i": i} for i in range(len(items))], override_num_blocks=len(items))
        compute = ray.data.TaskPoolStrategy(size=self.workers) if self.workers else None
        with warnings.catch_warnings():  # task retry options have no named parameter in Ray Data yet
            warnings.simplefilter("ignore", DeprecationWarning)
            mapped = ds.map(
                _Call(job, items),
                compute=compute,
                num_cpus=1,
                max_retries=self.max_retries,
                retry_exceptions=True,
            )
        return mapped.iter_rows()

    def _results(self, job, items, desc: str) -> Iterator[tuple[int, Any]]:
        """``(item index, result)`` as tasks finish; every item must come back."""
        items = list(items)
        if not items:
            return
        n = 0
        with progress() as bar:
            task = bar.add_task(f"{desc or 'shards'} (ray)", total=len(items), status="")
            for row in self._rows(job, items):
                yield int(row["i"]), pickle.loads(row["result"])
                n += 1
                bar.update(task, advance=1)
        if n != len(items):
            raise HsrError(f"ray engine: {len(items) - n} of {len(items)} shards returned nothing")
        info(f"ray: {n} {desc or 'shards'} done")

    def map(self, job: Callable[[Any], Any], items: Sequence[Any], desc: str = "") -> list[Any]:
        out: list[Any] = [None] * len(items)
        for i, r in self._results(job, items, desc):
            out[i] = r
        return out

    def fold(self, job, items, fold, init, desc: str = ""):
        return _fold(self._results(job, items, desc), fold, init)


def get_engine(name: str = "local", workers: int | None = None, address: str | None = None) -> Engine:
    """``--engine`` / ``--workers`` / ``--ray-address`` → an engine."""
    if name == "local":
        return LocalEngine()
    if name == "ray":
        return RayEngine(workers=workers, address=address)
    raise ConfigError(f"--engine: unknown engine '{name}' (choose from {', '.join(ENGINES)})")


def engine_from(cfg: EngineConfig) -> Engine:
    """The engine an ``EngineConfig`` names (``--engine`` and friends after config resolution)."""
    return get_engine(cfg.name, workers=cfg.workers, address=cfg.address)
