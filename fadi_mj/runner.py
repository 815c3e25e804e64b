"""Run a built scenario: in memory, keeping only its summary, or straight to files."""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
import re
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ._version import __version__
from .outputs import PARTS_PREFIX, NpzSink, SummarySink
from .plants.base import Plant
from .results import SimulationResult, decimation
from .scenario import Scenario
from .simulation import MemorySink, OutputError, run_loop

#: The files of one run's result set in its folder.
RESULT_FILES = ("trajectory.npz", "summary.json", "recording.rrd")
#: Every file a command writes into its output folder (a run's, a sweep's, a comparison's).
WRITTEN_FILES = (*RESULT_FILES, "sweep.csv", "sweep.parquet", "sweep.json", "sweep.png",
                 "sweep.rrd", "comparison.json")


#: The lock file a run holds in its output folder (``flock``-ed; it holds the run's pid).
LOCK_NAME = ".fadi-mj.lock"


#: The temporaries this package's writers leave where a run is killed: a file
#: ``.<one of its result files>.<mkstemp's 8 characters>.tmp`` (atomic writes, recordings), a
#: folder ``.trajectory-parts-<pid>-<8 characters>`` (the npz's parts). Nothing else: a user's
#: own ``.notes.tmp`` in the folder is theirs.
_TEMPORARY_FILE = re.compile(r"\.(trajectory\.npz|summary\.json|recording\.rrd|sweep\.csv|"
                             r"sweep\.parquet|sweep\.json|comparison\.json|comparison\.rrd|"
                             r"sweep\.rrd)\.[a-z0-9_]{8}\.tmp")
_TEMPORARY_DIR = re.compile(re.escape(PARTS_PREFIX) + r"\d+-[a-z0-9_]{8}")


def _is_temporary(entry: os.DirEntry) -> bool:
    """A temporary of this package's writers (:data:`_TEMPORARY_FILE`, :data:`_TEMPORARY_DIR`)."""
    if entry.is_dir(follow_symlinks=False):
        return _TEMPORARY_DIR.fullmatch(entry.name) is not None
    return entry.is_file(follow_symlinks=False) and \
        _TEMPORARY_FILE.fullmatch(entry.name) is not None


class FolderLock:
    """Exclusive use of an output folder by one run: an ``flock`` on ``out/.fadi-mj.lock``.

    The kernel drops the lock when its process dies, however it dies, so the lock file of a
    killed run never blocks a later one; it is removed when the run ends. While the lock is
    held no other run writes in the folder, so the temporaries found there are a killed run's:
    :meth:`clean` removes them once the run has accepted the folder (:attr:`removed` counts
    them); nothing else in the folder is touched.

    Parameters
    ----------
    out : Path
        The folder, created if absent (and removed again on release if it is still empty).
    flag : str
        Prefix of the messages (``"--out "`` on the command line).
    """

    def __init__(self, out: Path, flag: str = "") -> None:
        self.out, self.flag = Path(out), flag
        self.path = self.out / LOCK_NAME
        self.fd: int | None = None
        self.created = False
        self.removed = 0
        #: Called with the folder on release where it is kept (not removed as empty).
        self.on_release: Callable[[Path], None] | None = None

    def acquire(self) -> FolderLock:
        """Take the lock; raise ``BlockingIOError`` naming the holder where another run has it.

        Raises
        ------
        BlockingIOError
            Another live run holds the folder.
        OSError
            The folder cannot be created or written (under a file, no permission, ...).
        """
        import fcntl

        if not self.out.is_dir():
            self.out.mkdir(parents=True)
            self.created = True
        for _ in range(10):  # retried only while other runs remove the file under us
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise BlockingIOError(errno.EWOULDBLOCK, f"{self.flag}{self.out}: in use by "
                                      f"another fadi-mj run (pid {holder}; lock file "
                                      f"{self.path})") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:  # its last holder removed it as we opened it
                same = False
            if same:
                break
            os.close(fd)
        else:  # pragma: no cover - ten runs racing for one folder
            raise BlockingIOError(errno.EWOULDBLOCK, f"{self.flag}{self.out}: in use by "
                                  f"other fadi-mj runs")
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def clean(self) -> int:
        """Remove the temporaries a killed run left in the folder (while the lock is held no
        other run writes there); call it once the run has accepted the folder. Returns how
        many were removed (also in :attr:`removed`)."""
        for entry in os.scandir(self.out):
            if _is_temporary(entry):
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    os.unlink(entry.path)
                self.removed += 1
        return self.removed

    def release(self) -> None:
        """Remove the lock file and drop the lock (and the folder, if this created it and
        nothing was written)."""
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        os.close(self.fd)
        self.fd = None
        if self.created:
            try:
                self.out.rmdir()  # only if empty
            except OSError:
                pass
        if self.on_release is not None and self.out.is_dir():
            self.on_release(self.out)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def folder_name(name: str) -> str:
    """``name`` (a scenario's or sweep's) as one safe folder name under ``runs/``.

    A name is data from a scenario file: an absolute path or ``..`` in it must not put a
    default output folder elsewhere. Anything but letters, digits, ``.``, ``_`` and ``-``
    becomes ``_``; leading and trailing dots and underscores go (so ``..`` cannot remain).
    """
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._")
    return safe[:100] or "run"


#: The link in ``runs/<name>/`` to the newest of its run folders (:func:`fresh_folder`).
LATEST = "latest"


def fresh_folder(base: Path) -> Path:
    """A new folder for one run under ``base`` (``runs/<name>``): ``base/<YYYYmmdd-HHMMSS>``
    of the local time, ``-2``, ``-3``, ... appended where that exists; created here, so two
    runs started in one second get two folders. A run without ``--out`` never meets an
    earlier one's files."""
    base = Path(base)
    base.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for i in itertools.count(1):
        out = base / (stamp if i == 1 else f"{stamp}-{i}")
        try:
            out.mkdir()
        except FileExistsError:
            continue
        return out
    raise AssertionError("unreachable")


def point_latest(out: Path) -> None:
    """Make ``out.parent/latest`` a link to ``out`` (replaced atomically; nothing where the
    file system has no links)."""
    link = out.parent / LATEST
    tmp = out.parent / f".{LATEST}.{os.getpid()}.tmp"
    try:
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(out.name, tmp, target_is_directory=True)
        os.replace(tmp, link)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass


def output_folder(out: Path, overwrite: bool = False, flag: str = "") -> Path:
    """``out`` if a run may write there: absent, empty, or ``overwrite``.

    Raises
    ------
    NotADirectoryError
        ``out`` exists and is not a folder.
    FileExistsError
        ``out`` is a non-empty folder and ``overwrite`` is False.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{flag}{out}: exists and is not a folder")
    if out.exists() and not overwrite and any(
            e.name != LOCK_NAME and not _is_temporary(e) for e in os.scandir(out)):
        raise FileExistsError(f"{flag}{out}: folder exists and is not empty (use "
                              f"{'--overwrite' if flag else 'overwrite=True'})")
    for name in WRITTEN_FILES:  # overwrite replaces files, never a folder or a device
        p = out / name
        if (p.exists() or p.is_symlink()) and not p.is_file():
            what = "a folder" if p.is_dir() else "not a regular file"
            raise FileExistsError(f"{flag}{out}: {name} is {what}, which "
                                  f"{'--overwrite' if flag else 'overwrite=True'} does not "
                                  f"replace: remove it or choose another folder")
    return out


@contextlib.contextmanager
def locked_folder(out: Path, overwrite: bool = False) -> Iterator[Path]:
    """``out`` taken for one run of the Python API (``fadi_mj.run(out=)``,
    ``fadi_mj.sweep(out=)``), as ``--out`` is for the CLI: locked (:class:`FolderLock`),
    checked (:func:`output_folder`), a killed run's temporaries removed; released when the
    ``with`` block ends.

    Raises
    ------
    BlockingIOError
        Another fadi-mj run (a process or this one) holds the folder.
    FileExistsError, NotADirectoryError
        As :func:`output_folder`.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out}: exists and is not a folder")
    lock = FolderLock(out).acquire()
    try:
        output_folder(out, overwrite)
        lock.clean()
        yield out
    finally:
        lock.release()


def _prepare(sc: Scenario, plant_kind: str | None) -> tuple[Plant, Any, dict[str, Any]]:
    """The scenario's plant (``plant_kind`` or its own), controller and run meta."""
    plant_kind = plant_kind or sc.plant.kind
    plant = sc.make_plant(plant_kind)
    ctrl = sc.make_controller()
    meta: dict[str, Any] = {
        "scenario": sc.name,
        "plant": plant_kind,
        "controller": sc.controller.kind,
        "reading": getattr(sc.controller, "reading", None),  # ADI's (measured, virtual)
        "system_kind": sc.system.kind,
        "resolved_scenario": sc.table(),
        "constants_used": sc.used(),
        "fadi_mj_version": __version__,
        "divergence_bound": sc.output.divergence_bound,
    }
    return plant, ctrl, meta


def _loop(sc: Scenario, plant: Plant, ctrl: Any, sinks: list[Any], meta: dict[str, Any],
          progress: Callable[[int, int], None] | None = None,
          kernel: str | None = None,
          notify: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``run_loop`` with the scenario's reference, horizon, step, bound and kernel choice."""
    mode = kernel or sc.output.kernel
    return run_loop(plant, ctrl, sc.ref, sc.horizon, sc.dt, sinks, meta, progress,
                    sc.output.divergence_bound, kernel_mode=mode, notify=notify,
                    expressions=sc.output.expressions, sampling=sc.sampling)


def run_scenario(sc: Scenario, plant_kind: str | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 kernel: str | None = None) -> SimulationResult:
    """Run one scenario on its (or the given) plant, in memory; meta holds the scenario.

    ``kernel`` overrides ``output.kernel`` (``auto``, ``python`` or ``compiled``).
    """
    plant, ctrl, meta = _prepare(sc, plant_kind)
    mem = MemorySink()
    _loop(sc, plant, ctrl, [mem], meta, progress, kernel)
    return mem.result()


def run_summary(sc: Scenario) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run one scenario keeping only its summary metrics (``fadi-mj sweep``'s points).

    Returns
    -------
    tuple of dict
        The run's final meta (status, message, kernel, wall time) and its summary (the fields
        of ``summary.json``).
    """
    plant, ctrl, meta = _prepare(sc, None)
    summary = SummarySink(None)
    return _loop(sc, plant, ctrl, [summary], meta), summary.summary


def scene_of(sc: Scenario) -> Any:
    """The 3D scene of a scenario's recording: its system's compiled MuJoCo model
    (:meth:`fadi_mj.domains.base.Domain.scene_model`) as a
    :class:`fadi_mj.plants.scene.Scene`, or None for a system without one."""
    model_of = getattr(sc.domain, "scene_model", None)
    model = model_of(sc) if model_of is not None else None
    if model is None:
        return None
    from .plants.scene import Scene  # lazy: imports mujoco

    return Scene(model)


def video_problem() -> str:
    """'' where ``output.video`` can run here, else one line saying what is missing: an H.264
    encoder (the ``[video]`` extra) or an offscreen renderer (EGL, OSMesa)."""
    from .plants import gl

    return gl.encoder_problem() or gl.renderer_problem()


def _video(sc: Scenario, scene: Any, out: Path) -> Any:
    """The :class:`fadi_mj.recording.Video` of ``output.video``; a ValueError (one line) where
    the system has no scene, nothing can render or encode, or a camera is not the model's."""
    if scene is None:
        raise ValueError(f"output.video: system {sc.system.kind!r} has no MuJoCo model to "
                         f"film")
    from .plants.scene import check_cameras
    from .recording import Video

    o = sc.output
    if o.video_fps > 1.0 / sc.dt:
        raise ValueError(f"output.video_fps: {o.video_fps:g} Hz is above the step rate "
                         f"1/dt = {1.0 / sc.dt:g} Hz (a frame is taken at a step)")
    return Video(scene, check_cameras(scene, o.video_cameras), o.video_fps, o.video_size, out)


def stale_videos(out: Path) -> None:
    """Remove the ``video*.mp4`` an earlier run left in ``out`` (a run writes its own or
    none: an old film beside a new recording would lie)."""
    for f in Path(out).glob("video*.mp4"):
        if f.is_file():
            f.unlink()


def run_to_files(sc: Scenario, out: Path, plant_kind: str | None = None, record: bool = True,
                 spawn: bool = False, connect: str | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 keep: bool = False, kernel: str | None = None,
                 warn: Callable[[str], None] | None = None,
                 recording_path: Path | None = None,
                 notify: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run one scenario streaming ``trajectory.npz``, ``summary.json`` and ``recording.rrd``
    to ``out`` chunk by chunk (memory flat in the horizon; every file renamed into place).

    ``keep`` also keeps every sample in memory (``result`` in the returned dict); ``warn``
    receives the recording's warnings (a live viewer that cannot be reached);
    ``recording_path`` puts the recording elsewhere than ``out/recording.rrd``; ``notify``
    receives one line before the loop compiles (where this process compiles it, not loads
    it) and one after, with the time it took.

    Returns
    -------
    dict
        ``meta`` (status, message, wall time), ``summary``, ``recording`` (size, write time;
        empty without a recording) and ``result`` (the SimulationResult with ``keep``, else
        None).
    """
    if sc.output.video:  # before the plant imports mujoco: it reads MUJOCO_GL once
        if not record:
            raise ValueError("output.video: the video goes into the recording: record the "
                             "run (drop --no-record)")
        problem = video_problem()
        if problem:
            raise ValueError(problem)
    plant, ctrl, meta = _prepare(sc, plant_kind)
    out = Path(out)
    stale_videos(out)
    # The trajectory closes before the summary, so the summary (then the recording, which
    # carries it) is written only once the arrays it describes are complete.
    npz = NpzSink(out / "trajectory.npz", every=decimation(sc.dt, sc.output.trajectory_rate),
                  compress=sc.output.trajectory_compression == "deflate")
    summary = SummarySink(out / "summary.json")
    sinks: list[Any] = [npz, summary]
    mem = MemorySink() if keep else None
    if mem is not None:
        sinks.append(mem)
    rec = None
    if record:
        from .recording import RecordingSink  # lazy: only recording.py imports rerun

        scene = scene_of(sc)
        video = None
        if sc.output.video:
            video = _video(sc, scene, out)
        rec = RecordingSink(Path(recording_path) if recording_path else out / "recording.rrd",
                            sc.toml(), summary, rate=sc.output.record_rate, spawn=spawn,
                            connect=connect, warn=warn, scene=scene, video=video)
        sinks.append(rec)
    try:
        final = _loop(sc, plant, ctrl, sinks, meta, progress, kernel, notify)
    except OutputError:
        # No mixed or lying result set: none of this run's files stays (nor an older run's
        # under the same names, which the folder would otherwise pair with them).
        for name in RESULT_FILES:
            if name != "recording.rrd" or recording_path is None:
                (out / name).unlink(missing_ok=True)
        raise
    if not record and recording_path is None:
        (out / "recording.rrd").unlink(missing_ok=True)  # an older run's, not this one's
    return {"meta": final, "summary": summary.summary, "recording": rec.info if rec else {},
            "result": mem.result() if mem is not None else None}
