"""Where batch work runs: in this process, in worker processes, or on a dask.distributed cluster.

Every batch command maps one pure function over independent items (subjects to fit, study slots to
simulate, recordings to decode, figures to draw). `map_ordered` runs that map with the configured
executor and returns the results **in the order of the items**, so results are identical whatever runs
them:

- ``process`` (default): ``workers`` ≤ 1 runs in this process; more uses a `ProcessPoolExecutor`.
- ``dask``: `distributed.Client` on the scheduler at ``scheduler`` (``tcp://host:8786``), or, without
  one, on a `LocalCluster` of ``workers`` processes bound to loopback that lives for the one map.
  Install with ``pip install "sa-cli[dask]"``.

Functions and items must be picklable (module-level functions, plain data).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, TypeVar

from sa_cli.errors import ConfigError

if TYPE_CHECKING:
    from multiprocessing.context import BaseContext

T = TypeVar("T")
R = TypeVar("R")


class Progress(Protocol):
    """The one progress callback of batch functions (``on_progress=``, ``on_done=``): called with the number
    of units just finished (usually 1), in completion order. A rich bar's advance is one
    (`sa_cli.commands._common.progress_callback`); a library caller may pass any ``f(n)``.
    """

    def __call__(self, n: int, /) -> None: ...

EXECUTORS = ("process", "dask")


@dataclass(frozen=True)
class ExecutorConfig:
    """How a batch command runs its independent items.

    Attributes:
        kind: "process" (worker processes on this machine) or "dask" (dask.distributed).
        workers: processes (process: pool size, 1 = this process; dask: LocalCluster size without a
            scheduler).
        scheduler: dask scheduler address; "" starts a LocalCluster on loopback.
        connect_timeout_s: how long to wait for the scheduler.
    """

    kind: str = "process"
    workers: int = 1
    scheduler: str = ""
    connect_timeout_s: float = 10.0

    def validate(self) -> None:
        """Raises ConfigError for an unknown kind, workers < 1, or a scheduler without dask."""
        if self.kind not in EXECUTORS:
            raise ConfigError(f"--executor must be one of {', '.join(EXECUTORS)}, not {self.kind!r}")
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        if self.scheduler and self.kind != "dask":
            raise ConfigError("--scheduler needs --executor dask")

    @property
    def parallel(self) -> bool:
        """True when items leave this process."""
        return self.kind == "dask" or self.workers > 1


def executor(kind: str = "process", workers: int = 1, scheduler: str | None = None) -> ExecutorConfig:
    """A validated `ExecutorConfig` from command-line values.

    Raises:
        ConfigError: see `ExecutorConfig.validate`.
    """
    cfg = ExecutorConfig(kind=kind, workers=int(workers), scheduler=scheduler or "")
    cfg.validate()
    return cfg


def resolve(workers: int | None, ex: ExecutorConfig | None) -> ExecutorConfig:
    """`ex` when given, else worker processes on this machine (``workers``; None or < 1 → 1)."""
    return ex if ex is not None else ExecutorConfig("process", max(1, int(workers or 1)))


def map_ordered(
    func: Callable[[T], R],
    items: Sequence[T],
    ex: ExecutorConfig | None = None,
    *,
    on_done: Progress | None = None,
    mp_context: BaseContext | None = None,
) -> list[R]:
    """``[func(item) for item in items]``, run by `ex`, results in item order.

    Args:
        func: a picklable function of one item.
        items: the items.
        ex: the executor (default: this process).
        on_done: called with 1 as each item finishes (progress bars), in completion order.
        mp_context: multiprocessing context for the process pool (e.g. ``get_context("spawn")``).

    Returns:
        The results, in the order of `items`.

    Raises:
        ConfigError: dask asked for but not installed, or its scheduler unreachable.
        Whatever `func` raises (the first failure in item order).
    """
    ex = ex or ExecutorConfig()
    items = list(items)
    if not items:
        return []
    if ex.kind == "process":
        if ex.workers <= 1 or len(items) == 1:
            out = []
            for item in items:
                out.append(func(item))
                if on_done:
                    on_done(1)
            return out
        pool = ProcessPoolExecutor(max_workers=min(ex.workers, len(items)), mp_context=mp_context,
                                   initializer=_ignore_sigint)
        try:
            futures = [pool.submit(func, item) for item in items]
            for _ in as_completed(futures):
                if on_done:
                    on_done(1)
            return [f.result() for f in futures]
        except BaseException:
            # Ctrl-C (or a failed item): stop now, not when every queued item has run
            _stop_pool(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return _map_dask(func, items, ex, on_done)


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (it stops the workers), not a traceback each."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued items and terminate the running workers of `pool`."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()


def _map_dask(func: Callable[[T], R], items: list[T], ex: ExecutorConfig,
              on_done: Progress | None) -> list[R]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError('--executor dask needs dask.distributed: pip install "sa-cli[dask]"') from None
    cluster = None
    try:
        if ex.scheduler:
            client = Client(ex.scheduler, timeout=f"{ex.connect_timeout_s}s")
        else:
            cluster = LocalCluster(n_workers=ex.workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
    except OSError as exc:
        if cluster is not None:
            cluster.close()
        raise ConfigError(f"cannot reach the dask scheduler {ex.scheduler or '(local)'}: {exc}") from None
    try:
        # pure=False: every item runs even when two are equal (they may carry different seeds by position)
        futures = client.map(func, items, pure=False)
        for _ in dask_completed(futures):
            if on_done:
                on_done(1)
        return list(client.gather(futures))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
