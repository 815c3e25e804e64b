"""The ``dask`` engine of :func:`fadi_mj.studies.sweep.run_sweep`: one task per point on a
``dask.distributed`` cluster.

The cluster is the scheduler at an address (``--scheduler tcp://host:8786`` or the environment
variable ``DASK_SCHEDULER_ADDRESS``) or, with none, a ``LocalCluster`` of worker processes
(one thread each) started for the sweep and closed after it. Each point is
:func:`fadi_mj.studies.sweep.run_point` of its task (a small dict: the scenario and the
overrides), so a worker needs fadi-mj installed and nothing else: the scenario files are read
on the worker (a built-in name, or a path it can read). A worker that dies while running
points costs only those points: the scheduler runs them again on another worker, up to
``distributed.scheduler.allowed-failures`` times (3 by default), and a point that still cannot
finish is a ``failed`` row naming the last worker lost.

Dask is an optional extra (``pip install "fadi-mj[dask]"``); this module imports it only
when a sweep runs on it, so :mod:`fadi_mj.studies.sweep` imports without it.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
import uuid
from collections.abc import Sequence
from typing import Any

from ...signals import ignore_interrupts
from .local import default_jobs
from .point import lost_row, run_point
from .result import EngineRun, Progress
from .spec import SweepError

#: The one line printed where the extra is missing.
MISSING = ('--engine dask needs dask.distributed, which is not installed: '
           'pip install "fadi-mj[dask]"')
#: The environment variable that names the scheduler when --scheduler is not given (the one
#: Dask itself reads).
ADDRESS_VARIABLE = "DASK_SCHEDULER_ADDRESS"


def require() -> None:
    """Raise :class:`~fadi_mj.studies.sweep.SweepError` (:data:`MISSING`) if ``distributed`` cannot
    be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise SweepError(MISSING) from None


def scheduler_address(scheduler: str | None = None) -> str | None:
    """The scheduler to use: ``scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None (an
    embedded ``LocalCluster``)."""
    if scheduler is not None:
        if not scheduler.strip():
            raise SweepError("--scheduler: empty address (expected e.g. tcp://host:8786)")
        return scheduler.strip()
    return os.environ.get(ADDRESS_VARIABLE, "").strip() or None


class _ShutdownHeartbeat(logging.Filter):
    """Drops the one record a worker of the embedded cluster logs when its heartbeat finds
    the scheduler gone: that scheduler lives in the sweep's own process and goes only when
    the sweep closes the cluster (after the last point, or on Ctrl-C), so the record and its
    traceback are shutdown noise, never a failure of a point (those come back through the
    futures)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.getMessage() != "Failed to communicate with scheduler during heartbeat."


def dask_setup(worker: Any) -> None:
    """Preload of the embedded cluster's workers: ignore SIGINT, and drop the heartbeat's
    shutdown noise (:class:`_ShutdownHeartbeat`).

    Ctrl-C reaches the whole process group, worker processes included; the sweep (the
    parent) alone decides what it means (keep the finished rows, cancel the rest, close the
    cluster), as the local engine's workers do.
    """
    ignore_interrupts()
    logging.getLogger("distributed.worker").addFilter(_ShutdownHeartbeat())


def _killed_worker(exc: BaseException) -> str | None:
    """The address of the last worker lost while running the task, if ``exc`` is Dask's
    ``KilledWorker`` (the scheduler gave up on the point); None for another error."""
    if type(exc).__name__ != "KilledWorker":
        return None
    last = getattr(exc, "last_worker", None)
    return str(getattr(last, "address", None) or last or "unknown")


def _erred_row(task: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """The ``failed`` row of a point whose task erred."""
    where = _killed_worker(exc)
    if where is None:
        return lost_row(task, f"{type(exc).__name__}: {exc}")
    n = getattr(exc, "allowed_failures", None)
    times = f"{n + 1} times" if isinstance(n, int) else "every time it ran"
    return lost_row(task, f"the worker running this point was lost {times} (last: dask "
                          f"worker {where}); not run again")


def _keep_finished(futures: Sequence[Any], seen: set[Any], rows: list[dict[str, Any]],
                   timeout: float = 2.0) -> None:
    """Append to ``rows`` the results of the ``futures`` finished but not yet yielded by
    ``as_completed`` (an interrupt lands between the two): a point whose result reached
    the client is kept, not cancelled. Fetching them takes ``timeout`` [s] at most."""
    done = [f for f in futures if f.key not in seen and f.status == "finished"]
    end = time.monotonic() + timeout
    for fut in done:
        try:
            rows.append(fut.result(timeout=max(end - time.monotonic(), 0.01)))
        except Exception:  # gone with its worker or past the timeout: it is cancelled
            continue
        seen.add(fut.key)


#: Seconds to reach a scheduler (a server that is not Dask never answers its handshake),
#: and seconds for a scheduler without workers to get one before the sweep gives up.
CONNECT_TIMEOUT_S, WORKERS_TIMEOUT_S = 10.0, 60.0


def _connect(address: str | None, jobs: int, workers_timeout: float | None = None
             ) -> tuple[Any, Any, int]:
    """A client of the scheduler at ``address`` or of a new ``LocalCluster`` of ``jobs``
    processes; the cluster (None for an address) and the number of worker threads.

    Raises
    ------
    SweepError
        ``address`` cannot be reached within :data:`CONNECT_TIMEOUT_S` (no server there, or a
        server that is not a Dask scheduler), or has no worker after ``workers_timeout`` [s]
        (default :data:`WORKERS_TIMEOUT_S`).
    """
    connect_timeout = CONNECT_TIMEOUT_S
    if workers_timeout is None:
        workers_timeout = WORKERS_TIMEOUT_S
    from distributed import Client, LocalCluster

    if address is None:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               silence_logs=logging.ERROR, preload=[__name__])
        try:
            return Client(cluster), cluster, jobs
        except BaseException:
            cluster.close()
            raise
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:
        scheme, where = parse_address(address)
        get_backend(scheme)  # a scheme distributed knows
        if scheme in ("tcp", "tls"):
            parse_host_port(where, 8786)  # a port, where one is given, is a number
    except (ValueError, TypeError) as exc:
        raise SweepError(f"--scheduler {address}: not an address ({exc}; expected e.g. "
                         f"tcp://host:8786)") from None
    try:
        client = Client(address, timeout=connect_timeout)
    except Exception as exc:  # OSError, TimeoutError, or what a server that is not Dask sends
        why = (f"no Dask scheduler answered within {connect_timeout:g} s"
               if isinstance(exc, (TimeoutError, OSError)) else
               f"the server there is not a Dask scheduler: reading its reply raised "
               f"{type(exc).__name__}")
        raise SweepError(f"--scheduler {address}: cannot connect ({why})") from None
    try:
        client.wait_for_workers(1, timeout=workers_timeout)
    except (TimeoutError, OSError):
        client.close()
        raise SweepError(f"--scheduler {address}: the scheduler has no workers after "
                         f"{workers_timeout:g} s (start some: dask worker {address})") from None
    except BaseException:  # Ctrl-C while waiting: no client is left open
        client.close()
        raise
    n = sum(client.nthreads().values())
    return client, None, n


#: Where a lost scheduler's tracebacks are logged: the client's attempts to reconnect, and
#: asyncio's "Task exception was never retrieved" for its closed comms.
_NOISY_LOGGERS = ("distributed.client", "asyncio", "tornado.application")


class _ConnectionNoise(logging.Filter):
    """Drops the tracebacks of a lost scheduler's closed connections (:data:`_NOISY_LOGGERS`):
    the sweep says on one line that the scheduler was lost (``EngineRun.stopped``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not (exc is not None and (isinstance(exc, (OSError, asyncio.CancelledError))
                                         or type(exc).__name__ == "CommClosedError"))


def run_dask(tasks: Sequence[dict[str, Any]], jobs: int | None, scheduler: str | None,
             progress: Progress | None = None, retries: int = 2,
             into: EngineRun | None = None, workers_timeout: float | None = None
             ) -> EngineRun:
    """Run ``tasks`` as Dask tasks of :func:`~fadi_mj.studies.sweep.run_point`; the rows as they
    complete.

    Parameters
    ----------
    tasks
        :meth:`Sweep.tasks <fadi_mj.studies.sweep.Sweep.tasks>`.
    jobs
        Worker processes of the embedded cluster (default: every core); unused with a
        scheduler.
    scheduler
        The scheduler's address; None: ``$DASK_SCHEDULER_ADDRESS``, or an embedded
        ``LocalCluster``.
    progress
        ``progress(done, total, row)`` as each point completes.
    retries
        ``retries`` of each task (a task that raises is run again; :func:`run_point` returns
        a row instead of raising, so this covers the worker's side, e.g. a failed import).
        The points of a worker that dies are run again by the scheduler whatever this is.
    into
        The :class:`~fadi_mj.studies.sweep.EngineRun` to fill as rows complete (so that an
        interrupt while the cluster closes loses none).
    workers_timeout
        Seconds a scheduler without workers has to get one (default
        :data:`WORKERS_TIMEOUT_S`).

    Returns
    -------
    EngineRun
        The rows finished; on Ctrl-C (KeyboardInterrupt) the rest are cancelled and the
        rows finished so far returned (``interrupted``), also when the interrupt lands
        while the client or the cluster closes. A scheduler lost mid-sweep ends it with the
        rows finished and ``stopped`` saying so.

    Raises
    ------
    SweepError
        The scheduler cannot be reached or has no workers (:func:`_connect`).
    """
    require()
    from distributed import as_completed

    noise = _ConnectionNoise()
    logs = [logging.getLogger(name) for name in _NOISY_LOGGERS]
    for log in logs:
        log.addFilter(noise)
    try:
        return _run(tasks, jobs, scheduler, progress, retries, into, workers_timeout,
                    as_completed)
    finally:
        for log in logs:
            log.removeFilter(noise)


#: How often [s] :func:`_completed` looks at the client while no future completes.
POLL_S = 0.1


def _completed(done: Any, client: Any) -> Any:
    """``done``'s (future, result) pairs as they complete (``distributed.as_completed``),
    ending when none is pending, or when the client has closed with some still pending: a
    client that could not reconnect to a lost scheduler closes, and ``as_completed`` can then
    wait for ever on futures it never hears of again (dask/distributed#2571); those are
    left in ``done.count()``."""
    import time

    while True:
        if done.has_ready():
            yield next(done)
        elif done.is_empty():
            return
        elif client.status in ("closing", "closed", "failed"):
            return
        else:
            time.sleep(POLL_S)


def _run(tasks: Sequence[dict[str, Any]], jobs: int | None, scheduler: str | None,
         progress: Progress | None, retries: int, into: EngineRun | None,
         workers_timeout: float | None, as_completed: Any) -> EngineRun:
    """:func:`run_dask`'s body, with the client's connection noise filtered."""

    address = scheduler_address(scheduler)
    client, cluster, n = _connect(address, jobs or default_jobs(), workers_timeout)
    token = uuid.uuid4().hex[:8]  # keys of their own on a shared cluster
    run = into if into is not None else EngineRun([], 0)
    rows, lost = run.rows, run.lost
    run.jobs = n
    interrupted = False
    futures: list[Any] = []
    seen: set[Any] = set()
    try:
        futures = client.map(run_point, list(tasks), key=[
            f"fadi-mj-point-{t['point']}-{token}" for t in tasks], pure=False, retries=retries)
        task_of = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        cancelled = 0
        done = as_completed(futures, with_results=True, raise_errors=False)
        for fut, result in _completed(done, client):
            # What the result is, not the future's status now: a row gathered before its
            # worker died (status "lost" since) is still the point's row.
            if isinstance(result, dict):
                row = result
            elif isinstance(result, BaseException):  # cancelled: only a lost scheduler
                cancelled += 1  # cancels here (Ctrl-C cancels below); drain the rest, so
                continue  # that every row already gathered is kept
            else:  # erred: the workers that ran it died, or the task raised
                exc = fut.exception()
                task = task_of[fut.key]
                row = _erred_row(task, exc)
                where = _killed_worker(exc)
                if where is not None:
                    lost.append({"worker": where, "point": task["point"],
                                 "cause": "died while running it", "rerun": False})
            rows.append(row)
            seen.add(fut.key)
            fut.release()
            if progress is not None:
                progress(len(rows), len(tasks), row)
        cancelled += done.count()  # pending when the client gave its scheduler up
        if cancelled:
            where = f"at {address}" if address else "of the embedded cluster"
            run.stopped = (f"the Dask scheduler {where} was lost after {len(rows)} of "
                           f"{len(tasks)} points")
    except KeyboardInterrupt:
        interrupted = True
        try:
            _keep_finished(futures, seen, rows)
            client.cancel(futures)
        except KeyboardInterrupt:  # a second Ctrl-C: cancel without waiting for more rows
            client.cancel(futures)
        except Exception:  # pragma: no cover - the cluster is going anyway
            pass
    finally:
        for close in (client.close, *((cluster.close,) if cluster is not None else ())):
            try:
                close()
            except KeyboardInterrupt:  # while closing: close the rest, keep the rows
                interrupted = True
    run.interrupted = run.interrupted or interrupted
    return run
