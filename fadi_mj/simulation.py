"""The closed-loop runner: sample, control, hold the input, step the plant; fill one result."""

from __future__ import annotations

import itertools
import math
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from .controllers import part_of
from .core.adi import ADIController
from .core.reference import Reference
from .keys import DEFAULT_DIVERGENCE_BOUND
from .loops import (
    BLOCKS,
    DV_DIST,
    DV_PART,
    DV_STATE,
    DV_U,
    INFO_ROWS,
    INFO_SIZE,
    ST_DIVERGED,
    ST_END,
    Constants,
    RunParams,
)
from .plants.base import Plant
from .results import SimulationResult, control_arrays, controller_blocks
from .signals import STOP, deferred_signals

#: Rows of the buffer the loop fills before handing them to its sinks.
CHUNK_ROWS = 65_536


def n_steps(horizon: float, dt: float) -> int:
    """Number of plant steps of length ``dt`` [s] covering ``horizon`` [s]."""
    return int(round(horizon / dt))


class Sink(Protocol):
    """Receives a run chunk by chunk: ``open(meta)``, ``write(chunk, start)``, ``close(meta)``.

    ``chunk`` is a :class:`SimulationResult` over rows ``start .. start + len`` whose arrays are
    reused after ``write`` returns: a sink copies what it keeps. ``close`` gets the final meta
    (status, message, wall time) and is called whatever ended the run.
    """

    def open(self, meta: dict[str, Any]) -> None: ...

    def write(self, chunk: SimulationResult, start: int) -> None: ...

    def close(self, meta: dict[str, Any]) -> None: ...


class MemorySink:
    """Keeps the whole run in preallocated arrays; :meth:`result` returns it."""

    def __init__(self) -> None:
        self._res: SimulationResult | None = None
        self._rows = 0

    def open(self, meta: dict[str, Any]) -> None:
        self._res = allocate(meta["rows"], meta)

    def write(self, chunk: SimulationResult, start: int) -> None:
        res = self._res
        m = chunk.t.shape[0]
        for name, arr in chunk.arrays().items():
            if name != "d_hat" and not name.startswith("extra_"):
                getattr(res, name)[start:start + m] = arr
        for k, v in chunk.extras.items():
            res.extras[k][start:start + m] = v
        self._rows = start + m

    def close(self, meta: dict[str, Any]) -> None:
        self._res.meta = meta

    def result(self) -> SimulationResult:
        res = self._res
        return res if self._rows == res.t.shape[0] else res.truncated(self._rows)


def widths(meta: dict[str, Any]) -> dict[str, int]:
    """Columns of each result array of a run with this meta (n states, m inputs): the loop's
    own (:data:`fadi_mj.loops.BLOCKS`), then the controller part's blocks."""
    n, m = meta["n"], meta.get("m", 1)
    out = {"t": 1, "x": n, "x_meas": n, "y_ref": m, "dy_ref": m, "u": m, "u_applied": m,
           "d": n}
    out.update((name, len(b["labels"])) for name, b in controller_blocks(meta).items())
    return out


def allocate(rows: int, meta: dict[str, Any]) -> SimulationResult:
    """An empty result of ``rows`` samples for a run with this meta."""
    return _result({k: np.empty((rows, c)) for k, c in widths(meta).items()},
                   {k: np.empty((rows, len(lab))) for k, lab in meta["extra_labels"].items()},
                   meta)


def _result(arrays: dict[str, np.ndarray], extras: dict[str, np.ndarray],
            meta: dict[str, Any]) -> SimulationResult:
    return SimulationResult.from_arrays(arrays, extras, meta)


def _layout(meta: dict[str, Any]) -> tuple[np.ndarray, int, dict[str, tuple[int, int]]]:
    """Column offsets of the blocks of a row, in the loop's order of ``O``
    (:data:`fadi_mj.loops.BLOCKS`, the extras, the controller part's blocks), the row width,
    and the column range of every array and extra. The columns hold the loop's blocks, the
    part's, then the extras."""
    w = widths(meta)
    offsets, ranges, col = [], {}, 0
    part = [name for name in w if name not in BLOCKS]
    starts = {}
    for block in (*BLOCKS, *part):
        starts[block] = col
        ranges[block] = (col, col + w[block])
        col += w[block]
    extras_at = col
    for name, labels in meta["extra_labels"].items():
        ranges[f"extra:{name}"] = (col, col + len(labels))
        col += len(labels)
    offsets = [starts[b] for b in BLOCKS] + [extras_at] + [starts[b] for b in part]
    return np.array(offsets, dtype=np.int64), max(col, 1), ranges


def _views(buf: np.ndarray, rows: int, ranges: dict[str, tuple[int, int]],
           meta: dict[str, Any]) -> SimulationResult:
    """The first ``rows`` rows of the loop's buffer as a result (views, no copy)."""
    b = buf[:rows]
    arrays = {k: b[:, lo:hi] for k, (lo, hi) in ranges.items() if not k.startswith("extra:")}
    extras = {k[6:]: b[:, lo:hi] for k, (lo, hi) in ranges.items() if k.startswith("extra:")}
    return _result(arrays, extras, meta)


def run_meta(plant: Plant, controller: Any, horizon: float, dt: float,
             meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The metadata known before a run: sizes, labels, units, step, and the controller
    part's recorded blocks (``controller_blocks``: name -> labels, units, what)."""
    part = part_of(controller)
    _check_blocks(part.blocks())
    system = part.system
    n = system.n
    out = dict(meta or {})
    out.update(
        n=n,
        m=system.m,
        rows=n_steps(horizon, dt) + 1,
        dt=dt,
        horizon=horizon,
        M=system.M if system.m == 1 else list(system.limits),
        state_labels=list(system.state_labels),
        state_units=list(system.state_units),
        input_label=system.input_label if system.m == 1 else list(system.input_labels),
        input_unit=system.input_unit if system.m == 1 else list(system.input_units),
        input_labels=list(system.input_labels),
        input_units=list(system.input_units),
        chains=list(system.chain_lengths),
        chain_starts=list(system.cstart),
        z_labels=[],
        extra_labels={k: list(v) for k, v in plant.extra_labels.items()},
        controller_blocks={b.name: b.as_meta() for b in part.blocks()},
    )
    out.update(part.meta())
    return out


#: Names a controller part's block cannot take: the result's own arrays, attributes and
#: fields, and the other members of ``trajectory.npz``.
_TAKEN = {*BLOCKS, "d_hat", "meta", "labels", "units", "controller", "extras"}


def _check_blocks(blocks: Sequence[Any]) -> None:
    """ValueError for a controller part whose blocks' names clash (with the loop's arrays,
    the result's attributes, ``extra_*``, or each other): their columns would overwrite
    others'."""
    seen: set[str] = set()
    for b in blocks:
        if (b.name in _TAKEN or b.name in seen or b.name.startswith("extra_")
                or hasattr(SimulationResult, b.name)):
            raise ValueError(f"controller block {b.name!r}: the name is taken (by the loop's "
                             f"arrays, the result's attributes, extra_*, or another block)")
        seen.add(b.name)


def _uses_random(items: Any) -> bool:
    from .expr import Expression

    return any(isinstance(e, Expression) and e.uses_random() for e in items or ())


def _check_sizes(shape: dict[str, Any], system: Any) -> None:
    """A plant integrating its own system has the controller's states and inputs (the loop's
    arrays are sized by the controller)."""
    if "plant_cstart" in shape:
        n = shape["plant_cstart"][-1] + shape["plant_clen"][-1]
        m = len(shape["plant_cstart"])
        if (n, m) != (system.n, system.m):
            raise ValueError(f"the plant's system has {n} states and {m} inputs, the "
                             f"controller's {system.n} and {system.m}: they must be equal")


def _check_structure(shape: dict[str, Any], part: Any) -> None:
    """The loop module's shape constants are the controller part's (where it checks them:
    ``check_shape``)."""
    check = getattr(part, "check_shape", None)
    if check is not None:
        check(shape)


def _arrays(obj: Any) -> list[np.ndarray]:
    if isinstance(obj, np.ndarray):
        return [obj]
    if isinstance(obj, tuple):
        return [a for item in obj for a in _arrays(item)]
    return []


def _check_distinct(args: tuple[Any, ...]) -> None:
    """No two arrays a ``noalias`` loop is given overlap in memory (the promise its compiled
    code rests on, :func:`fadi_mj.core.jit.kernel`)."""
    from numpy.lib.array_utils import byte_bounds

    spans = sorted(byte_bounds(a) for a in _arrays(args) if a.nbytes)
    for (_, hi), (lo, _) in itertools.pairwise(spans):
        if lo < hi:
            raise RuntimeError("two arrays of a noalias loop overlap in memory")


#: What a cold compile of one loop takes on a 2-core machine (measured 2026-12-20: 30-37 s
#: for example 1, 18 s of it numba's inlining pass; more for the two-link arm), for the
#: notice before it.
COMPILE_GUESS_S = {False: "20-40 s", True: "40-90 s"}


class Loop:
    """The closed loop of one plant and controller, compiled (where it can be) and ready to
    run chunk by chunk: :meth:`run` fills a buffer and returns (rows, status).

    ``kernel_mode``: ``"auto"`` compiles where numba is installed and can compile every
    function (else the pure-Python path, with :attr:`note` saying why), ``"python"`` never,
    ``"compiled"`` or raises.
    """

    def __init__(self, plant: Plant, controller: Any, reference: Reference,
                 meta: dict[str, Any], divergence_bound: float, chunk_rows: int,
                 kernel_mode: str = "auto",
                 notify: Callable[[str], None] | None = None,
                 expressions: str = "inlined", sampling: Any = None) -> None:
        from . import kernel as K
        from .core.jit import NUMBA_MISSING, available
        from .expr_runtime import random_state
        from .plants.base import check_step

        setup0 = time.perf_counter()
        check_step(plant, meta["dt"])
        self.meta = meta
        self.plant, self.controller = plant, controller
        #: The controller as a part of the loop (:mod:`fadi_mj.parts`).
        self.part = part = part_of(controller)
        system = part.system
        fns = K.Functions(plant.disturbances, reference.functions(), plant.noise)
        code = plant.loop_code()
        from .sampled import inactive

        #: The sampled-data loop's options (fadi_mj.sampled.Sampling), None where inactive.
        self.sampling = sampling if sampling is not None and sampling.active else None
        self.lm = K.build(part.loop_code(), code, fns, system.n, system.m,
                          expressions=expressions, sampled=self.sampling is not None)
        note = ""
        if kernel_mode == "python":
            note = "output.kernel = python"
        elif not available():
            note = f"numba is not available ({NUMBA_MISSING})"
            if kernel_mode == "compiled":
                raise ValueError(f'output.kernel = "compiled": the compiled kernel cannot '
                                 f"run this loop: {note}")
        self.fn = self.lm.function("closed_loop", pure=bool(note),
                                   strict=kernel_mode == "compiled")
        self._note = note
        self.mode = kernel_mode
        rows = meta["rows"]
        self.N = rows - 1
        self.O, ncol, self.ranges = _layout(meta)
        self.buf = np.empty((min(rows, chunk_rows), ncol))
        model = part.loop_code().model
        sysk = model.kernel if model is not None else None
        psys = code.system
        pp = (psys.kernel.params if psys is not None and psys.kernel is not None else (0.0,))
        c = self.lm.constants
        self.args = (
            RunParams(float(meta["dt"]), self.N, float(divergence_bound),
                      plant.noise is not None, bool(part.updated)),
            *part.loop_args(),
            plant.loop_data(),
            Constants(np.array(sysk.params if sysk is not None else (0.0,), dtype=np.float64),
                      np.array(pp, dtype=np.float64), c["cd"], c["cr"], c["cn"]),
            *self.lm.expression_functions(pure=bool(note)),
            random_state(plant.noise_seed if _uses_random(plant.noise) else None),
            K.work_arrays(system.n, system.m),
            (self.sampling.loop_data(system.m, float(meta["dt"]), self._control_columns(meta))
             if self.sampling is not None else inactive()),
        )
        if self.lm.apart:  # the functions compiled for the loop's types, inside its guard
            EX0, RS, W = self.args[5], self.args[9], self.args[10]
            self.fn.before = lambda: self.lm.compile_expressions(W, EX0, RS)
        self.info = np.zeros(INFO_SIZE)
        _check_sizes(self.lm.structure, system)
        _check_structure(self.lm.structure, part)
        if self.lm.noalias:
            _check_distinct((*self.args, self.buf, self.O, self.info))
        # Compiled (or loaded) here, before any step: a user's Python function numba cannot
        # compile is known now (``compiled``, ``note``; in "compiled" mode a ValueError), and
        # typing the arguments is not paid inside the first chunk's steps.
        #: Whether this process compiled the loop (not loaded it from the disk cache).
        self.compiled_now = self.fn.will_compile()
        if self.compiled_now and notify is not None:
            notify(f"compiling the closed loop of this system and plant, once for this "
                   f"machine (about {COMPILE_GUESS_S[system.m > 1]}; later "
                   f"runs load it from {self.lm.path.parent})")
        t0 = time.perf_counter()
        self.fn.notify = notify
        self.fn.prepare(0, 0, *self.args, self.buf, self.O, self.info)
        if self.lm.apart and not self.fn.compiled:  # fell back: the functions' references
            self.args = (*self.args[:6], *self.lm.expression_functions(pure=True),
                         *self.args[9:])
        #: Seconds the compile (or the load from the cache) took.
        self.compile_s = time.perf_counter() - t0
        if self.compiled_now and notify is not None:
            notify(f"compiled the closed loop in {self.compile_s:.1f} s")
        #: Seconds from the start of building the loop to its first step (generating the
        #: module, compiling or loading it, typing the arguments).
        self.setup_s = time.perf_counter() - setup0

    def _control_columns(self, meta: dict[str, Any]) -> list[int]:
        """The row's columns of the controller's arrays (held between its samples)."""
        return [c for name in control_arrays(meta) if name in self.ranges
                for c in range(*self.ranges[name])]

    def run(self, k0: int, k1: int) -> tuple[int, int]:
        """Steps k0 .. k1 - 1 into the buffer from row 0: (rows written, status). On an
        exception (an interrupt among them) ``self.info[INFO_ROWS]`` holds the rows written.
        At most one buffer of steps a call (the compiled loop does not check its bounds)."""
        if not 0 <= k0 <= k1 or k1 - k0 > self.buf.shape[0]:
            raise ValueError(f"Loop.run: steps {k0} .. {k1 - 1} do not fit the buffer of "
                             f"{self.buf.shape[0]} rows")
        self.info[INFO_ROWS] = 0
        return self.fn(k0, k1, *self.args, self.buf, self.O, self.info)

    @property
    def compiled(self) -> bool:
        """Whether the loop runs compiled."""
        return self.fn.compiled

    @property
    def note(self) -> str:
        """Why the loop runs uncompiled (empty where it is compiled)."""
        return self._note or self.fn.note

    def chunk(self, rows: int) -> SimulationResult:
        """The first ``rows`` rows of the buffer as a result (views)."""
        return _views(self.buf, rows, self.ranges, self.meta)

    def divergence(self) -> tuple[str, float]:
        """What diverged (words of the message) and its value."""
        code, idx, value = int(self.info[0]), int(self.info[1]), float(self.info[2])
        if code == DV_STATE:
            return f"state x{idx + 1}", value
        if code == DV_U:
            return "input u" if self.meta.get("m", 1) == 1 else f"input u{idx + 1}", value
        if code >= DV_PART:  # a block of the controller part
            block = self.part.blocks()[code - DV_PART]
            return f"{block.what or block.name} {block.labels[idx]}".strip(), value
        if code == DV_DIST:
            return f"disturbance d{idx + 1}", value
        return "reference", value


def plant_instability(plant: Plant) -> str | None:
    """The plant's own words where its engine found its state unstable (MuJoCo's warnings,
    ``instability()``), else None."""
    check = getattr(plant, "instability", None)
    return check() if check is not None else None


def plant_stage_fault(plant: Plant) -> tuple[int, float] | None:
    """(channel, value) of a disturbance that became non-finite inside the plant's last step,
    where the plant records that (the analytic plant's RK4 stages)."""
    data = plant.loop_data()
    fault = getattr(data, "fault", None)
    if fault is None or fault[0] < 0:
        return None
    return int(fault[0]), float(fault[1])


def run_loop(
    plant: Plant,
    controller: Any,
    reference: Reference,
    horizon: float,
    dt: float,
    sinks: Sequence[Sink],
    meta: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    chunk_rows: int = CHUNK_ROWS,
    kernel_mode: str = "auto",
    notify: Callable[[str], None] | None = None,
    expressions: str = "inlined",
    sampling: Any = None,
) -> dict[str, Any]:
    """Run the closed loop, handing the samples to ``sinks`` in chunks of ``chunk_rows``.

    The loop is compiled per system and plant (:mod:`fadi_mj.kernel`) before any sink opens;
    ``kernel_mode`` ``"auto"`` runs it compiled where it can (meta ``kernel`` says which ran,
    ``kernel_note`` why not), ``"python"`` uncompiled (the same functions), ``"compiled"`` or
    raises ValueError there. Building the loop raises what it raises (nothing is opened then);
    an interrupt while it compiles ends the run before its first step. Memory is bounded by
    the chunk, whatever the horizon. ``expressions`` (``output.expressions``): the
    scenario's functions compiled into the loop (``inlined``) or apart from it, called
    through their address (``apart``: a new expression shape reuses the compiled loop).
    ``sampling`` (:class:`fadi_mj.sampled.Sampling`): the controller's own rate, delay,
    sensors and actuator (None or inactive: the controller at every step, exact).
    Returns the final meta, with ``status`` (``ok``,
    ``diverged``, ``interrupted`` or ``failed``: an exception inside the loop, a user's
    function raising, with ``traceback``), ``message`` and ``wall_time_s``.
    See :func:`simulate` for the parameters and the discretization.
    """
    step = dt * (sampling.every if sampling is not None else 1)
    h = getattr(part_of(controller), "h", None)  # a part discretized for its sample period
    if h is not None and not math.isclose(h, step, rel_tol=1e-9):
        raise ValueError(
            f"the controller ({part_of(controller).name}) is discretized for a {h:g} s "
            f"sample, and the loop would step it every {step:g} s: pass sampling= (the "
            f"scenario's .sampling, for controller.rate) or build it at the loop's step")
    meta = run_meta(plant, controller, horizon, dt, meta)
    if sampling is not None and sampling.active:
        meta.update(sampling.meta(dt))
    status, message = "ok", ""
    loop: Loop | None = None
    wall0 = time.perf_counter()
    try:  # compiling (or loading) the loop may take seconds: an interrupt keeps an empty set
        loop = Loop(plant, controller, reference, meta, divergence_bound, chunk_rows,
                    kernel_mode, notify, expressions, sampling)
        STOP.check()
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted before the first step (at t = 0 s)"
    opened: list[Sink] = []
    try:
        with deferred_signals():  # every sink opens, or none is left half-open
            for sink in sinks:
                try:
                    sink.open(meta)
                except OSError as exc:
                    raise OutputError(_sink_path(sink), exc) from None
                opened.append(sink)
    except KeyboardInterrupt:  # held while they opened: they all are
        status, message = "interrupted", "interrupted before the first step (at t = 0 s)"
    except BaseException:
        _abort(opened)
        raise
    start = 0  # first row of the buffer
    rows = 0  # rows of the current chunk
    k = 0
    try:
        while loop is not None and status == "ok":
            N = loop.N
            k1 = min(k + loop.buf.shape[0], N + 1)
            rows, st = loop.run(k, k1)
            if st == ST_DIVERGED:
                what, value = loop.divergence()
                t = float(loop.buf[rows - 1, 0])
                stage = plant_stage_fault(plant)
                h = float(meta.get("control_dt", dt))  # the controller's own step
                status, message = "diverged", divergence_message(what, value, t, controller,
                                                                 h, stage)
                break
            unstable = plant_instability(plant)
            if unstable is not None:  # MuJoCo reset its state: the rows are not physics
                t0, t1 = k * dt, (k + rows - 1) * dt
                status = "diverged"
                message = (f"the plant became unstable between t = {t0:.6g} and {t1:.6g} s: "
                           f"{unstable}")
                break
            if st == ST_END or k1 > N:
                break
            with deferred_signals():  # the sinks and the count stay consistent
                _flush(sinks, loop, rows, start)
                start += rows
                rows = 0
                loop.info[INFO_ROWS] = 0  # a signal delivered at the block's end loses nothing
            k = k1
            STOP.check()  # an interrupt that library code swallowed still stops the run
            if progress is not None:
                progress(k, N)
    except KeyboardInterrupt:
        rows = int(loop.info[INFO_ROWS]) if loop is not None else 0
        status, message = "interrupted", f"interrupted at t = {(start + rows) * dt:.6g} s"
    except OutputError:
        _abort(sinks)
        raise
    except Exception as exc:  # a user's function raised: keep what was computed
        rows = int(loop.info[INFO_ROWS]) if loop is not None else 0
        status = "failed"
        message = (f"the run raised {type(exc).__name__} at t = {(start + rows) * dt:.6g} s: "
                   f"{exc}")
        meta["traceback"] = traceback.format_exc()
    meta = dict(meta, status=status, message=message,
                kernel=None if loop is None else "compiled" if loop.compiled else "python",
                kernel_note="" if loop is None else loop.note,
                wall_time_s=time.perf_counter() - wall0, rows_written=start + rows,
                setup_time_s=None if loop is None else loop.setup_s,
                loop_module=None if loop is None else str(loop.lm.path),
                compiled_now=loop is not None and loop.compiled_now)
    # Every computed step goes to every sink, whatever signal lands now: the signal is held
    # until the files are complete (then :attr:`STOP` says it came, for the exit code).
    try:
        with deferred_signals():
            try:
                if loop is not None:
                    _flush(sinks, loop, rows, start)
                for i, sink in enumerate(sinks):
                    try:
                        sink.close(meta)
                    except OSError as exc:
                        _abort(sinks[i + 1:])
                        raise OutputError(_sink_path(sink), exc) from None
            except OutputError:
                _abort(sinks)
                raise
    except KeyboardInterrupt:  # the held signal, delivered once every file was written
        if STOP.signal is None:  # no command line to tell (the Python API): the caller's
            raise
    return meta


class OutputError(OSError):
    """A result file could not be written (disk full, I/O error, no permission).

    ``path`` is the file; ``reason`` the system's words (``strerror``). The run's
    temporaries are removed before this is raised.
    """

    def __init__(self, path: Any, exc: OSError) -> None:
        super().__init__(exc.errno, exc.strerror or str(exc), str(path) if path else None)
        self.path = path
        self.reason = exc.strerror or str(exc)


def _sink_path(sink: Any) -> Any:
    return getattr(sink, "path", None) or type(sink).__name__


def _abort(sinks: Sequence[Any]) -> None:
    """Drop the temporaries of sinks that will not be closed (their ``abort``, if any)."""
    for sink in sinks:
        abort = getattr(sink, "abort", None)
        if abort is not None:
            try:
                abort()
            except Exception:  # cleaning up after a failure: the first error is the one told
                pass


def canonical_nan(block: np.ndarray) -> None:
    """Make every NaN of ``block`` the one quiet NaN ``numpy.nan`` (bits 0x7ff8...0), in place.

    The hardware's default NaN (x86: sign bit set) and Python's ``math.nan`` (sign bit clear)
    differ only in bits nothing reads, but they made the compiled and the Python paths'
    arrays differ bit for bit (``sin(inf)``). The test is one sum, and the copy runs only
    for a chunk holding a non-finite number (in practice the last, diverged one).
    """
    with np.errstate(all="ignore"):
        if math.isfinite(float(np.sum(block))):
            return
    np.copyto(block, np.nan, where=np.isnan(block))


def _flush(sinks: Sequence[Sink], loop: Loop, rows: int, start: int) -> None:
    if rows == 0:
        return
    canonical_nan(loop.buf[:rows])
    chunk = loop.chunk(rows)
    for sink in sinks:
        try:
            sink.write(chunk, start)
        except OSError as exc:
            raise OutputError(_sink_path(sink), exc) from None


def simulate(
    plant: Plant,
    controller: Any,
    reference: Reference,
    horizon: float,
    dt: float,
    meta: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    sinks: Sequence[Sink] = (),
    sampling: Any = None,
) -> SimulationResult:
    """Run the closed loop for ``horizon`` seconds at step ``dt`` and keep it in memory.

    Parameters
    ----------
    plant : Plant
        Analytic or MuJoCo plant, already at its initial state.
    controller : ADIController or ControllerPart
        FADI or ABB, or any controller part (:mod:`fadi_mj.parts`), at its initial state.
    reference : Reference
        y_r and dy_r/dt.
    horizon, dt : float
        Simulated time and step [s]; ``round(horizon/dt)`` steps, ``+1`` samples.
    meta : dict, optional
        Metadata stored in the result (scenario, plant and controller names, ...).
    progress : callable, optional
        ``progress(step, total)``, called every 0.5 % of the run.
    divergence_bound : float
        A state, u, alpha or an observer state beyond this magnitude (or non-finite), or a
        non-finite disturbance or reference, stops the run with ``meta["status"] =
        "diverged"`` and a message in ``meta["message"]``.
    sinks : sequence of Sink
        Further receivers of the chunks (files, recordings).
    sampling : Sampling, optional
        The controller's own rate, delay, sensors and actuator (:mod:`fadi_mj.sampled`; a
        scenario's ``.sampling``). A controller discretized for a sample period (LADRC, PID:
        ``controller.rate``) must be given the sampling it was built for: a ValueError says
        so otherwise.

    Returns
    -------
    SimulationResult
        Every sample up to the end or to the step where the run stopped.

    Notes
    -----
    Discretization (docs/ALGORITHM.md): at t_k the controller reads x_meas(t_k), its observers
    and fast states are advanced by one step of their discretizations
    (``observer.discretization``, default implicit; ``controller.discretization``, default
    Euler), and the plant is advanced from t_k to t_k + dt with the input held. Ctrl-C
    (KeyboardInterrupt) ends the run with status "interrupted" and the samples so far.
    """
    mem = MemorySink()
    run_loop(plant, controller, reference, horizon, dt, [mem, *sinks], meta, progress,
             divergence_bound, sampling=sampling)
    return mem.result()


#: A run that diverges within this many fast time scales eps of its start diverged from the
#: step, not from the dynamics.
EARLY_EPS = 10.0


def divergence_message(what: str, value: float, t: float, ctrl: Any,
                       dt: float | None = None, stage: tuple[int, float] | None = None) -> str:
    """What diverged, when, and the likely cause.

    ``dt`` is the run's step [s]; ``stage`` = (channel, value) where a disturbance became
    non-finite inside a plant step (an RK4 stage) rather than at a sample.
    """
    if stage is not None:
        start = f"{t - dt:.6g}" if dt is not None else "the last sample"
        return (f"disturbance d{stage[0] + 1} became {stage[1]} inside the plant's step from "
                f"t = {start} to {t:.6g} s (at an intermediate state of RK4: its expression "
                f"left its domain, e.g. log or sqrt of a negative number), so {what} is "
                f"{value}")
    if what.startswith("disturbance"):
        return (f"{what} is {value} at t = {t:.6g} s (its expression left its domain, e.g. log "
                f"or sqrt of a negative number)")
    if what == "reference":
        return f"reference y_r or dy_r/dt is {value} at t = {t:.6g} s"
    kind = "became non-finite" if not math.isfinite(value) else f"reached {value:.3g}"
    if not isinstance(ctrl, ADIController):  # a part says its own likely cause, if any
        hint = getattr(part_of(ctrl), "divergence_hint", None)
        why = hint(what, t, dt) if hint is not None else ""
        return f"{what} {kind} at t = {t:.6g} s" + (f"; likely cause: {why}" if why else "")
    eps = ctrl.gains.eps
    if dt is not None and t <= EARLY_EPS * eps and ctrl.discretization == "euler":
        return (f"{what} {kind} at t = {t:.6g} s, within {t / eps:.2g} eps of the start; "
                f"likely cause: the step is too large for the fast dynamics (dt = {dt:g} s, "
                f"eps = {eps:g}: explicit Euler needs dt well below eps/|df/ds|); use a "
                f"smaller step (plant.dt, or a higher controller.rate) or "
                f"controller.discretization = 'implicit'")
    limits = ctrl.system.limits
    if ctrl.saturate_output and ctrl.saturated():
        at = "/".join(f"{v:g}" for v in limits)  # the limit of each input
        aw = getattr(ctrl, "antiwindup", None)
        aw_kind = aw.kind if aw is not None else "none"
        if aw_kind == "none":
            why = ("the raw u winds up (omega keeps the applied input within M but does not "
                   "bound u; controller.antiwindup = 'clamp' does)")
        else:
            why = (f"the virtual controls wind up (the '{aw_kind}' anti-windup bounds u, not "
                   f"alpha)")
        also = ("; the 'virtual' reading may itself be unstable here: try 'measured'"
                if ctrl.gains.reading == "virtual" else "")
        return (f"{what} {kind} at t = {t:.6g} s; likely cause: the input is saturated at "
                f"|u| = {at} and cannot hold the plant, so {why}{also}")
    hint = (f"likely cause: the step is too large for the fast dynamics (eps = "
            f"{eps:g}; explicit Euler needs dt well below eps / |df/d(slot)|; "
            f"controller.discretization = 'implicit' does not), or the "
            f"'{ctrl.gains.reading}' reading is unstable here")
    return f"{what} {kind} at t = {t:.6g} s; {hint}"
