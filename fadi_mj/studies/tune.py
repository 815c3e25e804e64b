"""``fadi-mj tune``: a controller's gains found by an optimizer (Optuna), with a stored study
that resumes, the same budget and samples for every controller, and a held-out check
(docs/TUNING.md).

A trial is one set of gains (the controller's search space:
:mod:`fadi_mj.controllers.space`), scored on the scenario (``robust = "none"``) or on its
nominal run and a seeded Monte Carlo of payload mass and disturbance amplitude (the
benchmark's draws, the same for every trial and every controller: common random numbers),
by the mean or the worst case. Every run is a sweep point (:func:`~fadi_mj.studies.sweep.
run_point`) on worker processes of this machine or on a Dask cluster. The study lives in a
database (SQLite in the output folder by default): a trial is stored when it is scored, so a
study stopped by Ctrl-C, SIGTERM or a kill goes on from its stored trials when the same
command runs again; the trials in flight when it stopped are run again.

Optuna is the ``[tune]`` extra (``pip install "fadi-mj[tune]"``), imported only here.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import socket
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..controllers.space import Space, check_range, space_of, split_key

#: Where the extra is missing: the line that says what to install.
NEEDS = 'fadi-mj tune needs Optuna: pip install "fadi-mj[tune]"'
#: The objectives (``--objective``): the run summary's metric each one minimizes, its unit.
OBJECTIVES = {
    "rms": ("rms_error", "y"),
    "abs_error:1": ("abs_error_1", "y"), "abs_error:2": ("abs_error_2", "y"),
    "abs_error:5": ("abs_error_5", "y"), "abs_error:end": ("abs_error_end", "y"),
    "settling_time": ("settling_time", "s"),
    "control_energy": ("control_energy", "u^2 s"),
}
ROBUST = ("none", "mean", "worst")
SAMPLERS = ("tpe", "cmaes")
#: A run that did not end ``ok`` (diverged, failed) scores PENALTY_DIVERGED (2 - t/T): from
#: 1000 for one that diverged at its end to 2000 for one that diverged at t = 0, above any
#: score of a run that tracks, and lower the longer it lasted (the sampler sees which way
#: is better).
PENALTY_DIVERGED = 1000.0
#: Added to a run that ends ``ok`` but lost tracking (RMS error over the scenario's
#: ``output.tracking_tolerance``: the arm lost).
PENALTY_LOST = 100.0
#: Per unit of saturated fraction above ``max_saturation``.
PENALTY_SATURATION = 100.0
#: A trial whose gains break a constraint of the space (no run).
PENALTY_CONSTRAINT = 3000.0
#: The plant constant that is the payload mass, per system kind (the Monte Carlo scales it).
PAYLOAD = {"arm": "M0", "two_link": "mp"}
#: Local worker processes run a point again this many times after losing it (a killed
#: worker) before its trial fails (and its gains are queued once more).
RETRIES = 2
#: Seeds are within 0 .. SEEDS - 1 (numpy's).
SEEDS = 2 ** 32


class TuneError(ValueError):
    """Bad input to a tune: one line (the command line's exit status 2)."""


def require() -> Any:
    """The optuna module, or a :class:`TuneError` saying what to install."""
    try:
        import optuna
    except ImportError:
        raise TuneError(NEEDS) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


# ------------------------------------------------------------------------------ the settings
@dataclass(frozen=True)
class Objective:
    """What a trial minimizes: a metric of the run summary (:data:`OBJECTIVES`), with its
    penalties, on the nominal run or robustly over the Monte Carlo samples.

    Parameters
    ----------
    metric : str
        A key of :data:`OBJECTIVES`.
    robust : str
        ``none`` (the scenario as given), ``mean`` or ``worst`` over the nominal run and the
        ``samples`` draws.
    samples : int
        Monte Carlo draws of (payload mass, disturbance amplitude) factors, U[0.5, 1.5] each.
    seed : int
        The draws' seed (the held-out draws are another stream of it).
    max_saturation : float
        A saturated fraction above it costs PENALTY_SATURATION per unit (1: no penalty).
    chattering_weight : float
        Adds this weight times the chattering (total variation of the input per second)
        [objective's unit / (unit of u / s)] (0: none).
    """

    metric: str = "rms"
    robust: str = "none"
    samples: int = 4
    seed: int = 0
    max_saturation: float = 1.0
    chattering_weight: float = 0.0

    def check(self) -> None:
        """A :class:`TuneError` naming the option at fault, if any."""
        if self.metric not in OBJECTIVES:
            raise TuneError(f"--objective: {self.metric!r} is not one of "
                            f"{', '.join(OBJECTIVES)}")
        if self.robust not in ROBUST:
            raise TuneError(f"--robust: {self.robust!r} is not one of {', '.join(ROBUST)}")
        if self.robust != "none" and self.samples < 1:
            raise TuneError(f"--samples: a robust score needs >= 1 Monte Carlo sample, got "
                            f"{self.samples}")
        if not 0.0 <= self.max_saturation <= 1.0:
            raise TuneError(f"--max-saturation: must be within 0..1 (a fraction of the "
                            f"run), got {self.max_saturation:g}")
        if not (self.chattering_weight >= 0 and math.isfinite(self.chattering_weight)):
            raise TuneError(f"--chattering-weight: must be >= 0, got "
                            f"{self.chattering_weight:g}")
        if not 0 <= self.seed < SEEDS:
            raise TuneError(f"--seed: must be within 0 .. 2^32 - 1, got {self.seed}")

    def draws(self) -> list[tuple[float, float]]:
        """(mass factor, disturbance factor) of every scored run: the nominal (1, 1) first,
        then the draws (robust)."""
        from .benchmark import _draws

        extra = _draws(self.samples, 2 * self.seed) if self.robust != "none" else []
        return [(1.0, 1.0), *extra]

    def holdout(self, k: int) -> list[tuple[float, float]]:
        """``k`` draws the study never sees (the seed's other stream)."""
        from .benchmark import _draws

        return _draws(k, 2 * self.seed + 1)

    def run_score(self, row: Mapping[str, Any], horizon: float) -> float:
        """The score of one run (its sweep row), penalties included."""
        if row.get("status") != "ok":
            t = row.get("t_end")
            frac = min(max(float(t) / horizon, 0.0), 1.0) if t is not None else 0.0
            return PENALTY_DIVERGED * (2.0 - frac)
        v = row.get(OBJECTIVES[self.metric][0])
        if v is None and self.metric == "settling_time":
            v = horizon  # never settled: the whole run
        if v is None or not math.isfinite(float(v)):  # an ok run has them: never in practice
            return PENALTY_DIVERGED * 2.0
        score = float(v)
        if row.get("tracking") == "lost":
            score += PENALTY_LOST
        sat = float(row.get("saturated_fraction") or 0.0)
        if sat > self.max_saturation:
            score += PENALTY_SATURATION * (sat - self.max_saturation)
        if self.chattering_weight:
            score += self.chattering_weight * float(row.get("chattering") or 0.0)
        return score

    def combine(self, scores: Sequence[float]) -> float:
        """A trial's score from its runs' (nominal first)."""
        if self.robust == "worst":
            return max(scores)
        if self.robust == "mean":
            return math.fsum(scores) / len(scores)
        return scores[0]


def parse_space(items: Sequence[str]) -> dict[str, tuple[float, float, bool | None]]:
    """``--space NAME=LO:HI[:log|lin]`` items -> name -> (lo, hi, log or None: the gain's
    own scale)."""
    out: dict[str, tuple[float, float, bool | None]] = {}
    for item in items:
        key, sep, rng = item.partition("=")
        parts = rng.split(":")
        if not sep or not key.strip() or len(parts) not in (2, 3):
            raise TuneError(f"--space {item}: expected NAME=LO:HI or NAME=LO:HI:log|lin")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise TuneError(f"--space {item}: LO and HI must be numbers") from None
        log = None
        if len(parts) == 3:
            if parts[2] not in ("log", "lin"):
                raise TuneError(f"--space {item}: the scale is log or lin, got {parts[2]!r}")
            log = parts[2] == "log"
        key = key.strip()
        try:  # a log scale given here (a gain's own is checked once it is known)
            check_range(key, lo, hi, bool(log))
        except ValueError as exc:
            raise TuneError(str(exc)) from None
        out[key] = (lo, hi, log)
    return out


@dataclass
class Setup:
    """A checked tune: the base scenario (the user's ``--set`` and controller applied), the
    search space, the objective, and what identifies its study."""

    scenario: str
    sets: list[str]
    sc: Any
    space: Space
    objective: Objective
    name: str
    identity: dict[str, Any] = field(default_factory=dict)

    @property
    def horizon(self) -> float:
        """The runs' horizon [s]."""
        return float(self.sc.horizon)

    def sample_sets(self, draw: tuple[float, float]) -> list[str]:
        """The overrides of one Monte Carlo draw (the nominal scales by 1.0: the same bits,
        and one expression shape, so one compiled loop for every run)."""
        from ..scenario import toml_value

        fm, fd = draw
        out = []
        payload = PAYLOAD.get(self.sc.system.kind)
        if payload is not None and fm != 1.0:
            mass = getattr(self.sc.true.params, payload)
            out.append(f"plant.constants.{payload}={mass * fm!r}")
        dists = list(self.sc.spec.disturbance.d)
        out.append("disturbance.d=" + toml_value([f"{fd!r}*({d})" for d in dists]))
        return out

    def task(self, params: Mapping[str, float], draw: tuple[float, float], point: int,
             sample: int) -> dict[str, Any]:
        """The sweep task of one run of a trial (with the modules that register the user's
        domains and controllers, which a worker imports)."""
        from .. import controllers, domains

        return {"scenario": self.scenario, "sets": [*self.sets, *self.sample_sets(draw),
                                                    *self.space.overrides(params)],
                "point": point, "sample": sample, "values": {},
                "domain_modules": [*domains.modules(), *controllers.modules()],
                "trust_code": False}

    def scenario_with(self, params: Mapping[str, float]) -> Any:
        """The base scenario with these gains (what best.toml holds)."""
        from ..scenario import load

        return load(self.scenario, [*self.sets, *self.space.overrides(params)])


def setup(scenario: str, controller: str | None = None, sets: Sequence[str] = (),
          space: Mapping[str, tuple[float, float, bool | None]] | Sequence[str] = (),
          objective: Objective | None = None, sampler: str = "tpe") -> Setup:
    """Check a tune's input and build its base scenario and space (nothing is written).

    Parameters
    ----------
    scenario, controller, sets, space, objective, sampler
        As :func:`tune`'s.

    Returns
    -------
    Setup
        The base scenario (``controller.kind``, ``sets`` and one expression shape for every
        draw), its space (``--set`` gains out, ``space`` ranges in) and the study's name
        and identity.

    Raises
    ------
    TuneError, ScenarioError
        One line naming what is wrong.
    """
    from ..scenario import load
    from ..scenario.files import in_folder

    objective = objective or Objective()
    objective.check()
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler: {sampler!r} is not one of {', '.join(SAMPLERS)}")
    scenario = in_folder(str(scenario), Path.cwd())
    user = list(sets)
    base = [*user]
    if controller is not None:
        base.insert(0, f"controller.kind={json.dumps(controller)}")
    # one expression shape per system, plant and controller: a new draw compiles nothing
    base.append('output.expressions="apart"')
    sc = load(scenario, base)
    metric = OBJECTIVES[objective.metric][0]
    needs = {"rms_error": 2.0, "abs_error_1": 1.0, "abs_error_2": 2.0, "abs_error_5": 5.0}
    if metric in needs and not sc.horizon >= needs[metric]:
        raise TuneError(f"--objective {objective.metric}: needs a horizon of at least "
                        f"{needs[metric]:g} s (the scenario's is {sc.horizon:g} s)")
    try:
        sp = space_of(sc)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    fixed = [s.partition("=")[0].strip() for s in user]
    sp = sp.without(fixed)
    ranges = parse_space(space) if not isinstance(space, Mapping) else dict(space)
    for key in ranges:
        if key in fixed or split_key(key)[0] in fixed:
            raise TuneError(f"--space {key}: also fixed by --set")
    try:
        sp = sp.narrowed(ranges)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    if not sp.dims:
        raise TuneError("--set fixes every gain of the space: nothing to tune")
    kind = sc.spec.controller.kind
    digest = hashlib.sha256(sc.toml().encode()).hexdigest()[:16]
    identity = {"scenario": sc.name, "controller": kind, "scenario_sha256": digest,
                "objective": objective.metric, "robust": objective.robust,
                "samples": objective.samples if objective.robust != "none" else 0,
                "seed": objective.seed, "max_saturation": objective.max_saturation,
                "chattering_weight": objective.chattering_weight, "sampler": sampler,
                "space": [[d.name, d.lo, d.hi, d.log] for d in sp.dims]}
    return Setup(scenario, base, sc, sp, objective, f"{sc.name}:{kind}", identity)


# ------------------------------------------------------------------------------- the storage
def connect(storage: str) -> Any:
    """Optuna's storage at the URL ``storage`` (SQLite waits up to 60 s for a lock another
    tune process holds), or a :class:`TuneError` naming it."""
    optuna = require()
    try:
        return optuna.storages.RDBStorage(storage, engine_kwargs={
            "connect_args": {"timeout": 60}} if storage.startswith("sqlite") else None)
    except Exception as exc:
        raise TuneError(f"--storage {storage}: cannot be opened ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0][:160]})") from None


def sampler_of(name: str, seed: int) -> Any:
    """The sampler ``name`` (``tpe``: multivariate, with the constant liar that spreads a
    batch; ``cmaes``), seeded."""
    optuna = require()
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True)


def open_study(st: Setup, rdb: Any, where: str, own: bool) -> Any:
    """The study of ``st`` in the storage ``rdb``: created (its first trial queued: the
    scenario's own gains) or loaded to go on.

    Parameters
    ----------
    st : Setup
        What the study is for; its identity must match a stored study of its name.
    rdb : optuna storage
        :func:`connect`'s.
    where : str
        How a message names the storage (``--out DIR`` or ``--storage URL``).
    own : bool
        The storage is the output folder's own: it holds this one study (a study of
        another name there is refused).

    Raises
    ------
    TuneError
        A study of that name made for another scenario, controller, objective, sampler or
        space, or (``own``) a study of another name: the storage is left as it was.
    """
    optuna = require()
    for _ in range(50):
        names = {s.study_name: s for s in rdb.get_all_studies()}
        others = sorted(n for n in names if n != st.name)
        if own and others:
            raise TuneError(f"{where}: its study.db holds the study {others[0]!r}, not "
                            f"{st.name!r}: use another --out")
        if st.name not in names:
            break
        made = names[st.name].user_attrs.get("fadi_mj")
        if made is None:  # another process is creating it: read it again
            time.sleep(0.1)
            continue
        for k, v in st.identity.items():
            if made.get(k) != v:
                raise TuneError(f"{where}: its study {st.name!r} was made for {k} = "
                                f"{made.get(k)!r}, not {v!r}: use another --out or --storage")
        return optuna.load_study(study_name=st.name, storage=rdb)
    try:
        study = optuna.create_study(study_name=st.name, storage=rdb, direction="minimize")
    except optuna.exceptions.DuplicatedStudyError:  # another process made it just now
        time.sleep(0.5)
        return open_study(st, rdb, where, own)
    study.set_user_attr("fadi_mj", st.identity)
    study.enqueue_trial(st.space.defaults(), user_attrs={"role": "default"})
    return study


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _alive(owner: str) -> bool:
    """Whether the tune process ``host:pid`` still runs (one on another host: assumed so;
    no owner: the trial was asked by a process stopped before it said who it is)."""
    host, _, pid = owner.rpartition(":")
    if not owner:
        return False
    if host != socket.gethostname():
        return True
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def requeue(study: Any, trial: Any, names: Sequence[str], lost: bool = False) -> bool:
    """Fail a stopped trial and queue its gains again (not gains it never got all of; a
    trial whose runs lost their workers (``lost``) once only: it may lose them again); True
    if they were queued. Held from signals: both writes or neither."""
    from ..signals import deferred_signals

    optuna = require()
    params = dict(trial.params)
    again = set(params) == set(names) and not (lost and trial.user_attrs.get("lost"))
    first = trial.user_attrs.get("retry_of", trial.number)
    attrs = {"retry_of": first, **_role(trial), **({"lost": True} if lost else {})}
    with deferred_signals():
        if again:
            study.enqueue_trial(params, user_attrs=attrs)
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    return again


def recover(study: Any, names: Sequence[str], own: bool) -> int:
    """Run again the trials a stopped tune left running, failed and their gains queued
    again; returns how many. In the folder's own storage (``own``: the folder is locked, no
    other tune uses it) every RUNNING trial is a stopped tune's; in a shared one, those whose
    process is gone (on this host: one of another host is assumed alive), or of this
    process's own host and pid (a pid used again: the trial's process is gone)."""
    optuna = require()
    n = 0
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        owner = t.user_attrs.get("owner", "")
        if own or owner == _owner() or not _alive(owner):
            n += requeue(study, t, names)
    return n


def _role(t: Any) -> dict[str, Any]:
    return {"role": t.user_attrs["role"]} if "role" in t.user_attrs else {}


# ------------------------------------------------------------------------------- the engines
class _InProcess:
    """Runs each point here, when asked for the next result (``--jobs 1``: no processes)."""

    def __init__(self) -> None:
        self.todo: list[dict[str, Any]] = []

    def submit(self, task: dict[str, Any]) -> None:
        self.todo.append(task)

    def next(self) -> tuple[dict[str, Any], dict[str, Any]]:
        from .sweep import run_point

        task = self.todo.pop(0)
        return task, run_point(task)

    @property
    def busy(self) -> int:
        return len(self.todo)

    def close(self) -> None:
        self.todo.clear()


class _Pool:
    """Local worker processes (the sweep's: spawned, SIGINT ignored, gone with this process)
    fed one point at a time as they finish; a point whose worker died runs again on a fresh
    one, up to :data:`RETRIES` times, then it is a ``failed`` row."""

    def __init__(self, jobs: int) -> None:
        import multiprocessing
        from collections import Counter, deque

        from .sweep.local import _Worker

        self.ctx = multiprocessing.get_context("spawn")
        self.new = lambda: _Worker(self.ctx)
        self.workers = [self.new() for _ in range(jobs)]
        self.todo: deque[dict[str, Any]] = deque()
        self.tries: Counter[tuple[int, int]] = Counter()

    def submit(self, task: dict[str, Any]) -> None:
        self.todo.append(task)
        self._feed()

    def _feed(self) -> None:
        from .sweep.local import _stop

        for i, w in enumerate(self.workers):
            while w.task is None and self.todo:
                if w.give(self.todo[0]):
                    self.todo.popleft()
                    break
                w.task = None
                _stop([w], now=True)
                w = self.workers[i] = self.new()  # gone before it took the point

    def next(self) -> tuple[dict[str, Any], dict[str, Any]]:
        from multiprocessing.connection import wait

        from .sweep import lost_row
        from .sweep.local import _stop, exit_cause

        while True:
            busy = [i for i, w in enumerate(self.workers) if w.task is not None]
            ready = set(wait([self.workers[i].conn for i in busy]
                             + [self.workers[i].proc.sentinel for i in busy]))
            for i in busy:
                w = self.workers[i]
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                row = w.take()
                task = w.task
                assert task is not None
                if row is not None:
                    w.task = None
                    self._feed()
                    return task, row
                if not w.dead():
                    continue
                w.task = None
                cause = exit_cause(w.proc.exitcode)
                _stop([w], now=True)
                self.workers[i] = self.new()
                k = (task["point"], task["sample"])
                self.tries[k] += 1
                if self.tries[k] <= RETRIES:
                    self.todo.appendleft(task)
                    self._feed()
                    continue
                self._feed()
                return task, {**lost_row(task, f"its worker was lost {self.tries[k]} times "
                                               f"(last: {cause})"), "lost": True}

    @property
    def busy(self) -> int:
        return len(self.todo) + sum(w.task is not None for w in self.workers)

    def close(self) -> None:
        """Stop the workers: at once where points are still running (an interrupt), after
        their point otherwise."""
        from .sweep.local import _stop

        now = self.busy > 0
        self.todo.clear()
        _stop(self.workers, now=now)


class _Dask:
    """Points as tasks of a Dask cluster (the sweep's connection: a scheduler's address,
    ``$DASK_SCHEDULER_ADDRESS`` or an embedded LocalCluster)."""

    def __init__(self, jobs: int | None, scheduler: str | None) -> None:
        from .sweep.dask import _connect, scheduler_address
        from .sweep.dask import require as dask_require

        try:
            dask_require()
        except Exception as exc:
            raise TuneError(str(exc)) from None
        try:
            self.client, self._cluster, _ = _connect(scheduler_address(scheduler), jobs or 1)
        except Exception as exc:  # no scheduler there, or no worker
            raise TuneError(str(exc)) from None
        self.futures: dict[Any, dict[str, Any]] = {}

    def submit(self, task: dict[str, Any]) -> None:
        from .sweep import run_point

        self.futures[self.client.submit(run_point, task, pure=False, retries=RETRIES)] = task

    def next(self) -> tuple[dict[str, Any], dict[str, Any]]:
        from distributed import wait

        from .sweep import lost_row

        while True:
            try:  # a timeout, so that a Ctrl-C lands between two waits
                done, _ = wait(list(self.futures), timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for fut in done:
                task = self.futures.pop(fut)
                try:
                    return task, fut.result()
                except Exception as exc:  # a worker lost beyond the retries
                    return task, {**lost_row(task, f"{type(exc).__name__}: {exc}"),
                                  "lost": True}

    @property
    def busy(self) -> int:
        return len(self.futures)

    def close(self) -> None:
        for fut in self.futures:
            fut.cancel()
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def _engine(engine: str, jobs: int, scheduler: str | None) -> Any:
    if engine == "dask":
        return _Dask(jobs, scheduler)
    return _InProcess() if jobs == 1 else _Pool(jobs)


# ------------------------------------------------------------------------------ the optimizer
#: Trials asked together and told together (``--batch``), in their numbers' order.
BATCH = 4


def optimize(st: Setup, study: Any, trials: int, engine: Any, batch: int = BATCH,
             sampler: str = "tpe", seed: int = 0,
             progress: Callable[[int, int, str], None] | None = None) -> int:
    """Ask, run and tell trials until the study has ``trials`` complete ones.

    Trials go in batches of ``batch``: asked together (TPE's constant liar spreads them),
    every run of the batch on the engine, then told in their numbers' order, by a sampler
    seeded anew for each batch from ``seed`` and the complete trials so far. So the trials a
    seeded study makes depend on its seed and ``batch``, not on how many workers run them,
    in which order their runs finish, or where a stopped study was taken up again. A
    Ctrl-C (or SIGTERM under :class:`fadi_mj.signals.interrupting`) fails the batch's
    trials not yet told and queues their gains again, then re-raises: every trial told so
    far is stored. A trial whose worker was lost :data:`RETRIES` + 1 times fails, its gains
    queued once more.

    Parameters
    ----------
    st : Setup
        What is tuned.
    study : optuna.Study
        :func:`open_study`'s.
    trials : int
        The complete trials the study is to have.
    engine
        Where the runs go (``submit``, ``next``, ``busy``).
    batch, sampler, seed
        As :func:`tune`'s.
    progress : callable, optional
        ``progress(done, total, note)`` after each trial told: done and total count this
        call's trials (a resumed study's stored ones are in the note).

    Returns
    -------
    int
        The study's complete trials.
    """
    from ..signals import deferred_signals

    optuna = require()
    from optuna.distributions import FloatDistribution

    TS = optuna.trial.TrialState
    names = [d.name for d in st.space.dims]
    dists = {d.name: FloatDistribution(d.lo, d.hi, log=d.log) for d in st.space.dims}
    draws = st.objective.draws()

    def complete() -> int:
        return len(study.get_trials(deepcopy=False, states=(TS.COMPLETE,)))

    def note(done: int) -> str:
        try:
            b = study.best_trial
        except ValueError:
            return ""
        return f", {done}/{trials} in the study, best {b.value:.4g} (trial {b.number})"

    start = done = complete()
    if progress is not None:
        progress(0, max(trials - start, 0), note(done))
    pending: list[Any] = []
    lost_here, lost_msg = 0, ""
    try:
        while done < trials:
            if lost_here > max(2 * batch, trials - start):  # every run kills its worker
                raise TuneError(f"{lost_here} trials lost their runs' workers (last: "
                                f"{lost_msg}): stopped; the study keeps its trials")
            study.sampler = sampler_of(sampler, (seed * 1_000_003 + done) % SEEDS)
            pending = []
            with deferred_signals():  # a trial is asked whole, with its owner, or not at all
                for _ in range(min(batch, trials - done)):
                    trial = study.ask(dists)
                    trial.set_user_attr("owner", _owner())
                    pending.append(trial)
            rows: dict[int, dict[int, dict[str, Any]]] = {t.number: {} for t in pending}
            t0 = time.perf_counter()
            for trial in pending:
                if not st.space.broken(trial.params):
                    for s, draw in enumerate(draws):
                        engine.submit(st.task(trial.params, draw, trial.number, s))
            while engine.busy:
                task, row = engine.next()
                if row.get("status") == "interrupted":
                    raise KeyboardInterrupt
                rows[task["point"]][task["sample"]] = row
            wall = time.perf_counter() - t0
            while pending:
                trial = pending[0]
                got = [rows[trial.number][s] for s in range(len(draws))
                       if s in rows[trial.number]]
                with deferred_signals():
                    broken = st.space.broken(trial.params)
                    if broken:
                        trial.set_user_attr("broken", broken)
                        study.tell(trial, PENALTY_CONSTRAINT)
                    elif any(r.get("lost") for r in got):
                        lost_msg = next(r["message"] for r in got if r.get("lost"))
                        trial.set_user_attr("message", lost_msg)
                        requeue(study, trial, names, lost=True)
                        lost_here += 1
                    else:
                        _tell(st, study, trial, got, wall / len(rows))
                    pending.pop(0)
                done = complete()
                if progress is not None:
                    progress(done - start, max(trials - start, 0), note(done))
    except BaseException:
        for trial in pending:
            try:
                requeue(study, trial, names)
            except Exception:  # pragma: no cover - the storage itself failed
                pass
        raise
    return done


def _tell(st: Setup, study: Any, trial: Any, rows: Sequence[Mapping[str, Any]],
          wall: float) -> None:
    """Score a trial from its runs' rows and store it, with each run's score and status."""
    scores = [st.objective.run_score(r, st.horizon) for r in rows]
    trial.set_user_attr("scores", scores)
    trial.set_user_attr("status", [r.get("status") for r in rows])
    trial.set_user_attr("wall_time_s", wall)
    for metric in ("rms_error", "saturated_fraction", "chattering"):
        trial.set_user_attr(metric, rows[0].get(metric))
    bad = [r.get("message", "") for r in rows if r.get("status") in ("failed", "invalid")]
    if bad:
        trial.set_user_attr("message", bad[0])
    study.tell(trial, st.objective.combine(scores))


# ------------------------------------------------------------------------------- the outputs
def trial_rows(study: Any, st: Setup) -> list[dict[str, Any]]:
    """One row per trial: number, state, score, each run's score and status, the gains."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        row: dict[str, Any] = {"number": t.number, "state": t.state.name, "score": t.value,
                               "role": t.user_attrs.get("role", ""),
                               "retry_of": t.user_attrs.get("retry_of")}
        for s, v in enumerate(t.user_attrs.get("scores", [])):
            row[f"score_{s}"] = v
        for s, v in enumerate(t.user_attrs.get("status", [])):
            row[f"status_{s}"] = v
        for k in ("rms_error", "saturated_fraction", "chattering", "wall_time_s"):
            row[k] = t.user_attrs.get(k)
        row["broken"] = "; ".join(t.user_attrs.get("broken", []))
        row.update({d.name: t.params.get(d.name) for d in st.space.dims})
        rows.append(row)
    return rows


def write_trials(rows: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    """``trials.csv`` (and ``trials.parquet`` where pandas and pyarrow are installed)."""
    from ..outputs import atomic_write

    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]

    def write(fh: Any) -> None:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if r.get(k) is None else r.get(k) for k in cols})

    path = out / "trials.csv"
    atomic_write(path, write, mode="w")
    written = [path]
    try:
        import pandas as pd
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    pq = out / "trials.parquet"
    atomic_write(pq, lambda fh: pd.DataFrame(list(rows), columns=cols).to_parquet(fh))
    written.append(pq)
    return written


#: How the parameters' importances are computed: Optuna's PED-ANOVA (Watanabe et al.
#: 2023: how much each parameter's distribution differs between the best trials and all;
#: deterministic, and it needs no scikit-learn, which Optuna's fANOVA does).
IMPORTANCE = "PED-ANOVA"


def importances(study: Any) -> dict[str, float]:
    """The parameters' importances (:data:`IMPORTANCE`) over the complete trials; empty with
    fewer than two or where the scores do not vary."""
    optuna = require()
    TS = optuna.trial.TrialState
    ok = study.get_trials(deepcopy=False, states=(TS.COMPLETE,))
    if len(ok) < 2 or len({t.value for t in ok}) < 2:
        return {}
    try:
        ev = optuna.importance.PedAnovaImportanceEvaluator()
        return {k: float(v) for k, v in
                optuna.importance.get_param_importances(study, evaluator=ev).items()}
    except (RuntimeError, ValueError):  # pragma: no cover - too few distinct trials
        return {}


def score_runs(st: Setup, params: Mapping[str, float], draws: Sequence[tuple[float, float]],
               engine: Any, point: int) -> list[float]:
    """The scores of ``params`` on ``draws`` (the held-out check)."""
    for s, d in enumerate(draws):
        engine.submit(st.task(params, d, point, s))
    got: dict[int, float] = {}
    while len(got) < len(draws):
        task, row = engine.next()
        if row.get("status") == "interrupted":
            raise KeyboardInterrupt
        got[task["sample"]] = st.objective.run_score(row, st.horizon)
    return [got[s] for s in range(len(draws))]


def _unit(st: Setup) -> str:
    """The objective's SI unit (the output's, s, or the input's squared times s)."""
    kind = OBJECTIVES[st.objective.metric][1]
    system = st.sc.nominal.system
    y = system.state_units[system.cstart[0]] if system.state_units else "1"
    u = system.input_units[0] if system.input_units else "1"
    return {"y": y, "s": "s", "u^2 s": f"{u}^2 s"}[kind]


@dataclass
class TuneResult:
    """What a tune found (``fadi_mj.tune``): the best gains and their scores, the scenario's
    own, the held-out check, and the files written.

    Attributes
    ----------
    best : dict
        The best trial's gains (scenario key -> value: what best.toml sets).
    params : dict
        The best trial's sampled parameters (name -> value: a ratio by its name).
    best_score, default_score : float
        The study's score of the best trial and of the scenario's own gains (trial 0).
    best_nominal_score : float
        The best trial's score on the nominal run alone: what ``fadi-mj run best.toml``
        scores, bit for bit.
    holdout : dict
        ``{"default": [...], "best": [...]}``: the scores on the held-out draws.
    trials : int
        Complete trials in the study.
    files : dict
        Name -> path of every file written.
    summary : dict
        ``tune.json``'s content.
    """

    best: dict[str, float]
    params: dict[str, float]
    best_score: float
    default_score: float | None
    best_nominal_score: float
    holdout: dict[str, list[float]]
    trials: int
    files: dict[str, Path]
    summary: dict[str, Any]


def _figures(study: Any, st: Setup, out: Path, pair: Mapping[str, Any],
             imp: Mapping[str, float]) -> dict[str, Path]:
    """The optimization history, the importances and the best run against the default, at a
    journal column's width (:mod:`fadi_mj.plotting`)."""
    from ..plotting import pyplot, style, subplots

    plt = pyplot("fadi-mj tune's figures")
    optuna = require()
    ok = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    unit = _unit(st)
    files = {}
    with style("column"):
        fig, ax = subplots(height=1.9)
        ax = ax.flat[0]
        xs, ys = [t.number for t in ok], [t.value for t in ok]
        best, run = [], math.inf
        for y in ys:
            run = min(run, y)
            best.append(run)
        ax.semilogy(xs, ys, ".", ms=3, color="0.6", label="trial")
        ax.semilogy(xs, best, "-", color="C0", label="best so far")
        ax.set_xlabel("trial")
        ax.set_ylabel(f"score [{unit}]")
        ax.legend(loc="upper right")
        files["history"] = out / "tune_history.png"
        fig.savefig(files["history"])
        plt.close(fig)

        names = list(imp) or [d.name for d in st.space.dims]
        fig, ax = subplots(height=0.6 + 0.16 * len(names))
        ax = ax.flat[0]
        ax.barh(range(len(names)), [imp.get(k, 0.0) for k in names], color="C0")
        ax.set_yticks(range(len(names)), [k.replace("controller.", "").replace(
            "observer.", "") for k in names])
        ax.invert_yaxis()
        ax.set_xlabel(f"importance ({IMPORTANCE})" if imp else "importance (too few trials)")
        files["importances"] = out / "tune_importances.png"
        fig.savefig(files["importances"])
        plt.close(fig)

        fig, ax = subplots(height=1.9)
        ax = ax.flat[0]
        c = st.sc.nominal.system.cstart[0]
        for name, res in pair.items():
            ax.plot(res.t[:, 0], res.x[:, c] - res.y_ref[:, 0], label=name)
        ax.set_xlabel("t [s]")
        system = st.sc.nominal.system
        ax.set_ylabel(f"y - y_r [{system.state_units[c] if system.state_units else '1'}]")
        ax.legend(loc="upper right")
        files["best_vs_default"] = out / "tune_best_vs_default.png"
        fig.savefig(files["best_vs_default"])
        plt.close(fig)
    return files


def tune(scenario: str, controller: str | None = None, trials: int = 50, out: Path | str
         = "runs/tune", *, sampler: str = "tpe", storage: str | None = None,
         space: Sequence[str] | Mapping[str, Any] = (), sets: Sequence[str] = (),
         objective: Objective | None = None, holdout: int = 4, jobs: int | None = None,
         engine: str = "local", scheduler: str | None = None, batch: int = BATCH,
         progress: Callable[[int, int, str], None] | None = None, figures: bool = True,
         record: bool = True, warn: Callable[[str], None] | None = None,
         notify: Callable[[str], None] | None = None) -> TuneResult:
    """Tune a scenario's controller (the API of ``fadi-mj tune``; docs/TUNING.md).

    Parameters
    ----------
    scenario : str
        A built-in name or a TOML file.
    controller : str, optional
        ``controller.kind`` to tune (default: the scenario's).
    trials : int
        The budget: complete trials in the study (a study that has some goes on to it; the
        scenario's own gains are trial 0).
    out : path
        The output folder (its ``study.db`` is the default storage; the folder is locked
        while the tune runs).
    sampler : str
        ``tpe`` (Optuna's TPE, multivariate, seeded) or ``cmaes``.
    storage : str, optional
        A database URL shared by several tune processes (``sqlite:///...``,
        ``postgresql://...``); default ``sqlite:///OUT/study.db``.
    space : sequence of ``NAME=LO:HI[:log|lin]`` or mapping name -> (lo, hi, log or None)
        Ranges of the controller's space set by the user (a gain's own scale where None).
    sets : sequence of str
        ``KEY=VALUE`` overrides of the scenario; a gain set here is fixed (out of the space).
    objective : Objective, optional
        The metric, penalties and robust score (default: RMS error over [2 s, end] of the
        nominal run).
    holdout : int
        Monte Carlo draws the study never sees, on which the best and the default gains are
        scored again (0: none).
    jobs : int, optional
        Worker processes (default: every core; 1 runs here, in this process).
    engine, scheduler : str
        ``local`` or ``dask`` (a scheduler's address, or an embedded cluster).
    batch : int
        Trials asked and told together (:func:`optimize`): a seeded study's trials depend
        on its seed and batch, not on ``jobs``.
    progress : callable, optional
        ``progress(done, total, note)`` after every trial.
    figures, record : bool
        Write the figures (matplotlib: ``[plots]``) and the Rerun recording of the best run
        against the default.
    warn, notify : callable, optional
        Called with a line: a warning (no matplotlib, trials run again), and what the study
        is once it is open (its trials stored so far).

    Returns
    -------
    TuneResult

    Raises
    ------
    TuneError, ScenarioError
        Bad input, a scheduler that cannot be reached, a storage that cannot be opened or
        holds another study: before the storage is written.
    KeyboardInterrupt
        Ctrl-C or SIGTERM: the study keeps every trial told; the next call goes on.
    """
    optuna = require()
    from ..runner import FolderLock
    from .sweep import default_jobs

    if not isinstance(trials, int) or trials < 1:
        raise TuneError(f"--trials: must be >= 1, got {trials}")
    if holdout < 0:
        raise TuneError(f"--holdout: must be >= 0 draws, got {holdout}")
    if engine not in ("local", "dask"):
        raise TuneError(f"--engine: {engine!r} is not local or dask")
    if jobs is not None and jobs < 1:
        raise TuneError(f"--jobs: must be >= 1, got {jobs}")
    if batch < 1:
        raise TuneError(f"--batch: must be >= 1 trial, got {batch}")
    if scheduler is not None and engine != "dask":
        raise TuneError("--scheduler needs --engine dask")
    st = setup(scenario, controller, sets, space, objective, sampler)
    if sampler == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise TuneError(NEEDS + " (CMA-ES needs the cmaes package it installs)") from None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise TuneError(f"--out {out}: exists and is not a folder")
    own = storage is None
    url = storage or f"sqlite:///{(out / 'study.db').resolve()}"
    where = f"--out {out}" if own else f"--storage {storage}"
    written = out / "tune.json"
    lock = FolderLock(out, "--out ")
    try:
        lock.acquire()
    except BlockingIOError as exc:
        raise TuneError(str(exc)) from None
    eng = None
    t0 = time.perf_counter()
    try:
        lock.clean()  # a killed tune's temporaries
        if written.is_file():  # the folder's files are another study's
            try:
                other = json.loads(written.read_text()).get("study")
            except (OSError, ValueError):
                other = None
            if other is not None and other != st.name:
                raise TuneError(f"--out {out}: holds the results of the study {other!r}, "
                                f"not {st.name!r}: use another --out")
        jobs = jobs or default_jobs()
        eng = _engine(engine, jobs, scheduler)  # a scheduler that cannot be reached: here
        _warm(st)
        study = open_study(st, connect(url), where, own)
        retried = recover(study, st.space.keys, own)
        stored = len(study.get_trials(deepcopy=False, states=(
            optuna.trial.TrialState.COMPLETE,)))
        if notify is not None:
            notify(f"fadi-mj tune: {st.name}, {len(st.space.dims)} gains, {trials} trials "
                   f"({st.objective.metric}, robust {st.objective.robust}; {stored} stored) "
                   f"-> {out}")
        if retried and warn is not None:
            warn(f"fadi-mj tune: {retried} trial(s) a stopped tune left running are run "
                 f"again")
        # with a shared storage each process samples its own trials
        seed = st.objective.seed if own else zlib.crc32(f"{st.objective.seed}:{_owner()}"
                                                        .encode())
        optimize(st, study, trials, eng, batch, sampler, seed, progress)
        TS = optuna.trial.TrialState
        best = study.best_trial
        bp = {k: float(v) for k, v in best.params.items()}
        dflt = [t for t in study.get_trials(deepcopy=False, states=(TS.COMPLETE,))
                if t.user_attrs.get("role") == "default"]
        dp = st.space.defaults()
        held = st.objective.holdout(holdout)
        hold = ({"default": score_runs(st, dp, held, eng, -1),
                 "best": score_runs(st, bp, held, eng, -2)} if holdout else
                {"default": [], "best": []})
        eng.close()
        eng = None
        files = _write(st, study, out, bp, dp, hold, best, dflt, figures, record, warn, url,
                       sampler, t0, stored)
    finally:
        if eng is not None:
            eng.close()
        lock.release()
    summary = json.loads(files["summary"].read_text())
    return TuneResult(st.space.resolve(bp), bp, float(best.value),
                      dflt[0].value if dflt else None,
                      float(best.user_attrs.get("scores", [best.value])[0]), hold,
                      summary["trials"], files, summary)


def _warm(st: Setup) -> None:
    """Compile (or load) the loop once here, before the workers start: they then load it
    from the cache instead of compiling it side by side."""
    from ..runner import run_summary
    from ..scenario import load

    sc = load(st.scenario, [*st.sets, *st.sample_sets((1.0, 1.0)),
                            f"horizon={2 * float(st.sc.dt)!r}"])
    final, _ = run_summary(sc)
    if final.get("status") == "interrupted":  # the run kept the interrupt: the tune ends
        raise KeyboardInterrupt


def _write(st: Setup, study: Any, out: Path, bp: dict[str, float], dp: dict[str, float],
           hold: dict[str, list[float]], best: Any, dflt: list[Any], figures: bool,
           record: bool, warn: Callable[[str], None] | None, url: str, sampler: str,
           t0: float, stored: int = 0) -> dict[str, Path]:
    """Write the tune's files into ``out`` (best.toml, trials, figures, recording, and last
    tune.json, which names them all); returns name -> path."""
    import fadi_mj

    from ..outputs import atomic_write

    optuna = require()
    TS = optuna.trial.TrialState
    ok = study.get_trials(deepcopy=False, states=(TS.COMPLETE,))
    files: dict[str, Path] = {}
    sc_best = st.scenario_with(bp)
    toml = (f"# fadi-mj tune: the best of {len(ok)} trials of the study {st.name!r} "
            f"(trial {best.number}: {st.objective.metric}, robust {st.objective.robust})\n"
            + sc_best.toml())
    files["best"] = out / "best.toml"
    atomic_write(files["best"], lambda fh: fh.write(toml), mode="w")
    for p in write_trials(trial_rows(study, st), out):
        files[p.name] = p
    imp = importances(study)
    pair = {}
    if figures or record:
        sc_default = st.scenario_with(dp)
        pair = {"default": fadi_mj.run(sc_default, raise_on_divergence=False),
                "best": fadi_mj.run(sc_best, raise_on_divergence=False)}
    if figures:
        try:
            files.update(_figures(study, st, out, pair, imp))
        except ImportError:
            if warn is not None:
                warn('fadi-mj tune: no figures without matplotlib: pip install '
                     '"fadi-mj[plots]"')
    if record:
        from ..recording import write_recording
        from ..runner import scene_of

        files["recording"] = out / "recording.rrd"
        write_recording(pair, files["recording"], sc_best.toml(), name=f"tune {st.name}",
                        scene=scene_of(sc_best))
    def stats(v: Sequence[float]) -> dict[str, float | None]:
        return {"mean": math.fsum(v) / len(v) if v else None, "worst": max(v) if v else None}

    summary = {
        "study": st.name, "storage": url, "sampler": sampler, "identity": st.identity,
        "trials": len(ok), "stored_at_start": stored, "unit": _unit(st),
        "penalties": {"diverged": PENALTY_DIVERGED, "lost": PENALTY_LOST,
                      "saturation": PENALTY_SATURATION, "constraint": PENALTY_CONSTRAINT,
                      "no_metric": 2 * PENALTY_DIVERGED},
        "space": [{"key": d.name, "lo": d.lo, "hi": d.hi, "log": d.log, "unit": d.unit,
                   "default": d.default} for d in st.space.dims],
        "best": {"number": best.number, "score": best.value, "params": bp,
                 "values": st.space.resolve(bp), "scores": best.user_attrs.get("scores")},
        "default": ({"number": dflt[0].number, "score": dflt[0].value, "params": dp,
                     "values": st.space.resolve(dp),
                     "scores": dflt[0].user_attrs.get("scores")} if dflt else None),
        "holdout": {k: {"scores": v, **stats(v)} for k, v in hold.items()},
        "importances": imp, "importance_method": IMPORTANCE,
        "wall_time_s": time.perf_counter() - t0,
        "history": [[t.number, t.value] for t in ok],
        "files": {k: p.name for k, p in files.items()},
    }
    files["summary"] = out / "tune.json"
    summary["files"]["summary"] = "tune.json"
    text = json.dumps(summary, indent=2, default=str) + "\n"
    atomic_write(files["summary"], lambda fh: fh.write(text), mode="w")
    return files



def table(res: TuneResult, st: Setup) -> str:
    """The printed result: every gain, the scenario's and the best; the scores on the study's
    samples and on the held-out ones."""
    unit = res.summary.get("unit", "")
    w = max(22, *(len(d.name) for d in st.space.dims))
    lines = [f"{'gain':<{w}} {'unit':<22} {'default':>12} {'best':>12}"]
    for d in st.space.dims:
        lines.append(f"{d.name:<{w}} {d.unit[:22]:<22} {d.default:>12.5g} "
                     f"{res.params[d.name]:>12.5g}")
    h = res.summary["holdout"]

    def f(v: float | None) -> str:
        return f"{v:>12.5g}" if v is not None else f"{'-':>12}"

    c = w + 23
    lines += [f"{'score [' + unit + ']':<{c}} {'default':>12} {'best':>12}",
              f"{'  the study (' + st.objective.robust + ')':<{c}} {f(res.default_score)} "
              f"{f(res.best_score)}"]
    if h["best"]["scores"]:
        n = len(h["best"]["scores"])
        lines += [f"{'  held out, mean of ' + str(n):<{c}} {f(h['default']['mean'])} "
                  f"{f(h['best']['mean'])}",
                  f"{'  held out, worst of ' + str(n):<{c}} {f(h['default']['worst'])} "
                  f"{f(h['best']['worst'])}"]
    lines.append(f"(a score of {PENALTY_LOST:g} or more: a lost or diverged run; "
                 f"docs/TUNING.md)")
    return "\n".join(lines)
