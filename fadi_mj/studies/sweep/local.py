"""The ``local`` engine: spawned worker processes on this machine, one task at a time each;
a point whose worker died is run again on another."""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any

from ...signals import ignore_interrupts
from .point import lost_row, run_point
from .result import EngineRun, Progress
from .spec import RETRIES


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _serve(conn: Any) -> None:
    """A local worker: run the tasks that come down ``conn``, send each row back; stop at
    None or when the parent is gone.

    Workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent alone
    decides (it keeps the finished rows and terminates the workers).
    """
    ignore_interrupts()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            row = run_point(task)
        except Exception as exc:  # pragma: no cover - run_point returns rows
            row = lost_row(task, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


def exit_cause(exitcode: int | None) -> str:
    """How a process ended, in words: ``killed by SIGKILL``, ``exited with code 1``."""
    if exitcode is None:
        return "stopped answering"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"killed by {name}" + (" (as the out-of-memory killer does)"
                                      if -exitcode == signal.SIGKILL else "")
    return f"exited with code {exitcode}"


class _Worker:
    """One spawned worker process of the local engine and the task it runs."""

    def __init__(self, ctx: Any) -> None:
        from ...signals import deferred_signals

        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child,), daemon=True,
                                name="fadi-mj-sweep-worker")
        # an interrupt in the middle of start() would cut the data a spawned child reads
        # at its start, and it would print a traceback of its own: held until it is sent
        with deferred_signals():
            self.proc.start()
        child.close()
        self.conn = parent
        self.task: dict[str, Any] | None = None
        self.broken = False  # its end of the pipe closed

    def give(self, task: dict[str, Any]) -> bool:
        """Send ``task``; False if the worker is gone."""
        self.task = task
        try:
            self.conn.send(task)
        except (BrokenPipeError, OSError):
            return False
        return True

    def take(self) -> dict[str, Any] | None:
        """The row of the task, if it has come; None if not yet or if the worker died."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            self.broken = True
        return None

    def dead(self) -> bool:
        """True (and the process reaped) if the worker is gone."""
        if self.broken:  # it is exiting
            self.proc.join(10)
        if self.proc.is_alive():
            return False
        self.proc.join()
        return True


def _stop(workers: Sequence[_Worker], now: bool) -> None:
    """Stop the workers: at once (SIGTERM), or after the task each one is given (None)."""
    for w in workers:
        if not w.proc.is_alive():
            continue
        if now:
            w.proc.terminate()
        else:
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                w.proc.terminate()
    for w in workers:
        w.proc.join(10)
        if w.proc.is_alive():  # pragma: no cover - a worker stuck in C code
            w.proc.kill()
            w.proc.join()
        w.conn.close()


def run_local(tasks: Sequence[dict[str, Any]], jobs: int, progress: Progress | None = None,
              retries: int = RETRIES, into: EngineRun | None = None) -> EngineRun:
    """Run ``tasks`` on ``jobs`` spawned worker processes, one point at a time each.

    A worker that dies (SIGKILL from the out-of-memory killer, a crash in C) costs only the
    point it was running: a fresh worker takes its place and the point is run again, up to
    ``retries`` times, then it is a ``failed`` row naming the lost worker. Ctrl-C
    (KeyboardInterrupt) terminates the workers and keeps the finished rows, also when it
    lands while the workers stop (they are then terminated); ``into`` holds the rows as
    they finish (:class:`EngineRun`).
    """
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding threads
    todo = deque(tasks)
    total = len(todo)
    run = into if into is not None else EngineRun([], 0)
    rows, lost = run.rows, run.lost
    tries: Counter[int] = Counter()
    workers: list[_Worker] = []
    interrupted = False

    def finish(row: dict[str, Any]) -> None:
        rows.append(row)
        if progress is not None:
            progress(len(rows), total, row)

    def feed(i: int) -> None:
        """Give worker ``i`` the next task (replacing it if it is gone)."""
        while todo:
            if workers[i].give(todo[0]):
                todo.popleft()
                return
            workers[i].task = None
            _stop([workers[i]], now=True)
            workers[i] = _Worker(ctx)  # lost before it took the task: the task waits

    def on_lost(i: int) -> None:
        w = workers[i]
        task, w.task = w.task, None
        assert task is not None
        tries[task["point"]] += 1
        cause = exit_cause(w.proc.exitcode)
        rerun = tries[task["point"]] <= retries
        lost.append({"worker": f"pid {w.proc.pid}", "point": task["point"], "cause": cause,
                     "rerun": rerun})
        _stop([w], now=True)
        if rerun:
            todo.appendleft(task)
        if todo:
            workers[i] = _Worker(ctx)
        if not rerun:
            n = tries[task["point"]]
            finish(lost_row(task, f"the worker running this point was lost {n} time"
                                  f"{'s' if n > 1 else ''} (last: worker process "
                                  f"{w.proc.pid}, {cause}); not run again"))

    try:
        workers.extend(_Worker(ctx) for _ in range(min(jobs, total)))
        run.jobs = len(workers)
        for i in range(len(workers)):
            feed(i)
        while True:
            busy = [i for i, w in enumerate(workers) if w.task is not None]
            if not busy:
                break
            ready = set(wait([workers[i].conn for i in busy]
                             + [workers[i].proc.sentinel for i in busy]))
            for i in busy:
                w = workers[i]
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                row = w.take()
                if row is not None:
                    w.task = None
                    feed(i)  # the worker goes on while the row is reported
                    finish(row)
                elif w.dead():
                    on_lost(i)
                    feed(i)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            _stop(workers, now=interrupted or any(w.task is not None for w in workers))
        except KeyboardInterrupt:  # while they stop: stop them at once, keep the rows
            interrupted = True
            _stop(workers, now=True)
    run.interrupted = run.interrupted or interrupted
    return run
