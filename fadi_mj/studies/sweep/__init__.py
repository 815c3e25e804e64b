"""Parameter sweeps and Monte Carlo studies: many runs of one scenario, in parallel processes.

A sweep is a list of *points*, each a set of scenario overrides (``--set`` syntax, including
``key[i]`` for one entry of a list). Grid axes (``--grid KEY=v1,v2`` or ``KEY=lo:hi:n``) are
crossed; random axes (``--range KEY=lo:hi``) are drawn ``samples`` times from one seeded
generator and the same draws are crossed with every grid point (common random numbers, so grid
points are compared on the same draws). The special key ``scenario`` sweeps over scenarios.

Each point runs in a worker process (``--engine local``: a pool of spawned processes of
this module's own, which reruns a point whose worker died) or on a Dask cluster (``--engine
dask``, :mod:`fadi_mj.studies.sweep.dask`, one machine or many) and keeps only the summary metrics;
a point that is invalid, diverges or raises is a row with that status and its message, never
a crash of the sweep. The table goes to CSV (and Parquet where pyarrow is installed). Every
point is independent and described by (scenario, overrides), so ``run_point`` can also be
mapped over ``Sweep.tasks()`` by another task engine; :func:`write_table` then writes the
rows (README, "Sweeps").
"""

from __future__ import annotations

import time
from pathlib import Path

from .local import default_jobs, run_local
from .plot import plot
from .point import lost_row, run_point, tracking
from .result import EngineRun, Progress, SweepResult, counts_text, tracking_counts
from .spec import (
    ENGINES,
    HEAD_COLUMNS,
    MAX_POINTS,
    METRIC_COLUMNS,
    PLOTTABLE,
    RETRIES,
    SCENARIO_KEY,
    TRACKING,
    Axis,
    Sweep,
    SweepError,
    SweepSection,
    draw,
    load_sweep,
    parse_grid,
    parse_range,
    sweep_dir,
)
from .table import (
    METRIC_UNITS,
    clear_points,
    columns,
    summary_lines,
    units,
    write_sweep_files,
    write_table,
)

__all__ = ["ENGINES", "HEAD_COLUMNS", "MAX_POINTS", "METRIC_COLUMNS", "METRIC_UNITS", "PLOTTABLE",
           "RETRIES", "SCENARIO_KEY", "TRACKING", "Axis", "EngineRun", "Progress", "Sweep",
           "SweepError", "SweepResult", "SweepSection", "clear_points", "columns",
           "counts_text", "default_jobs",
           "draw", "load_sweep", "lost_row", "parse_grid", "parse_range", "plot", "run_local",
           "run_point", "run_sweep", "summary_lines", "sweep_dir", "tracking", "tracking_counts",
           "units", "write_sweep_files", "write_table"]


def run_sweep(sweep: Sweep, jobs: int | None = None, progress: Progress | None = None, *,
              engine: str = "local", scheduler: str | None = None,
              keep_trajectories: str | Path | None = None, retries: int = RETRIES,
              workers_timeout: float | None = None) -> SweepResult:
    """Run every point of ``sweep`` and return its rows.

    Parameters
    ----------
    sweep
        What to run (checked first: :class:`SweepError` before any process starts).
    jobs
        Worker processes of the ``local`` engine, or of the cluster the ``dask`` engine
        starts when it has no scheduler (default: every core this process may use).
    progress
        ``progress(done, total, row)``, called as each point finishes.
    engine
        ``"local"`` (spawned worker processes on this machine) or ``"dask"`` (one task per
        point on a ``dask.distributed`` cluster; needs ``pip install "fadi-mj[dask]"``).
    scheduler
        ``dask``: the address of a running scheduler (``tcp://host:8786``); default the
        environment variable ``DASK_SCHEDULER_ADDRESS``, and without it a ``LocalCluster``
        of ``jobs`` processes started for the sweep and closed after it.
    keep_trajectories
        A folder (the sweep's): each point's ``trajectory.npz`` and ``summary.json`` are
        written to ``keep_trajectories/points/<point>/`` by the worker that ran it (on a
        cluster the folder must be on a filesystem every worker shares).
    retries
        Times a point is run again when the worker running it is lost; then it is a
        ``failed`` row whose message names the lost worker.
    workers_timeout
        ``dask`` with a scheduler: seconds it has to get a worker before the sweep gives up
        with a :class:`SweepError` (default
        :data:`fadi_mj.studies.sweep.dask.WORKERS_TIMEOUT_S`).

    Returns
    -------
    SweepResult
        The rows finished, ordered by point. Ctrl-C (KeyboardInterrupt) stops the sweep and
        returns the rows finished so far (``interrupted`` True); the points in flight are
        dropped. A Dask scheduler lost mid-sweep ends it the same way, with ``stopped``
        saying so.
    """
    if engine not in ENGINES:
        raise SweepError(f"--engine {engine!r}: choose from {', '.join(ENGINES)}")
    if scheduler is not None and engine != "dask":
        raise SweepError("--scheduler needs --engine dask")
    if jobs is not None and jobs < 1:
        raise SweepError(f"--jobs must be >= 1, got {jobs}")
    if retries < 0:
        raise SweepError(f"retries must be >= 0, got {retries}")
    if workers_timeout is not None and not workers_timeout > 0:
        raise SweepError(f"--workers-timeout must be > 0 s, got {workers_timeout}")
    t0 = time.perf_counter()
    run = EngineRun([], 0)  # filled by the engine as rows finish: an interrupt loses none
    try:
        sweep.check()
        tasks = sweep.tasks()
        if keep_trajectories is not None:
            # absolute: a worker of a cluster starts in a folder of its own
            base = Path(keep_trajectories).resolve() / "points"
            for t in tasks:
                t["out"] = str(base / str(t["point"]))
        if engine == "dask":
            from .dask import run_dask

            run_dask(tasks, jobs, scheduler, progress, retries, into=run,
                     workers_timeout=workers_timeout)
        else:
            run_local(tasks, jobs or default_jobs(), progress, retries, into=run)
    except KeyboardInterrupt:  # wherever it lands (an engine stopping too): the rows it holds
        run.interrupted = True
    wall = time.perf_counter() - t0
    rows = sorted(run.rows, key=lambda r: r["point"])
    return SweepResult(rows, columns(rows, sweep.keys()), run.jobs, wall, run.interrupted,
                       engine, run.lost, sweep, run.stopped)
