"""Trial pools: run independent trials on local processes (the default) or on a Ray cluster.

Every experiment hands its trials to ``pool.map(fn, items)``, which returns ``fn(item)`` for
each item in item order. A trial's randomness comes from its item (its seed derives from the
trial index), never from the worker that ran it, so the results are the same under every
pool and any number of workers.

``fn`` must be a module-level function and the items picklable. Workers live as long as the
pool, so what a worker caches (a scene's system, a loaded checkpoint) serves every trial it
runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import sys
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

from tqdm import tqdm

from toolkit import ArgumentError, UnknownNameError

T = TypeVar("T")
R = TypeVar("R")

POOLS: tuple[str, ...] = ("local", "ray")
CONTEXTS: tuple[str, ...] = ("fork", "spawn")


class TrialPool(Protocol):
    """Runs independent calls; results in item order.

    Attributes:
        name: ``local`` or ``ray``.
        workers: Calls that run at the same time (Ray: the CPUs of the cluster).
    """

    name: str
    workers: int

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str = "") -> list[R]:
        """``[fn(item) for item in items]``, run in parallel; an exception in a call is raised
        here."""
        ...

    def close(self) -> None:
        """Stop the workers (and a Ray instance this executor started)."""
        ...


class _Progress:
    """A tqdm bar on stderr over ``n`` calls (none when disabled)."""

    def __init__(self, n: int, desc: str, enabled: bool) -> None:
        self.bar = tqdm(
            total=n,
            desc=desc or "trials",
            unit="trial",
            file=sys.stderr,
            leave=False,
            disable=not enabled,
        )

    def update(self) -> None:
        self.bar.update()

    def close(self) -> None:
        self.bar.close()


class LocalTrialPool:
    """Local processes (``concurrent.futures`` with the ``fork`` or ``spawn`` context); one
    worker runs the calls in this process.

    Args:
        workers: Processes (default 2, this machine's cores).
        context: ``fork`` (default; workers inherit what this process has loaded) or ``spawn``
            (a fresh interpreter per worker; needs importable functions).
        progress: Show a progress bar.
    """

    name = "local"

    def __init__(self, workers: int = 2, context: str = "fork", progress: bool = True) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ArgumentError("--workers", f"must be a positive integer, got {workers!r}")
        if context not in CONTEXTS:
            raise UnknownNameError("process context", context, CONTEXTS)
        self.workers = workers
        self.context = context
        self.progress = progress
        self._pool: cf.ProcessPoolExecutor | None = None

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str = "") -> list[R]:
        items = list(items)
        bar = _Progress(len(items), desc, self.progress)
        try:
            if self.workers == 1 or len(items) <= 1:
                out = []
                for item in items:
                    out.append(fn(item))
                    bar.update()
                return out
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(
                    self.workers, mp_context=mp.get_context(self.context)
                )
            futures = {self._pool.submit(fn, item): i for i, item in enumerate(items)}
            results: list[Any] = [None] * len(items)
            try:
                for fut in cf.as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update()
            except BaseException:
                self._terminate()  # an error or Ctrl-C: the other trials are not wanted
                raise
            return results
        finally:
            bar.close()

    def _terminate(self) -> None:
        """Stop the workers now, running trials included (``shutdown`` would wait for them)."""
        if self._pool is None:
            return
        processes = dict(getattr(self._pool, "_processes", None) or {})  # no public handle
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes.values():
            proc.kill()
        for proc in processes.values():
            proc.join()
        self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalTrialPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _apply(fn: Callable[[Any], Any], item: Any) -> Any:
    return fn(item)


class RayTrialPool:
    """Ray tasks, one CPU each. Without ``address`` a local Ray instance with ``num_cpus`` CPUs
    is started (and stopped by `close`); with one (``HOST:PORT``, or ``auto``) the executor
    joins that cluster, whose nodes need this package installed. A Ray session that is already
    running is used as it is.

    Raises:
        ArgumentError: ray is not installed, or the cluster cannot be reached.
    """

    name = "ray"

    def __init__(
        self, address: str | None = None, num_cpus: int = 2, progress: bool = True
    ) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ArgumentError(
                "--executor", "ray is not installed (pip install 'manip4care-plus[ray]')"
            ) from exc
        if isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1:
            raise ArgumentError("--workers", f"must be a positive integer, got {num_cpus!r}")
        self._ray = ray
        self.progress = progress
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            try:
                if address:
                    ray.init(address=address, **kwargs)
                else:
                    ray.init(num_cpus=num_cpus, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
                raise ArgumentError("--address", f"cannot start or join Ray: {first}") from exc
            self._started = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1)(_apply)

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str = "") -> list[R]:
        ray = self._ray
        refs = [self._remote.remote(fn, item) for item in items]
        bar = _Progress(len(refs), desc, self.progress)
        try:
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                ray.get(done)  # raise a failed call's exception now
                bar.update()
            return list(ray.get(refs))
        except ray.exceptions.RayTaskError as exc:
            raise exc.as_instanceof_cause() from None
        except BaseException:
            for r in refs:
                ray.cancel(r)
            raise
        finally:
            bar.close()

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False

    def __enter__(self) -> RayTrialPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_trial_pool(
    name: str = "local",
    address: str | None = None,
    workers: int = 2,
    progress: bool = True,
    context: str = "fork",
) -> LocalTrialPool | RayTrialPool:
    """The executor ``name`` (one of `POOLS`).

    Raises:
        UnknownNameError: an unknown executor.
        ArgumentError: ``address`` with the local executor; Ray missing or unreachable.
    """
    if name not in POOLS:
        raise UnknownNameError("executor", name, POOLS)
    if name == "local":
        if address:
            raise ArgumentError("--address", "only applies to --executor ray")
        return LocalTrialPool(workers, context, progress)
    return RayTrialPool(address, workers, progress)
