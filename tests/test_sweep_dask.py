"""Sweeps on Dask: a real cluster on localhost (a scheduler and two worker processes started
with the programs distributed installs), the embedded LocalCluster, a worker killed mid-sweep,
and an interrupt. Skipped where the extra is not installed (pip install "fadi-mj[dask]")."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

# .ci/run installs the extras after the README's test command and runs `-m extras` again
pytestmark = pytest.mark.extras
pytest.importorskip("distributed", reason='the dask extra is not installed: pip install '
                                          '"fadi-mj[dask]"')

from fadi_mj.cli import main  # noqa: E402
from fadi_mj.studies.sweep import Sweep, parse_grid, parse_range, run_sweep  # noqa: E402
from tests.conftest import ROOT, wait_for_points  # noqa: E402

# ok, diverged (u beyond a bound of 100 within a step) and invalid (eps > eps1) points, 0.05 s
# of example 1 each
MIXED = Sweep("numerical", [parse_grid("controller.eps=0.001,0.5"),
                            parse_grid("output.divergence_bound=1e6,100")],
              [parse_range("initial.u=-1:1")], samples=2, seed=3, sets=["horizon=0.05"])


def _program(name: str) -> list[str]:
    """``dask scheduler`` / ``dask worker``: the ``dask`` program beside this Python, on PATH,
    or the older ``dask-scheduler`` / ``dask-worker``."""
    here = Path(sys.executable).parent
    for exe in (here / "dask", shutil.which("dask")):
        if exe and Path(exe).is_file():
            return [str(exe), name]
    for exe in (here / f"dask-{name}", shutil.which(f"dask-{name}")):
        if exe and Path(exe).is_file():
            return [str(exe)]
    pytest.skip(f"no dask {name} program installed")


class LocalhostCluster:
    """A scheduler and ``n`` workers (one process, one thread each, no nanny: a worker killed
    stays dead) on 127.0.0.1, started as programs; the workers import this checkout."""

    def __init__(self, tmp: Path, n: int = 2) -> None:  # n = 0: a scheduler alone
        self.file = tmp / "scheduler.json"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
        env.pop("DASK_SCHEDULER_ADDRESS", None)
        self.logs = tmp / "logs"
        self.logs.mkdir(parents=True)
        self.procs: list[subprocess.Popen] = []
        self._start(_program("scheduler") + ["--host", "127.0.0.1", "--port", "0",
                                             "--no-dashboard", "--scheduler-file",
                                             str(self.file)], env, "scheduler")
        deadline = time.monotonic() + 60
        while not self.file.is_file():
            self._check(deadline)
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [self._start(_program("worker") + [
            "--nworkers", "1", "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
            "--no-dashboard", "--scheduler-file", str(self.file)], env, f"worker{i}")
            for i in range(n)]
        from distributed import Client

        if n:
            with Client(self.address, timeout=60) as client:
                client.wait_for_workers(n, timeout=120)

    def _start(self, argv: list[str], env: dict[str, str], name: str) -> subprocess.Popen:
        with open(self.logs / f"{name}.log", "wb") as log:
            p = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def _check(self, deadline: float) -> None:
        if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
            self.close()
            raise RuntimeError("the Dask scheduler did not start: "
                               + (self.logs / "scheduler.log").read_text()[-2000:])
        time.sleep(0.1)

    def threads(self) -> int:
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            return sum(client.nthreads().values())

    def close(self) -> None:
        for p in reversed(self.procs):  # workers first, then the scheduler
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def cluster(tmp_path):
    c = LocalhostCluster(tmp_path / "dask")
    yield c
    c.close()


def _same(rows_a, rows_b):
    """The rows, wall times aside (and the timing of a run is all that may differ)."""
    def strip(r):
        return {k: v for k, v in r.items() if k not in ("wall_time_s", "traceback")}

    return [strip(r) for r in rows_a] == [strip(r) for r in rows_b]


def test_rows_on_a_cluster_are_the_local_rows(cluster, tmp_path, monkeypatch):
    local = run_sweep(MIXED, jobs=2)
    assert local.counts() == {"ok": 2, "diverged": 2, "invalid": 4}
    on = run_sweep(MIXED, scheduler=cluster.address, engine="dask")
    assert on.engine == "dask" and on.jobs == 2 and not on.interrupted
    assert _same(local.rows, on.rows)
    # no --scheduler: DASK_SCHEDULER_ADDRESS names it (2 threads there, not a 1-job cluster)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.address)
    env = run_sweep(MIXED, jobs=1, engine="dask")
    assert env.jobs == 2 and _same(local.rows, env.rows)

    # the CLI: the same table as --engine local, each point's files in DIR/points/<point>/
    # written by the worker (the test's tmp folder is the shared filesystem)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
    tables = {}
    for engine in ("local", "dask"):
        out = tmp_path / f"out-{engine}"
        argv = ["sweep", "numerical", "--set", "horizon=0.05", "--grid",
                "controller.eps=0.001,0.5", "--grid", "output.divergence_bound=1e6,100",
                "--jobs", "2", "--engine", engine, "--out", str(out), "--no-progress",
                "--no-record", "--keep-trajectories"]
        if engine == "dask":
            argv += ["--scheduler", cluster.address]
        assert main(argv) == 0
        with open(out / "sweep.csv") as fh:
            tables[engine] = [{k: v for k, v in r.items() if k != "wall_time_s"}
                              for r in csv.DictReader(fh)]
        info = json.loads((out / "sweep.json").read_text())
        assert info["engine"] == engine and info["done"] == 4
        assert sorted(p.name for p in (out / "points").iterdir()) == ["0", "1"]
        for r in tables[engine][:2]:
            s = json.loads((out / "points" / r["point"] / "summary.json").read_text())
            assert s["status"] == r["status"] and repr(s["max_abs_u"]) == r["max_abs_u"]
    assert info["scheduler"] == cluster.address
    assert tables["dask"] == tables["local"]
    assert [r["status"] for r in tables["dask"]] == ["ok", "diverged", "invalid", "invalid"]


def test_a_worker_killed_mid_sweep_costs_only_its_points(cluster):
    # 12 points of about 0.3 s each; once two rows are in, one of the two workers is killed
    # with SIGKILL: the scheduler runs its points on the other one, every row is there.
    sw = Sweep("numerical", [], [parse_range("initial.u=-1:1")], samples=12, seed=4,
               sets=["horizon=0.8"])
    victim = cluster.workers[0]

    def progress(done, total, row):
        if done == 2 and victim.poll() is None:
            victim.send_signal(signal.SIGKILL)

    res = run_sweep(sw, engine="dask", scheduler=cluster.address, progress=progress)
    assert victim.wait(10) == -signal.SIGKILL
    assert not res.interrupted
    assert [r["point"] for r in res.rows] == list(range(12))
    assert res.counts() == {"ok": 12}
    assert cluster.threads() == 1  # the sweep finished on the one worker left
    # the rows are those of an undisturbed sweep (a point run twice gives the same numbers)
    assert _same(res.rows, run_sweep(sw, jobs=2).rows)


def test_the_embedded_local_cluster(tmp_path):
    # no scheduler anywhere: a LocalCluster of --jobs processes for the sweep, closed after
    env = dict(os.environ)
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    p = subprocess.run([sys.executable, "-m", "fadi_mj.cli", "sweep", "numerical", "--set",
                        "horizon=0.05", "--grid", "controller.eps=0.001,0.5", "--range",
                        "initial.u=-1:1", "--samples", "2", "--jobs", "2", "--engine", "dask",
                        "--timing", "--out", str(tmp_path / "o"), "--no-record"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "| dask, 2 local workers" in p.stdout and "on 2 dask workers" in p.stdout
    assert "rows identical: yes" in p.stdout and "Traceback" not in p.stderr
    info = json.loads((tmp_path / "o" / "sweep.json").read_text())
    assert info["engine"] == "dask" and info["scheduler"] is None and info["jobs"] == 2
    assert info["status"] == {"ok": 2, "invalid": 2}
    t = info["timing"]
    assert t["rows_identical"] and t["dask_workers"] == 2
    assert t["dask_over_local"] == pytest.approx(t["wall_dask_s"] / t["wall_local_2_workers_s"])


def test_ctrl_c_keeps_the_finished_rows_on_dask(tmp_path):
    # Ctrl-C reaches the whole process group, the cluster's workers included: the sweep
    # cancels the rest, writes the rows finished and exits 130, with no worker's traceback.
    out = tmp_path / "s"
    env = dict(os.environ)
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "sweep", "numerical",
                             "--set", "horizon=0.3", "--range", "initial.u=-1:1", "--samples",
                             "400", "--jobs", "2", "--engine", "dask", "--out", str(out),
                             "--no-record", "--keep-trajectories"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout.readline().startswith("fadi-mj sweep: numerical | 400 points")
    wait_for_points(out, 2, proc)  # the workers may compile first (cold caches: ~20 s)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted (SIGINT)" in stderr and "Traceback" not in stderr
    info = json.loads((out / "sweep.json").read_text())
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert info["interrupted"] and 0 < len(rows) == info["done"] < 400
    assert {r["status"] for r in rows} == {"ok"}


def test_an_interrupt_while_the_cluster_closes_keeps_the_finished_rows(monkeypatch):
    # N1 on Dask: Ctrl-C landing in cluster.close() used to drop every finished row.
    from fadi_mj.studies.sweep import dask as sweep_dask

    real_connect = sweep_dask._connect

    def connect(address, jobs, *rest):
        client, cluster, n = real_connect(address, jobs, *rest)
        real_close = cluster.close

        def close():
            real_close()
            raise KeyboardInterrupt

        cluster.close = close
        return client, cluster, n

    monkeypatch.setattr(sweep_dask, "_connect", connect)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    sw = Sweep("numerical", [parse_grid("initial.u=0.1,0.2")], [],
               sets=["horizon=0.001", "output.kernel=python"])
    res = run_sweep(sw, jobs=1, engine="dask")
    assert res.interrupted and len(res.rows) == 2
    assert {r["status"] for r in res.rows} == {"ok"}


def test_a_scheduler_that_cannot_be_reached_is_bad_input(capsys, monkeypatch):
    from fadi_mj.studies.sweep import dask as sweep_dask

    monkeypatch.setattr(sweep_dask, "CONNECT_TIMEOUT_S", 1.0)  # 10 s by default
    assert main(["sweep", "numerical", "--grid", "horizon=0.01,0.02", "--engine", "dask",
                 "--scheduler", "tcp://127.0.0.1:9", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == ("fadi-mj: --scheduler tcp://127.0.0.1:9: cannot connect (no Dask scheduler "
                   "answered within 1 s)\n")


def test_a_malformed_scheduler_address_says_so(capsys):
    assert main(["sweep", "numerical", "--grid", "horizon=0.01,0.02", "--engine", "dask",
                 "--scheduler", "tcp://host:notaport", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fadi-mj: --scheduler tcp://host:notaport: not an address (")
    assert err.rstrip().endswith("expected e.g. tcp://host:8786)") and err.count("\n") == 1


def test_a_server_that_is_not_dask_is_bad_input(capsys):
    # N11: a server that answers with something else (here HTTP) once made the client try
    # to allocate 3 EiB, a traceback; now one line, exit 2, as soon as the reply is read.
    import socket
    import threading

    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:  # closed: the test is over
                return
            with conn:
                conn.sendall(b"HTTP/1.1 200 OK\r\n\r\n" + b"hello " * 100)

    threading.Thread(target=serve, daemon=True).start()
    try:
        assert main(["sweep", "numerical", "--grid", "horizon=0.01,0.02", "--engine", "dask",
                     "--scheduler", f"tcp://127.0.0.1:{port}", "--no-progress"]) == 2
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert err.startswith(f"fadi-mj: --scheduler tcp://127.0.0.1:{port}: cannot connect (the "
                          "server there is not a Dask scheduler") and err.count("\n") == 1


def test_a_scheduler_without_workers_is_bad_input(tmp_path, capsys):
    # N11: a scheduler with no workers used to hang the sweep for ever.
    c = LocalhostCluster(tmp_path / "dask", n=0)
    try:
        assert main(["sweep", "numerical", "--grid", "horizon=0.01,0.02", "--engine", "dask",
                     "--scheduler", c.address, "--workers-timeout", "1",
                     "--no-progress"]) == 2
    finally:
        c.close()
    err = capsys.readouterr().err
    assert err == (f"fadi-mj: --scheduler {c.address}: the scheduler has no workers after 1 s "
                   f"(start some: dask worker {c.address})\n")


def test_a_scheduler_killed_mid_sweep_keeps_the_rows_and_says_so(tmp_path):
    # N17: a scheduler killed mid-sweep gave exit 0, rows "failed" with the message
    # "NoneType: None" for every point not run, and the client's 20-line traceback. Now the
    # finished rows are written, the rest are not rows at all, one line says what happened
    # and the exit code is 4.
    c = LocalhostCluster(tmp_path / "dask", n=1)
    out = tmp_path / "s"
    try:
        proc = subprocess.Popen([sys.executable, "-m", "fadi_mj.cli", "sweep", "numerical",
                                 "--set", "horizon=0.5", "--range", "initial.u=-1:1",
                                 "--samples", "400", "--engine", "dask", "--scheduler",
                                 c.address, "--out", str(out), "--no-record",
                                 "--keep-trajectories", "--no-progress"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for_points(out, 2, proc)
        c.procs[0].kill()  # the scheduler
        _, stderr = proc.communicate(timeout=120)
    finally:
        c.close()
    assert proc.returncode == 4, stderr
    assert "Traceback" not in stderr and "NoneType" not in stderr
    info = json.loads((out / "sweep.json").read_text())
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert 0 < len(rows) < 400 and {r["status"] for r in rows} == {"ok"}
    assert info["stopped"] == (f"the Dask scheduler at {c.address} was lost after "
                               f"{len(rows)} of 400 points")
    assert stderr.splitlines()[-1] == (f"fadi-mj: {info['stopped']}: the {len(rows)} rows "
                                       "finished are written")


def test_only_the_heartbeat_of_a_closing_cluster_is_dropped():
    # The embedded cluster's workers drop the one record their heartbeat logs when the
    # sweep has closed the scheduler (a traceback on stderr at every shutdown under load);
    # any other record of theirs still goes through.
    import logging

    from fadi_mj.studies.sweep.dask import _ShutdownHeartbeat

    def record(msg):
        return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, msg, (),
                                 None)

    f = _ShutdownHeartbeat()
    assert not f.filter(record("Failed to communicate with scheduler during heartbeat."))
    assert f.filter(record("Unexpected exception during heartbeat. Closing worker."))
    assert f.filter(record("Compute Failed"))


def test_only_a_lost_schedulers_connection_tracebacks_are_dropped():
    # N17 under load: asyncio logged "Task exception was never retrieved" with a closed
    # comm's traceback after the one line saying the scheduler was lost. Those records go;
    # a record without a connection error, or with another error, stays.
    import logging

    from distributed.comm.core import CommClosedError

    from fadi_mj.studies.sweep.dask import _ConnectionNoise

    def record(name, exc):
        info = (type(exc), exc, None) if exc is not None else None
        return logging.LogRecord(name, logging.ERROR, __file__, 1, "msg", (), info)

    f = _ConnectionNoise()
    assert not f.filter(record("asyncio", CommClosedError("in <TCP (closed)>")))
    assert not f.filter(record("distributed.client", ConnectionRefusedError(111, "refused")))
    assert f.filter(record("asyncio", None))
    assert f.filter(record("distributed.client", ValueError("a real error")))
