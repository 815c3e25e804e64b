"""``fadi-mj bench``: wall time per step of the closed loops, and ratios measured in one run.

Everything is timed from one process (the run-process figures in child processes of it): the
compiled loops are loaded (compiled the first time) before any timing, then each repeat times
every case once, in turn, so that slow phases of a noisy machine hit all cases alike; the
figures are medians over the repeats, with min and max beside them.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..runner import _prepare
from ..scenario import load
from ..simulation import Loop, MemorySink, run_loop, run_meta


def _kernel_time(sc: Any, plant_kind: str | None, mode: str = "auto") -> float:
    """Wall time per step [s] of the closed loop alone: every step computed and stored in the
    loop's result buffer, no sinks (setup excluded)."""
    plant, ctrl, meta = _prepare(sc, plant_kind)
    meta = run_meta(plant, ctrl, sc.horizon, sc.dt, meta)
    loop = Loop(plant, ctrl, sc.ref, meta, sc.output.divergence_bound, 65_536, mode)
    t0 = time.perf_counter()
    k = 0
    while k <= loop.N:
        k1 = min(k + loop.buf.shape[0], loop.N + 1)
        rows, st = loop.run(k, k1)
        if st == 2:
            raise RuntimeError(f"benchmark run of {sc.name} diverged")
        k = k1
    return (time.perf_counter() - t0) / loop.N


def _run_time(sc: Any, plant_kind: str | None, record_dir: Path | None = None,
              video: bool = False) -> float:
    """Wall time per step [s] of a whole in-process run: loop and sinks (memory, summary,
    and the recording, with its 3D scene, where ``record_dir`` is given; filmed as
    ``output.video`` does with ``video``)."""
    from ..outputs import SummarySink

    plant, ctrl, meta = _prepare(sc, plant_kind)
    summary = SummarySink()
    sinks: list[Any] = [MemorySink(), summary]
    if record_dir is not None:
        from ..recording import RecordingSink
        from ..runner import _video, scene_of

        scene = scene_of(sc)
        sinks.append(RecordingSink(record_dir / "bench.rrd", sc.toml(), summary,
                                   rate=sc.output.record_rate, scene=scene,
                                   video=_video(sc, scene, record_dir) if video else None))
    t0 = time.perf_counter()
    final = run_loop(plant, ctrl, sc.ref, sc.horizon, sc.dt, sinks, meta)
    wall = time.perf_counter() - t0
    if final["status"] != "ok":
        raise RuntimeError(f"benchmark run ended with {final['status']}: {final['message']}")
    return wall / (final["rows"] - 1)


def _whole_result(sc: Any) -> tuple[Any, dict[str, Any]]:
    """The result and metadata of a whole in-process MuJoCo run of ``sc`` (in memory)."""
    plant, ctrl, meta = _prepare(sc, "mujoco")
    mem = MemorySink()
    final = run_loop(plant, ctrl, sc.ref, sc.horizon, sc.dt, [mem], meta)
    res = mem.result()
    return res, dict(res.meta, **final)


def _child_env(folder: Path, **extra: str) -> dict[str, str]:
    """The environment of a timed child process: this one's, with Python's bytecode cache on,
    in ``folder`` (where ``PYTHONDONTWRITEBYTECODE`` is set, as on some CI machines and
    sandboxes, every process would compile fadi-mj's modules from source again: 46
    ``compile`` calls, 0.075 s under cProfile on a 2-core machine, that no normal install
    pays: pip writes the bytecode of a wheel, and Python that of an editable checkout on its
    first import)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(folder / "pycache")
    env.update(extra)
    return env


def _process_time(out: Path, pycache: Path, sets: tuple[str, ...] = ()) -> float:
    """Wall time [s] of the whole default ``fadi-mj run --no-record`` process (with
    ``sets``: ``--set`` overrides), caches warm: numba's, the loop modules' and Python's
    bytecode (:func:`_child_env`)."""
    cmd = [sys.executable, "-m", "fadi_mj.cli", "run", "--no-record", "--no-progress",
           "--overwrite", "--out", str(out)]
    for kv in sets:
        cmd += ["--set", kv]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=_child_env(pycache))
    wall = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)  # every process writes a new folder (no file of
    # an earlier one to free: replacing a 72 MB trajectory.npz alone takes 0.05 s here)
    if p.returncode != 0:
        raise RuntimeError(f"fadi-mj run failed: {p.stderr.strip()[-300:]}")
    return wall


#: What every process that steps a numba-cached loop on MuJoCo pays before its first step:
#: importing numpy, mujoco and numba, and loading one cached compiled function (numba's
#: typing and target registries are set up on the first load in a process).
_FLOOR = """
import numpy, mujoco, numba
@numba.njit(cache=True)
def one(x):
    return x + 1.0
one(1.0)
"""


def _floor_time(folder: Path) -> float:
    """Wall time [s] of a bare process doing :data:`_FLOOR` (its caches in ``folder``, filled
    by an earlier call): the floor under ``run_process_s``."""
    folder.mkdir(parents=True, exist_ok=True)
    script = folder / "floor.py"
    script.write_text(_FLOOR)
    env = _child_env(folder, NUMBA_CACHE_DIR=str(folder / "cache"))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"the floor process failed: {p.stderr.strip()[-300:]}")
    return wall


def _rows(res: Any, a: int, b: int) -> Any:
    """Rows ``a .. b - 1`` of a result, as a chunk the sinks take."""
    return res.rows(a, b)


def _writing_times(res: Any, meta: dict[str, Any], folder: Path, chunk: int = 65_536
                   ) -> tuple[float, float, float, float]:
    """(the run's ``trajectory.npz`` written as a run writes it: :class:`fadi_mj.outputs.\
NpzSink` fed ``chunk`` rows at a time, then closed; one ``numpy.savez`` of the same arrays
    into the same folder; the same sink deflated, ``output.trajectory_compression =
    "deflate"``) [s], and the deflated archive's size over the stored one's."""
    import numpy as np

    from ..outputs import NpzSink

    n = res.t.shape[0]
    parts = [_rows(res, a, min(a + chunk, n)) for a in range(0, n, chunk)]

    def sink_time(compress: bool) -> tuple[float, int]:
        sink = NpzSink(folder / "trajectory.npz", compress=compress)
        t0 = time.perf_counter()
        sink.open(meta)
        for i, part in enumerate(parts):
            sink.write(part, i * chunk)
        sink.close(meta)
        wall = time.perf_counter() - t0
        size = (folder / "trajectory.npz").stat().st_size
        (folder / "trajectory.npz").unlink()
        return wall, size

    mine, stored = sink_time(False)
    arrays = res.arrays()
    t0 = time.perf_counter()
    np.savez(folder / "plain.npz", **arrays)
    plain = time.perf_counter() - t0
    (folder / "plain.npz").unlink()
    deflated, packed = sink_time(True)
    return mine, plain, deflated, packed / stored


#: A disturbance of a shape no loop has (its number of terms drawn per bench run): the
#: scenario differs from a compiled one only in its expressions' text.
def _new_expression(seed: int) -> str:
    terms = 7 + seed % 40
    d1 = " + ".join(f"0.0{k % 9 + 1}*sin({k + 1}*t)" for k in range(terms))
    return f'disturbance.d=["{d1}", "0", "0"]'


def _new_expression_start(folder: Path, seed: int) -> tuple[float, float]:
    """Wall time [s] from process start to the end of a one-step ``fadi-mj run`` of the
    default scenario with a disturbance expression of a new shape (:func:`_new_expression`):
    what a user waits after editing an expression's text; with ``output.expressions =
    "apart"`` (after one process of another shape has compiled that loop), and with the
    default ``inlined`` (the whole loop compiled again)."""
    apart = ("horizon=1e-4", "output.expressions=apart")
    _process_time(folder / "e", folder, (*apart, _new_expression(seed + 1)))  # its loop
    fast = _process_time(folder / "e", folder, (*apart, _new_expression(seed)))
    return fast, _process_time(folder / "e", folder, ("horizon=1e-4", _new_expression(seed)))


def _twin_step_time(sc: Any, steps: int) -> float:
    """Wall time per step [s] of the serial arm's twin mechanics alone (RK4 of the project's
    recursive dynamics under held torques, a compiled loop of ``steps``), from rest at the
    scenario's initial state."""
    import numpy as np

    from ..core.rigid_kernels import step_scratch, tree_rk4_steps, tree_scratch
    from ..domains.serial_arm.model import arm_constants

    arm = sc.true.params
    n = arm.tree.n
    p = arm_constants(arm.tree, arm.motors, np.ones(n))
    x = np.asarray(sc.initial.x, dtype=float)
    args = (p, x[0::3].copy(), x[1::3].copy(), np.zeros(n), sc.dt, tree_scratch(n),
            step_scratch(n))
    tree_rk4_steps(*args, 10)  # compiled (or loaded) before the clock
    t0 = time.perf_counter()
    tree_rk4_steps(*args, steps)
    return (time.perf_counter() - t0) / steps


def run_bench(steps: int = 20_000, repeats: int = 3, python_steps: int = 2_000,
              record_horizon: float = 20.0,
              progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Measure every case; returns the figures (seconds converted to microseconds).

    ``progress(label, done, total)`` is called before each case of each repeat (and before
    the warm-ups), ``total`` being ``4 + 23 * repeats`` (the film of a whole run last, where
    this machine can film).

    ``analytic_step_us`` and ``analytic_arm_step_us`` time the first ``steps`` steps (the
    start-up, where the numerical example's implicit observers never slide: their costliest
    part); ``*_whole_step_us`` the shipped scenarios' whole horizons (10 s and 20 s).

    The recording overhead and the run overhead are measured on whole runs of
    ``record_horizon`` seconds (the default scenario's 20 s): opening and closing a
    recording, and starting a process, cost fixed times that a short run would inflate into
    per-step figures they do not have.
    """
    from ..runner import video_problem

    # before mujoco is imported (it reads MUJOCO_GL once): can this machine film a run?
    no_video = video_problem()
    from ..domains.arm.mujoco_plant import bare_step_time
    from ..domains.two_link.mujoco_plant import compile_model as two_link_model
    from ..plants.mujoco_common import bare_step_time as timed
    from ..plants.mujoco_common import native_step_time

    say = progress or (lambda label, k, n: None)
    arm = load("arm_as_printed", [f"horizon={steps * 1e-4:g}"])
    num = load("numerical", [f"horizon={steps * 1e-5:g}"])
    arm_py = load("arm_as_printed", [f"horizon={python_steps * 1e-4:g}"])
    user = load("arm_expressions", [f"horizon={steps * 1e-4:g}"])
    whole = load("arm_as_printed", [f"horizon={record_horizon:g}"])
    whole_video = load("arm_as_printed", [f"horizon={record_horizon:g}", "output.video=true"])
    two = load("two_link_track", [f"horizon={steps * 1e-4:g}"])
    six = load("puma_track", [f"horizon={steps * 1e-4:g}"])
    from ..domains.serial_arm.mujoco_plant import compile_arm

    six_model = compile_arm(six.true.params.path, six.true.params.motors, 1e-4, "rk4")
    num_whole, arm_whole = load("numerical"), load("arm_as_printed")
    from ..domains.arm.mujoco_plant import compile_model as arm_compile

    arm_model = arm_compile(arm.true.params, dt=1e-4)
    cases: list[tuple[str, str, Callable[[], float]]] = [
        ("bare", "bare mj_step", lambda: bare_step_time(arm.true.params, steps) / steps),
        ("native", "MuJoCo's own C loop (mujoco.rollout)",
         lambda: native_step_time(arm_model, steps) / steps),
        ("mujoco", "MuJoCo closed loop", lambda: _kernel_time(arm, "mujoco")),
        ("analytic_num", "analytic, numerical", lambda: _kernel_time(num, None)),
        ("analytic_arm", "analytic, arm", lambda: _kernel_time(arm, "analytic")),
        ("analytic_num_whole", f"analytic, numerical, whole {num_whole.horizon:g} s",
         lambda: _kernel_time(num_whole, None)),
        ("analytic_arm_whole", f"analytic, arm, whole {arm_whole.horizon:g} s",
         lambda: _kernel_time(arm_whole, "analytic")),
        ("user", "arm as expressions", lambda: _kernel_time(user, None)),
        ("whole_norec", "whole run", lambda: _run_time(whole, "mujoco")),
        ("whole_rec", "whole run + recording", lambda: _run_time(whole, "mujoco", rec_dir)),
        ("process", "fadi-mj run process", lambda: _process_time(rec_dir / "p", rec_dir)),
        ("start", "fadi-mj run process, one step",
         lambda: _process_time(rec_dir / "s", rec_dir, ("horizon=1e-4",))),
        ("floor", "bare numpy + mujoco + numba process", lambda: _floor_time(rec_dir / "f")),
        ("writing", "trajectory.npz of the whole run", lambda: write_once()),
        ("mujoco_py", "MuJoCo, Python path", lambda: _kernel_time(arm_py, "mujoco", "python")),
        ("analytic_py", "analytic, Python path",
         lambda: _kernel_time(arm_py, "analytic", "python")),
        ("bare2", "bare mj_step, two-link",
         lambda: timed(two_link_model(None, 1e-4, "rk4", two.true.params), steps) / steps),
        ("two_link", "MuJoCo closed loop, two-link", lambda: _kernel_time(two, "mujoco")),
        ("bare6", "bare mj_step, PUMA 560", lambda: timed(six_model, steps) / steps),
        ("native6", "MuJoCo's own C loop, PUMA 560",
         lambda: native_step_time(six_model, steps) / steps),
        ("six_joint", "MuJoCo closed loop, PUMA 560", lambda: _kernel_time(six, "mujoco")),
        ("six_twin", "analytic twin closed loop, PUMA 560",
         lambda: _kernel_time(six, "analytic")),
        ("twin6", "twin mechanics step, PUMA 560", lambda: _twin_step_time(six, steps)),
    ]
    total = 4 + len(cases) * repeats
    say("loading the compiled loops", 0, total)
    for sc, plant in ((arm, "mujoco"), (arm, "analytic"), (num, None), (user, None),
                      (two, "mujoco"), (six, "mujoco"), (six, "analytic")):
        _kernel_time(load(sc.name, ["horizon=0.01"]), plant)
    samples: dict[str, list[float]] = {k: [] for k, _, _ in cases}
    with tempfile.TemporaryDirectory() as tmp:
        rec_dir = Path(tmp)
        say("starting a fadi-mj run process (caches warm)", 1, total)
        _process_time(rec_dir / "warm", rec_dir)
        _floor_time(rec_dir / "f")
        whole_res, whole_meta = _whole_result(whole)
        writes: list[tuple[float, float, float, float]] = []

        def write_once() -> float:
            writes.append(_writing_times(whole_res, whole_meta, rec_dir))
            return writes[-1][0]

        say("a disturbance of a new shape, apart and inlined", 2, total)
        new_start, new_inlined = _new_expression_start(rec_dir, int(time.time()))
        done = 3
        for rep in range(repeats):
            for key, label, measure in cases:
                say(f"repeat {rep + 1}/{repeats}: {label}", done, total)
                samples[key].append(measure())
                done += 1
        # filming costs a minute or more of a 20 s run on 2 cores: timed once, after the
        # repeats, against their median recorded run
        video_us = None
        if not no_video:
            say(f"whole run + recording + video ({whole_video.output.video_fps:g} fps)", done,
                total)
            video_us = _run_time(whole_video, "mujoco", rec_dir, video=True) * 1e6
    say("done", total, total)
    us = {k: [v * 1e6 for v in vals] for k, vals in samples.items()
          if k not in ("process", "start", "floor", "writing")}
    med = {k: statistics.median(v) for k, v in us.items()}
    loop_s = med["mujoco"] * 1e-6 * round(record_horizon / 1e-4)
    process = statistics.median(samples["process"])
    start = statistics.median(samples["start"])
    floor = statistics.median(samples["floor"])
    writing = statistics.median(w[0] for w in writes)
    npsave = statistics.median(w[1] for w in writes)
    deflate = statistics.median(w[2] for w in writes)
    return {
        "bare_mj_step_us": med["bare"],
        "native_mj_step_us": med["native"],
        "closed_loop_over_native_mj_step": med["mujoco"] / med["native"],
        "mujoco_closed_loop_step_us": med["mujoco"],
        "closed_loop_over_mj_step": med["mujoco"] / med["bare"],
        "analytic_step_us": med["analytic_num"],
        "analytic_arm_step_us": med["analytic_arm"],
        "analytic_whole_step_us": med["analytic_num_whole"],
        "analytic_arm_whole_step_us": med["analytic_arm_whole"],
        "user_system_step_us": med["user"],
        "user_system_over_builtin": med["user"] / med["analytic_arm"],
        "mujoco_whole_run_step_us": med["whole_norec"],
        "mujoco_whole_run_recording_step_us": med["whole_rec"],
        "recording_overhead_ratio": med["whole_rec"] / med["whole_norec"],
        "mujoco_whole_run_video_step_us": video_us,
        "video_overhead_ratio": None if video_us is None else video_us / med["whole_rec"],
        "video": (f"{whole_video.output.video_fps:g} fps, "
                  f"{'x'.join(str(v) for v in whole_video.output.video_size)} px, camera "
                  f"'side', H.264" if video_us is not None else f"not measured: {no_video}"),
        "run_process_s": process,
        "run_loop_s": loop_s,
        "run_overhead_ratio": process / loop_s,
        "run_start_s": start,
        "run_writing_s": process - start - loop_s,
        "run_floor_s": floor,
        "run_floor_ratio": (floor + loop_s) / loop_s,
        "run_overhead_over_floor": process / loop_s - (floor + loop_s) / loop_s,
        "writing_s": writing,
        "npsave_s": npsave,
        "writing_over_npsave": writing / npsave,
        "deflate_writing_s": deflate,
        "deflate_over_stored_time": deflate / writing,
        "deflate_over_stored_size": writes[-1][3],
        "new_expression_start_s": new_start,
        "new_expression_inlined_start_s": new_inlined,
        "python_mujoco_closed_loop_step_us": med["mujoco_py"],
        "python_analytic_step_us": med["analytic_py"],
        "python_over_compiled": med["mujoco_py"] / med["mujoco"],
        "two_link_bare_mj_step_us": med["bare2"],
        "two_link_closed_loop_step_us": med["two_link"],
        "two_link_closed_loop_over_mj_step": med["two_link"] / med["bare2"],
        "six_joint_bare_mj_step_us": med["bare6"],
        "six_joint_native_mj_step_us": med["native6"],
        "six_joint_closed_loop_step_us": med["six_joint"],
        "six_joint_closed_loop_over_mj_step": med["six_joint"] / med["bare6"],
        "six_joint_twin_closed_loop_step_us": med["six_twin"],
        "six_joint_twin_step_us": med["twin6"],
        "six_joint_twin_step_over_native_mj_step": med["twin6"] / med["native6"],
        "min_max_us": {k: (min(v), max(v)) for k, v in us.items()},
        "steps": steps,
        "whole_horizons_s": [num_whole.horizon, arm_whole.horizon],
        "python_steps": python_steps,
        "record_horizon_s": record_horizon,
        "repeats": repeats,
        "scenario": "arm_as_printed (FADI, RK4, dt = 1e-4 s, kinematic mount); numerical "
                    "(FADI, dt = 1e-5 s); arm_expressions (the same arm as expressions); "
                    "two_link_track (coupled FADI, two inputs, dt = 1e-4 s); puma_track "
                    "(coupled FADI, six inputs, dt = 1e-4 s)",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                   f"{platform.python_implementation()} {platform.python_version()}",
    }


#: The targets (bench/README.md). ``run_overhead_over_floor`` replaces the former
#: ``run_overhead_ratio <= 1.4``, which lay below the floor numba's own import sets
#: (``run_floor_ratio``): what fadi-mj adds beyond the libraries' floor.
TARGETS = {"closed_loop_over_mj_step": 1.2, "analytic_step_us": 0.3,
           "analytic_arm_step_us": 0.3, "user_system_over_builtin": 1.5,
           "run_overhead_over_floor": 0.25, "recording_overhead_ratio": 1.10,
           "two_link_closed_loop_over_mj_step": 1.5, "writing_over_npsave": 1.5,
           "six_joint_closed_loop_over_mj_step": 2.0,
           "new_expression_start_s": 1.5}


def format_table(r: dict[str, Any]) -> str:
    """The human-readable table ``fadi-mj bench`` prints."""
    bare = r["bare_mj_step_us"]
    rows = [
        ("bare mj_step (Python loop)", r["bare_mj_step_us"]),
        ("MuJoCo's own C loop (mujoco.rollout)", r["native_mj_step_us"]),
        ("MuJoCo closed loop (the loop alone)", r["mujoco_closed_loop_step_us"]),
        (f"  whole {r['record_horizon_s']:g} s run in process", r["mujoco_whole_run_step_us"]),
        (f"  whole {r['record_horizon_s']:g} s run + recording",
         r["mujoco_whole_run_recording_step_us"]),
        ("analytic closed loop, numerical example", r["analytic_step_us"]),
        (f"  over its whole {r['whole_horizons_s'][0]:g} s", r["analytic_whole_step_us"]),
        ("analytic closed loop, arm", r["analytic_arm_step_us"]),
        (f"  over its whole {r['whole_horizons_s'][1]:g} s", r["analytic_arm_whole_step_us"]),
        ("the arm written as expressions (user system)", r["user_system_step_us"]),
        ("MuJoCo closed loop, Python reference path", r["python_mujoco_closed_loop_step_us"]),
        ("analytic arm, Python reference path", r["python_analytic_step_us"]),
    ]
    two = [("bare mj_step, two-link (Python loop)", r["two_link_bare_mj_step_us"]),
           ("MuJoCo closed loop, two-link (coupled FADI)", r["two_link_closed_loop_step_us"])]
    lines = [f"{r['scenario']}; medians of {r['repeats']} repeats of the first {r['steps']} "
             f"steps ({r['python_steps']} on the Python path; the whole rows and runs: as "
             f"said); {r['machine']}",
             f"  {'case':<46} {'us/step':>9} {'x mj_step':>10}"]
    for name, us in rows:
        lines.append(f"  {name:<46} {us:9.3f} {us / bare:10.3f}")
    for name, us in two:  # against the two-link model's own mj_step
        lines.append(f"  {name:<46} {us:9.3f} {us / r['two_link_bare_mj_step_us']:10.3f}")
    six = [("bare mj_step, PUMA 560 (Python loop)", r["six_joint_bare_mj_step_us"]),
           ("MuJoCo closed loop, PUMA 560 (coupled FADI)", r["six_joint_closed_loop_step_us"]),
           ("analytic twin closed loop, PUMA 560", r["six_joint_twin_closed_loop_step_us"])]
    for name, us in six:  # against the PUMA's own mj_step
        lines.append(f"  {name:<46} {us:9.3f} {us / r['six_joint_bare_mj_step_us']:10.3f}")
    lines.append(f"  the PUMA's twin mechanics step (RK4 of RNEA/CRBA, compiled loop) "
                 f"{r['six_joint_twin_step_us']:.3f} us against MuJoCo's own C loop "
                 f"{r['six_joint_native_mj_step_us']:.3f} us: "
                 f"six_joint_twin_step_over_native_mj_step "
                 f"{r['six_joint_twin_step_over_native_mj_step']:.3f}")
    lines.append(f"  whole default run (fadi-mj run --no-record): {r['run_process_s']:.2f} s = "
                 f"{r['run_start_s']:.2f} s of a one-step run (imports, loading the loop, "
                 f"the plant, the files) + its loop {r['run_loop_s']:.2f} s + "
                 f"{r['run_writing_s']:.2f} s (the rows' files and metrics)")
    lines.append(f"  a bare process importing numpy, mujoco, numba and loading one cached "
                 f"function: {r['run_floor_s']:.2f} s (run_floor_ratio "
                 f"{r['run_floor_ratio']:.3f}: the least run_overhead_ratio a process with "
                 f"these libraries can have)")
    lines.append(f"  trajectory.npz of the whole {r['record_horizon_s']:g} s run: "
                 f"{r['writing_s']:.3f} s, one numpy.savez of the same arrays "
                 f"{r['npsave_s']:.3f} s; deflated (output.trajectory_compression) "
                 f"{r['deflate_writing_s']:.3f} s ({r['deflate_over_stored_time']:.2f}x the "
                 f"time) for {r['deflate_over_stored_size']:.2f}x the size")
    lines.append(f"  a disturbance of a new shape: a one-step run ends "
                 f"{r['new_expression_start_s']:.2f} s after process start with "
                 f"output.expressions = apart (the loop loaded, the expressions compiled), "
                 f"{r['new_expression_inlined_start_s']:.2f} s inlined (a new loop)")
    if r.get("video_overhead_ratio") is not None:
        lines.append(f"  whole {r['record_horizon_s']:g} s run + recording + video "
                     f"({r['video']}): {r['mujoco_whole_run_video_step_us']:.3f} us/step, "
                     f"video_overhead_ratio {r['video_overhead_ratio']:.3f} (over the "
                     f"recorded run)")
    else:
        lines.append(f"  video: {r.get('video', 'not measured')}")
    lines.append(f"  closed_loop_over_native_mj_step: "
                 f"{r['closed_loop_over_native_mj_step']:.3f}")
    for key, target in TARGETS.items():
        lines.append(f"  {key}: {r[key]:.3f} (target <= {target:g})")
    return "\n".join(lines)


def main_json(r: dict[str, Any]) -> str:
    """The JSON ``fadi-mj bench --json`` prints."""
    return json.dumps(r, indent=2)
