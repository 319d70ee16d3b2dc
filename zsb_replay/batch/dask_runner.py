"""Running a batch's per-log tasks on a Dask distributed cluster (``--scheduler``).

Each log is one task, :func:`zsb_replay.batch.worker.process_log` on a
:class:`~zsb_replay.batch.worker.LogTask`, so the outputs, the summary, the skip logic and
the exit codes are those of the process pool. ``--scheduler local`` starts a
``LocalCluster`` on 127.0.0.1 (``--jobs`` single-threaded worker processes, no dashboard);
any other value is the address of a running scheduler (``tcp://host:8786``).

**Shared storage.** Tasks carry absolute paths and the workers read the logs and write the
outputs themselves: ARCHIVE and OUTDIR must be the same paths on every worker (one
machine, or a shared file system mounted at the same place), and every worker needs
zsb-replay (same version) installed. The client only plans, collects the outcomes and
writes the summary.

On Ctrl-C the tasks not yet started are cancelled; a task already running on a remote
worker finishes there (its outputs are written atomically, so they are complete or
absent, and the next run picks them up). A LocalCluster is shut down with its workers and
the temporary files of the logs in flight are removed.

dask is an optional extra: ``pip install 'zsb-replay[dask]'``.
"""

from __future__ import annotations

import importlib
import logging
import uuid
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import Any

from ..errors import ConfigError
from .worker import LogOutcome, LogTask, process_log, remove_temporaries

__all__ = ["DaskExecutor", "require_distributed"]

logger = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'zsb-replay[dask]'"


def require_distributed() -> None:
    """Check that dask.distributed can be imported.

    Raises:
        ConfigError: It cannot; the message says how to install it.
    """
    try:
        importlib.import_module("distributed")
    except ImportError as exc:
        raise ConfigError(
            f"needs Dask distributed, which is not installed ({exc}); {INSTALL_HINT}",
            key="--scheduler",
        ) from None


class DaskExecutor:
    """Runs log tasks on a Dask cluster (context manager).

    Args:
        scheduler: ``"local"`` for a LocalCluster on 127.0.0.1, else a scheduler address.
        jobs: Worker processes of a LocalCluster (ignored for an existing cluster).
        timeout_s: How long to wait for the scheduler to answer (s).
    """

    def __init__(self, scheduler: str, jobs: int, *, timeout_s: float = 30.0) -> None:
        self.scheduler = scheduler
        self.jobs = max(1, jobs)
        self.timeout_s = timeout_s
        self._cluster: Any = None
        self._client: Any = None
        self._futures: dict[Any, LogTask] = {}

    def __enter__(self) -> DaskExecutor:
        require_distributed()
        distributed: Any = importlib.import_module("distributed")
        Client, LocalCluster = distributed.Client, distributed.LocalCluster  # noqa: N806

        try:
            if self.scheduler == "local":
                self._cluster = LocalCluster(
                    n_workers=self.jobs,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    scheduler_port=0,
                    dashboard_address=None,
                    worker_dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
                self._client = Client(self._cluster, timeout=self.timeout_s)
            else:
                self._client = Client(self.scheduler, timeout=self.timeout_s)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            self._shutdown()
            where = "a LocalCluster" if self.scheduler == "local" else f"{self.scheduler!r}"
            raise ConfigError(
                f"cannot reach the Dask scheduler at {where}: {type(exc).__name__}: {exc}; "
                "check the address (tcp://host:8786) and that the scheduler runs",
                key="--scheduler",
            ) from None
        logger.info("dask: %s", self._client)
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        held = list(self._futures.values())
        self._shutdown()
        if t is not None:
            for task in held:
                remove_temporaries([task.output, task.report_path, task.sidecar])

    def _shutdown(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            if self._futures:
                try:
                    client.cancel(list(self._futures), force=True)
                except Exception as exc:  # pragma: no cover - best effort on the way out
                    logger.debug("dask: cancel failed: %s", exc)
            try:
                client.close(timeout=self.timeout_s)
            except Exception as exc:  # pragma: no cover
                logger.debug("dask: client close failed: %s", exc)
        if cluster is not None:
            try:
                cluster.close(timeout=self.timeout_s)
            except Exception as exc:  # pragma: no cover
                logger.debug("dask: cluster close failed: %s", exc)
        self._futures = {}

    def in_flight(self) -> list[LogTask]:
        """The tasks submitted and not finished (queued or running)."""
        return list(self._futures.values())

    def run(self, tasks: Sequence[LogTask]) -> Iterator[LogOutcome]:
        """Submit every task; yield the outcomes in completion order."""
        as_completed: Any = importlib.import_module("distributed").as_completed

        assert self._client is not None, "use DaskExecutor as a context manager"
        batch = uuid.uuid4().hex[:8]
        for i, task in enumerate(tasks):
            future = self._client.submit(
                process_log, task, key=f"zsb-replay-{batch}-{i}", pure=False, retries=0
            )
            self._futures[future] = task
        for future in as_completed(list(self._futures)):
            task = self._futures.pop(future)
            try:
                outcome: LogOutcome = future.result()
            except Exception as exc:
                # The task itself never raises; this is the cluster failing it (a worker
                # that died, KilledWorker, a lost connection).
                outcome = LogOutcome(
                    rel=task.rel,
                    status="crash",
                    result="crash",
                    message=f"internal error: Dask could not run the task: "
                    f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                )
            yield outcome
