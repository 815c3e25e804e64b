"""The Python API: what ``fadi-mj`` does, as functions that return objects and raise exceptions.

    import fadi_mj
    sc = fadi_mj.load("numerical", overrides={"controller.eps": 0.002})
    r = fadi_mj.run(sc)                      # a SimulationResult, labelled
    r.to_pandas()                            # pandas, if installed
    cmp = fadi_mj.compare("arm_as_printed")  # MuJoCo vs analytic, FADI vs ABB
    sw = fadi_mj.sweep("antiwindup")         # many runs in parallel processes
    r2 = fadi_mj.load_result("runs/numerical/latest")

Every failure is an exception: a :class:`~fadi_mj.scenario.ScenarioError` (one line naming
the key) for bad input, :class:`Diverged` / :class:`RunFailed` carrying the partial result, and
:class:`Interrupted` (a ``KeyboardInterrupt``) on Ctrl-C. docs/api.md describes it all.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .keys import CONTROLLERS, KERNELS, shortcuts
from .results import LOOP_ARRAYS, SimulationResult, controller_blocks
from .scenario import Scenario, ScenarioError
from .scenario import load as _load_scenario

__all__ = ["Diverged", "Interrupted", "RunError", "RunFailed", "compare", "load",
           "load_result", "run", "sweep"]

Overrides = Mapping[str, Any] | Sequence[str] | None


class RunError(RuntimeError):
    """A run that did not end well: ``result`` holds every sample up to the stop, ``message``
    says what happened (the CLI's message), ``status`` is the run's status."""

    def __init__(self, message: str, result: SimulationResult) -> None:
        super().__init__(message)
        self.message = message
        self.result = result
        self.status = str(result.meta.get("status", ""))


class Diverged(RunError):
    """The run diverged (a state, u, alpha or observer beyond ``output.divergence_bound`` or
    non-finite, or a disturbance left its domain); ``result`` ends at that step."""


class RunFailed(RunError):
    """Code inside the run raised (a user's system function); ``result`` ends before it and
    ``traceback`` holds the traceback text."""

    @property
    def traceback(self) -> str:
        return str(self.result.meta.get("traceback", ""))


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM under the CLI) ended the run; ``result`` holds every sample computed
    before it."""

    def __init__(self, message: str, result: SimulationResult) -> None:
        super().__init__(message)
        self.message = message
        self.result = result


def load(name_or_path: str | os.PathLike[str], overrides: Overrides = None, *,
         trust_code: bool = False) -> Scenario:
    """Load, override, check and build a scenario.

    Parameters
    ----------
    name_or_path : str or path
        A built-in name (``fadi-mj list``) or a TOML file.
    overrides : mapping or sequence of str, optional
        ``{"controller.eps": 0.02, "controller.k[0]": 2.0, "horizon": 5}``: dotted keys with
        Python values (checked exactly as the CLI's ``--set``, which ``["controller.eps=0.02"]``
        also accepts, values as TOML).
    trust_code : bool
        Allow a system given as Python code (``system.kind = "module:function"``).

    Raises
    ------
    ScenarioError
        One line naming the key and what is wrong.
    """
    return _load_scenario(name_or_path, overrides or (), trust_code=trust_code)


def _scenario(scenario: Scenario | str | os.PathLike[str], overrides: Overrides,
              trust_code: bool = False) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario.with_overrides(overrides or ())
    if isinstance(scenario, (str, os.PathLike)):
        return load(scenario, overrides, trust_code=trust_code)
    raise TypeError(f"scenario: expected a Scenario (fadi_mj.load) or a name or path, got "
                    f"{type(scenario).__name__}")


def _progress(progress: bool | Callable[[int, int], None] | None, label: str = ""
              ) -> tuple[Callable[[int, int], None] | None, Callable[[], None]]:
    """A progress callback and its close: True gives the package's bar (on stderr, also in a
    notebook), a callable is used as is."""
    if progress is True:
        from .progress import Progress

        bar = Progress(True, label, force=True, delay=0.0)
        return bar, bar.close
    if callable(progress):
        return progress, lambda: None
    return None, lambda: None


def run(scenario: Scenario | str | os.PathLike[str], overrides: Overrides = None, *,
        plant: str | None = None, controller: str | None = None, reading: str | None = None,
        out: str | os.PathLike[str] | None = None, record: bool | None = None,
        overwrite: bool = False, progress: bool | Callable[[int, int], None] | None = None,
        kernel: str | None = None, raise_on_divergence: bool = True,
        trust_code: bool = False) -> SimulationResult:
    """Run one scenario and return its result (every sample, in memory).

    Parameters
    ----------
    scenario : Scenario, str or path
        A built scenario (:func:`load`) or a name or file to load.
    overrides : mapping or sequence of str, optional
        Applied before the run, as :func:`load`'s.
    plant, controller, reading : str, optional
        Shorthands for ``plant.kind``, ``controller.kind`` (``fadi``/``abb``) and
        ``controller.reading`` (``measured``/``virtual``).
    out : path, optional
        Also write ``trajectory.npz``, ``summary.json`` (and ``recording.rrd``) there, as
        ``fadi-mj run --out`` does; an existing non-empty folder is refused unless
        ``overwrite``, and the folder is locked while the run writes it, as ``--out`` is.
    record : bool, optional
        Write ``recording.rrd`` (default: when ``out`` is given).
    progress : bool or callable, optional
        True: a progress bar on stderr (in a notebook too); a callable gets (step, total).
    kernel : str, optional
        ``auto``, ``python`` or ``compiled``: overrides ``output.kernel``.
    raise_on_divergence : bool
        True (default): a diverged run raises :class:`Diverged`; False returns its result
        (``result.meta["status"] == "diverged"``).
    trust_code : bool
        As :func:`load`'s, when ``scenario`` is a name or path.

    Returns
    -------
    SimulationResult
        Arrays (N, k) with labels and units (:meth:`~SimulationResult.labels`,
        :meth:`~SimulationResult.units`), ``meta`` with the status and the resolved scenario.

    Raises
    ------
    ScenarioError
        Bad input (before anything runs).
    Diverged, RunFailed
        The run stopped; the exception's ``result`` holds every sample before the stop.
    Interrupted
        Ctrl-C; ``result`` holds every sample computed.
    FileExistsError
        ``out`` exists, is not empty, and ``overwrite`` is False.
    BlockingIOError
        Another fadi-mj run holds ``out`` (its lock, as ``--out``'s).
    """
    extra = shortcuts(controller, plant, reading)
    sc = _scenario(scenario, overrides, trust_code)
    if extra:
        sc = sc.with_overrides(extra)
    if kernel is not None and kernel not in KERNELS:
        raise ScenarioError(f"kernel: expected {', '.join(KERNELS)}, got {kernel!r}")
    cb, close = _progress(progress)
    try:
        if out is None:
            from .runner import run_scenario

            if record:
                raise ScenarioError("record: a recording is written to a folder: give out=")
            try:
                res = run_scenario(sc, progress=cb, kernel=kernel)
            except ValueError as exc:  # the plant could not be built
                raise ScenarioError(str(exc)) from None
        else:
            from .runner import locked_folder, run_to_files

            with locked_folder(Path(out), overwrite) as folder:
                try:
                    info = run_to_files(sc, folder, record=True if record is None else record,
                                        progress=cb, keep=True, kernel=kernel)
                except ValueError as exc:
                    raise ScenarioError(str(exc)) from None
            res = info["result"]
    finally:
        close()
    status = res.meta.get("status", "ok")
    message = str(res.meta.get("message", ""))
    if status == "interrupted":
        raise Interrupted(message, res)
    if status == "failed":
        raise RunFailed(message, res)
    if status == "diverged" and raise_on_divergence:
        raise Diverged(message, res)
    return res


def compare(scenario: Scenario | str | os.PathLike[str], overrides: Overrides = None, *,
            plants: Sequence[str] | None = None, controllers: Sequence[str] = CONTROLLERS,
            trust_code: bool = False) -> Any:
    """Run a scenario on several plants under several controllers (``fadi-mj compare``).

    Returns a :class:`fadi_mj.studies.compare.Comparison`: ``runs`` (``"run/<plant>/<controller>"``
    -> result), ``summaries``, ``pairs`` (max and RMS differences between runs), ``analysis``;
    ``to_pandas()``. Diverged runs are kept (their ``meta["status"]`` says so), not raised.

    Raises
    ------
    ScenarioError
        Bad input, an unknown plant or controller among them.
    """
    from .studies.compare import compare as _compare

    sc = _scenario(scenario, overrides, trust_code)
    try:
        return _compare(sc, plants, controllers)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def benchmark(out: str | os.PathLike[str], *, samples: int = 3, seed: int = 0,
              controllers: Sequence[str] | None = None, families: Sequence[str] | None = None,
              horizon: float | None = None, jobs: int | None = None, engine: str = "local",
              scheduler: str | None = None, figures: bool = True, record: bool = True,
              kernel: str | None = None, docs: str | os.PathLike[str] | None = None
              ) -> dict[str, Any]:
    """Every controller on every shipped scenario family (``fadi-mj benchmark``;
    :func:`fadi_mj.studies.benchmark.run_benchmark` says more).

    ``controllers`` and ``families`` pick subsets by name
    (:data:`fadi_mj.studies.benchmark.CONTROLLERS`, ``FAMILIES``); ``horizon`` [s] and
    ``kernel`` override every run's. ``docs`` (the whole benchmark only): a document whose
    generated blocks are rewritten from the result (``docs/BASELINES.md``;
    :mod:`fadi_mj.studies.benchmark_doc`). Returns ``table`` (one line per family, plant and
    controller), ``rows`` (one per run), ``wall_time_s`` and ``files`` (in ``out``, then the
    document's).
    """
    from .studies import benchmark as B

    known = {f.name: f for f in B.FAMILIES}
    bad = [f for f in (families or ()) if f not in known]
    if bad:
        raise ValueError(f"families: {', '.join(bad)}: choose from {', '.join(known)}")
    if docs is not None:
        from .studies.benchmark_doc import check_document

        if families or controllers or horizon is not None or not figures:
            raise ValueError("docs: the document holds the whole benchmark with its figures "
                             "(no families, controllers, horizon or figures=False)")
        check_document(Path(docs).read_text(), docs)
    fams = tuple(known[f] for f in families) if families else B.FAMILIES
    res = B.run_benchmark(Path(out), samples, seed, jobs, engine, scheduler, fams,
                          tuple(controllers or B.CONTROLLERS), horizon, kernel,
                          figures=figures, record=record)
    if docs is not None and not res["interrupted"]:
        from .studies.benchmark_doc import write_docs

        res["files"] += [str(f) for f in write_docs(Path(docs), res)]
    return res


def tune(scenario: str | os.PathLike[str], controller: str | None = None, trials: int = 50,
         out: str | os.PathLike[str] | None = None, *, progress: bool = True,
         **kw: Any) -> Any:
    """Tune a scenario's controller with Optuna (``fadi-mj tune``; docs/TUNING.md): its
    search space, a stored study in ``out`` (default ``runs/tune/<scenario>-<controller>``,
    as the command's) that the same call goes on from, ``best.toml`` and the held-out check.
    ``kw``: :func:`fadi_mj.studies.tune.tune`'s (``sampler``, ``storage``, ``space``,
    ``sets``, ``objective``, ``holdout``, ``jobs``, ``engine``, ``scheduler``, ``batch``,
    ``figures``, ``record``). Its warnings go to :mod:`warnings`. Needs the ``[tune]``
    extra.

    Returns
    -------
    fadi_mj.studies.tune.TuneResult
        ``best`` (the gains), ``best_score``, ``default_score``, ``holdout``, ``files``.

    Raises
    ------
    fadi_mj.studies.tune.TuneError
        Bad input, or Optuna missing (one line saying what to install).
    """
    import warnings

    from .progress import Progress
    from .studies import tune as T

    if out is None:
        kind = controller or T.setup(str(scenario), None, kw.get("sets", ()),
                                     objective=kw.get("objective"),
                                     sampler=kw.get("sampler", "tpe")).sc.spec.controller.kind
        out = Path("runs") / "tune" / f"{Path(str(scenario)).stem}-{kind}"
    bar = Progress(True, "tune ", unit="trials", delay=0.0, force=True) if progress else None
    kw.setdefault("warn", lambda msg: warnings.warn(msg, stacklevel=3))
    try:
        return T.tune(str(scenario), controller, trials, Path(out), progress=bar, **kw)
    finally:
        if bar is not None:
            bar.close()


def sweep(target: Any, *, grid: Mapping[str, Any] | None = None,
          ranges: Mapping[str, Any] | None = None, samples: int | None = None,
          seed: int | None = None, sets: Overrides = None, metrics: Sequence[str] | None = None,
          jobs: int | None = None, out: str | os.PathLike[str] | None = None,
          overwrite: bool = False, progress: bool | Callable[..., None] | None = None,
          record: bool = True, **engine: Any) -> Any:
    """Run one scenario at many points in parallel processes (``fadi-mj sweep``).

    Parameters
    ----------
    target : str, path or Sweep
        A sweep file or built-in sweep name (``antiwindup``), a scenario name or file, or a
        :class:`fadi_mj.studies.sweep.Sweep`.
    grid : mapping, optional
        ``{"controller.eps": [0.01, 0.03], "plant.constants.M0": "0.2:0.8:7"}``: values as a
        list or the CLI's ``lo:hi:n[:log]`` text; axes are crossed.
    ranges : mapping, optional
        ``{"plant.constants.M0": (0.2, 1.0)}`` or ``"0.2:1:log"``: random axes, drawn
        ``samples`` times from ``seed``.
    sets : mapping or sequence of str, optional
        Values fixed for every point.
    metrics : sequence of str, optional
        What the sweep's plot shows.
    jobs : int, optional
        Worker processes (default: every core).
    out : path, optional
        Also write there what ``fadi-mj sweep --out`` writes: ``sweep.csv``, ``sweep.json``,
        ``sweep.rrd`` (with ``record``), and ``sweep.parquet`` and ``sweep.png`` where
        pandas and matplotlib are installed (a warning says which is missing). The folder is
        locked while the sweep runs, as ``--out`` is.
    overwrite : bool
        Write into a non-empty ``out``.
    record : bool
        With ``out``: also ``sweep.rrd``.
    progress : bool or callable, optional
        True: a progress bar; a callable gets (done, total, row).
    **engine
        Passed to :func:`fadi_mj.studies.sweep.run_sweep` (``engine="dask"``, ``scheduler=...``
        where the engine is installed).

    Returns
    -------
    fadi_mj.studies.sweep.SweepResult
        ``rows`` (one dict per point: the swept keys, ``status``, the metrics), ``to_pandas()``.

    Raises
    ------
    ScenarioError
        A bad target, key or value (the sweep's own checks: ``SweepError``, a ScenarioError).
    FileExistsError, BlockingIOError
        As :func:`run` for ``out``.
    """
    from .scenario import toml_value
    from .studies import sweep as S

    sw = target if isinstance(target, S.Sweep) else None
    if sw is None:
        sw = S.load_sweep(str(target))
        if sw is None:
            _load_scenario(str(target))  # a scenario? (raises ScenarioError if not)
            sw = S.Sweep(str(target), name=Path(str(target)).stem)
    for key, values in (grid or {}).items():
        sw.grid.append(S.parse_grid(f"{key}={_axis_text(values)}", "grid"))
    for key, values in (ranges or {}).items():
        if not isinstance(values, str):
            lo, hi = values
            values = f"{lo}:{hi}"
        sw.ranges.append(S.parse_range(f"{key}={values}", "ranges"))
    if samples is not None:
        sw.samples = samples
    if seed is not None:
        sw.seed = seed
    if sets:
        sw.sets += ([f"{k}={toml_value(v)}" for k, v in sets.items()]
                    if isinstance(sets, Mapping) else list(sets))
    if metrics:
        sw.metrics = list(metrics)
    sw.check()
    cb, close = None, (lambda: None)
    if progress is True:
        from .progress import SweepProgress

        bar = SweepProgress(True, force=True)
        cb, close = bar, bar.close
    elif callable(progress):
        cb = progress
    if out is None:
        try:
            return S.run_sweep(sw, jobs, cb, **engine)
        finally:
            close()
    from .runner import locked_folder

    address = None
    if engine.get("engine") == "dask":  # as sweep.json names it: the address actually used
        from .studies.sweep.dask import scheduler_address

        address = scheduler_address(engine.get("scheduler"))
    with locked_folder(Path(out), overwrite) as folder:
        S.clear_points(folder)
        try:
            res = S.run_sweep(sw, jobs, cb, **engine)
        finally:
            close()
        S.write_sweep_files(res, sw, folder, sw.name or Path(sw.scenario).stem,
                            address, engine.get("keep_trajectories"),
                            record=record, warn=lambda line: warnings.warn(line,
                                                                           stacklevel=3))
    return res


def _axis_text(values: Any) -> str:
    """A grid axis's values as the CLI's text (a list: TOML values joined by commas)."""
    from .scenario import toml_value

    if isinstance(values, str):
        return values
    return ",".join(toml_value(v) for v in values)


def load_recording(path: str | os.PathLike[str]) -> Any:
    """A run's ``recording.rrd`` read back as arrays, by entity path (the layout of
    docs/recording.md): :func:`fadi_mj.recording.load_recording`, which says more."""
    from .recording import load_recording as read  # lazy: only recording.py imports rerun

    return read(path)


def _hold_samples(path: Path, arrays: dict[str, np.ndarray], control: list[str],
                  every: int, kept: int) -> None:
    """The controller's arrays, kept at its samples (every ``every``-th step: trajectory.npz
    of a controller at its own rate), held between them at the file's rows (every
    ``kept``-th step) again, as the run gave them."""
    rows = arrays["t"].shape[0]
    idx = (np.arange(rows) * kept) // every
    for k in control:
        a = arrays[k]
        if rows and (every < 1 or a.shape[0] <= idx[-1]):
            raise ValueError(f"{path}: damaged: {k} has {a.shape[0]} samples, fewer than "
                             f"its {rows} rows of t need (a sample every {every} steps)")
        arrays[k] = a[idx]


def load_result(folder: str | os.PathLike[str]) -> SimulationResult:
    """The result a run wrote to ``folder`` (``trajectory.npz`` with its labels and meta,
    and ``summary.json``), as :func:`run` returns it.

    Raises
    ------
    FileNotFoundError
        No ``trajectory.npz`` in ``folder``.
    ValueError
        A file that is not a fadi-mj trajectory (names the missing array), or a damaged or
        truncated one (arrays of different lengths, a zip or JSON that does not read).
    """
    folder = Path(folder)
    path = folder / "trajectory.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no trajectory.npz (run fadi-mj run --out {folder})")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = set(data.files)
            missing = [k for k in LOOP_ARRAYS if k not in names]
            if missing:
                raise ValueError(f"{path}: not a fadi-mj trajectory (no {', '.join(missing)})")
            meta = json.loads(str(data["meta"])) if "meta" in names else {}
            blocks = (controller_blocks(meta) if "n" in meta
                      else {k: None for k in ("z", "alpha", "omega", "e")})
            arrays = {k: data[k] for k in (*LOOP_ARRAYS, *blocks) if k in names}
            extras = {k[6:]: data[k] for k in sorted(names) if k.startswith("extra_")}
            control = [k for k in meta.get("control_arrays", ()) if k in arrays]
    except ValueError:
        raise
    except Exception as exc:  # a truncated or damaged file: zip, npy or JSON errors
        raise ValueError(f"{path}: damaged or truncated ({type(exc).__name__}: "
                         f"{str(exc)[:120]})") from None
    if control and all(arrays[k].ndim == 2 for k in (*control, "t")):
        _hold_samples(path, arrays, control, int(meta.get("control_arrays_every", 1)),
                      int(meta.get("trajectory_every", 1)))
    rows = {k: v.shape[0] for k, v in [*arrays.items(), *extras.items()]
            if v.ndim == 2} if all(v.ndim == 2 for v in arrays.values()) else None
    if rows is None or len(set(rows.values())) > 1:
        shapes = {k: v.shape for k, v in arrays.items()}
        raise ValueError(f"{path}: damaged: its arrays are not (samples, columns) of one "
                         f"length: {shapes}")
    summary = folder / "summary.json"
    if summary.is_file():
        try:
            meta.setdefault("summary", json.loads(summary.read_text()))
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"{summary}: damaged or truncated ({exc})") from None
        for key in ("status", "message"):
            meta.setdefault(key, meta["summary"].get(key))
    if not meta:  # a trajectory from before the labels were stored: what the arrays say
        n, m = arrays["x"].shape[1], arrays["u"].shape[1]
        meta = {"n": n, "m": m, "z_labels": [], "extra_labels": {}, "M": math.inf}
    return SimulationResult.from_arrays(arrays, extras, meta)
