"""Where sweep tasks run: in process, on a local process pool, or on a Dask cluster.

Every backend takes the same pure tasks (a plain-data payload in, a plain-data result out; see
:func:`femld.sweep.runner.run_task`) and yields ``(key, result)`` pairs in completion order.
Which backend ran a task never changes its result.

* :class:`InProcess` runs tasks one after the other in this process (``--workers 1``).
* :class:`ProcessPool` (the default) is a ``concurrent.futures.ProcessPoolExecutor`` with
  ``spawn`` workers limited to one BLAS thread each.  A worker that dies breaks the pool; the
  pool is restarted and the unfinished tasks are submitted again (at most ``max_restarts``
  times).
* :class:`DaskBackend` submits to a ``dask.distributed`` cluster: an existing scheduler
  (``--scheduler tcp://HOST:PORT`` or ``DASK_SCHEDULER_ADDRESS``), a :class:`LocalCluster` it
  starts (``--local-cluster N``) or a given ``Client``.  A task whose worker is lost is re-run
  elsewhere by the scheduler (up to ``distributed.scheduler.allowed-failures`` times) and a task
  that raises is retried ``retries`` times.  Workers of an external cluster need femld
  installed (the task function is sent by reference).
"""

from __future__ import annotations

import contextlib
import os
import uuid
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import SceneError

__all__ = ["Backend", "InProcess", "ProcessPool", "DaskBackend", "make_backend"]

Task = tuple[str, dict[str, Any]]

#: environment of pool workers: one BLAS/OpenMP thread each (what dask's nanny also sets)
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class Backend(ABC):
    """Runs pure tasks; subclasses implement :meth:`run`."""

    name = "backend"
    workers: int | None = None

    @abstractmethod
    def run(self, fn: Callable[[dict], dict], tasks: Iterable[Task]) -> Iterator[tuple[str, dict]]:
        """Run ``fn`` on every task; yield ``(task key, result)`` as each finishes."""

    def describe(self) -> str:
        if self.workers is None:
            return self.name
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release the backend's resources (worker processes, a cluster)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InProcess(Backend):
    """Sequential, in this process."""

    name = "in-process"
    workers = 1

    def describe(self) -> str:
        return self.name

    def run(self, fn, tasks):
        for key, payload in tasks:
            yield key, fn(payload)


@contextlib.contextmanager
def _worker_env():
    """Set single-thread BLAS variables (unless the user set them) while workers spawn."""
    added = {k: v for k, v in _WORKER_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


class ProcessPool(Backend):
    """``concurrent.futures.ProcessPoolExecutor`` with ``workers`` spawned processes."""

    name = "process pool"

    def __init__(self, workers: int | None = None, max_restarts: int = 3):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.max_restarts = max_restarts
        self.restarts = 0  # pool restarts after a worker died, over this backend's life

    def run(self, fn, tasks):
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        todo = dict(tasks)
        n = min(self.workers, max(1, len(todo)))
        restarts = 0
        while todo:
            with _worker_env():
                ex = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"))
                futs = {ex.submit(fn, payload): key for key, payload in todo.items()}
            broken = False
            finished = 0
            try:
                pending = set(futs)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        try:
                            res = f.result()
                        except BrokenProcessPool:
                            broken = True
                            continue
                        key = futs[f]
                        del todo[key]
                        finished += 1
                        yield key, res
                    if broken:
                        break
            finally:
                ex.shutdown(wait=not broken and not todo, cancel_futures=True)
            if broken:
                restarts += 1
                self.restarts += 1
                if finished == 0:
                    raise RuntimeError(
                        "the sweep's worker processes died before finishing any task: out of "
                        "memory, or a script that calls femld.sweep without an "
                        "`if __name__ == '__main__':` guard (workers are spawned and import the "
                        "main module); use workers=1 to run in this process"
                    )
                if restarts > self.max_restarts:
                    raise RuntimeError(
                        f"the process pool broke {restarts} times (a worker died, e.g. out of "
                        f"memory); {len(todo)} tasks were not finished"
                    )


class DaskBackend(Backend):
    """Submit tasks to a ``dask.distributed`` cluster.

    ``timeout`` (seconds from submission) bounds the whole run: waiting longer for a result
    raises ``TimeoutError`` and the unfinished tasks are cancelled.
    """

    name = "dask"

    def __init__(
        self,
        address: str | None = None,
        *,
        client=None,
        local_workers: int | None = None,
        retries: int = 2,
        silence_logs: int | None = None,
        timeout: float | None = None,
    ):
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - depends on the environment
            raise SceneError(
                "the Dask backend needs dask.distributed; install it with "
                "pip install 'femld[sweep]' (or pip install 'dask[distributed]')"
            ) from None
        self.retries = retries
        self.timeout = timeout
        self._own_client = self._own_cluster = None
        if client is not None:
            self.client = client
        elif local_workers is not None:
            import logging

            kw = {} if silence_logs is None else {"silence_logs": silence_logs}
            self._own_cluster = LocalCluster(
                n_workers=int(local_workers),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                host="127.0.0.1",
                # no dashboard; the scheduler's small HTTP server (health, metrics) on a free
                # loopback port instead of 8787, so several clusters can run side by side
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                **({"silence_logs": logging.ERROR} | kw),
            )
            self.client = self._own_client = Client(self._own_cluster)
            self.name = "dask LocalCluster"
        else:
            address = address or os.environ.get("DASK_SCHEDULER_ADDRESS")
            if not address:
                raise SceneError(
                    "the Dask backend needs a scheduler address: --scheduler tcp://HOST:PORT "
                    "or DASK_SCHEDULER_ADDRESS"
                )
            try:
                self.client = self._own_client = Client(address, timeout="30s")
            except (OSError, TimeoutError) as e:
                raise SceneError(f"cannot reach the Dask scheduler at {address!r}: {e}") from None
            self.name = f"dask {address}"
        try:
            self.workers = len(self.client.scheduler_info().get("workers", {})) or None
        except Exception:  # noqa: BLE001 - informative only
            self.workers = None

    def run(self, fn, tasks):
        from distributed import as_completed

        token = uuid.uuid4().hex[:10]
        keys = {}
        futs = []
        for key, payload in tasks:
            f = self.client.submit(
                fn, payload, key=f"femld-sweep-{token}-{key}", retries=self.retries, pure=False
            )
            keys[f.key] = key
            futs.append(f)
        remaining = set(futs)
        try:
            for f in as_completed(futs, timeout=self.timeout):
                res = f.result()
                remaining.discard(f)
                yield keys[f.key], res
                f.release()
        finally:
            if remaining:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(remaining))

    def close(self):
        import logging

        log = logging.getLogger("distributed")
        level = log.level
        if self._own_cluster is not None:
            log.setLevel(max(level, logging.WARNING))  # no INFO chatter from shutting down
        try:
            if self._own_client is not None:
                with contextlib.suppress(Exception):
                    self._own_client.close()
            if self._own_cluster is not None:
                with contextlib.suppress(Exception):
                    self._own_cluster.close()
        finally:
            log.setLevel(level)
        self._own_client = self._own_cluster = None


def make_backend(
    backend=None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    local_cluster: int | None = None,
) -> tuple[Backend, bool]:
    """Backend from the user's choice; returns ``(backend, owned)`` (owned: close it after).

    ``backend`` may be a :class:`Backend`, a ``distributed.Client``, a scheduler address
    (``tcp://...``), or one of ``"auto"``, ``"in-process"``, ``"pool"``, ``"dask"``,
    ``"local-cluster"``.  ``auto`` (or None) picks: ``scheduler`` or ``local_cluster`` if given,
    else ``workers`` if given, else ``DASK_SCHEDULER_ADDRESS`` if set, else a process pool of
    ``os.cpu_count()`` workers; ``workers == 1`` runs in process.
    """
    chosen = [x is not None for x in (workers, scheduler, local_cluster)]
    if sum(chosen) > 1:
        raise SceneError("give at most one of --workers, --scheduler and --local-cluster")
    for name, v in (("workers", workers), ("local-cluster", local_cluster)):
        if v is not None and int(v) < 1:
            raise SceneError(f"--{name} {v}: give a positive number of workers")
    if isinstance(backend, Backend):
        return backend, False
    if backend is not None and not isinstance(backend, str):
        if type(backend).__name__ == "Client":
            return DaskBackend(client=backend), True
        raise SceneError(f"unknown sweep backend {backend!r}")
    b = (backend or "auto").lower()
    if b.startswith(("tcp://", "tls://", "ucx://", "inproc://", "ws://", "wss://")):
        return DaskBackend(backend), True
    if b == "auto":
        if scheduler is not None:
            return DaskBackend(scheduler), True
        if local_cluster is not None:
            return DaskBackend(local_workers=local_cluster), True
        if workers is None and os.environ.get("DASK_SCHEDULER_ADDRESS"):
            return DaskBackend(), True
        b = "in-process" if workers == 1 else "pool"
    if b in ("in-process", "inprocess", "serial"):
        return InProcess(), True
    if b in ("pool", "local", "process", "processes"):
        return (InProcess() if workers == 1 else ProcessPool(workers)), True
    if b == "dask":
        return DaskBackend(scheduler), True
    if b in ("local-cluster", "localcluster"):
        return DaskBackend(local_workers=local_cluster or workers or os.cpu_count()), True
    raise SceneError(
        f"unknown sweep backend {backend!r}; use auto, in-process, pool, dask, local-cluster or "
        "a scheduler address tcp://HOST:PORT"
    )
